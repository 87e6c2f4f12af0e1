"""Case 15: per core, the small-interface solve against LAPACK (issue 17).

Targeted coupling as in case 3 at m = 30, 60 and 120 interface DoFs (1024
lines, 201 outputs on B x 6 inputs on A): fbsfast on one thread against
numpy on one BLAS thread, numpy given its best case (the blocks it needs
already laid out contiguously, made before the timing:
``YBoc @ np.linalg.solve(YAcc + YBcc, YAci)``); fbsfast reads the blocks in
place from the full ``Y_A``, ``Y_B`` (``lm_fbs``) or, like numpy, from the
contiguous blocks (``kernel``). Then both cores against numpy's one, and
``method="svd"`` on a rank-deficient stack (the truncation acts on every
line) against LAPACK ``zgesdd`` + the products, per core.
"""

from __future__ import annotations

import numpy as np

import fbsfast
from data import random_symmetric
from harness import (
    Bench,
    CaseResult,
    Contender,
    ErrorCheck,
    Target,
    Work,
    attach_roofline,
    interleave,
    one_blas_thread,
    release_memory,
)

NF, NO, NI = 1024, 201, 6
SIZES_M = (30, 60, 120)


def _data(nf: int, m: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    YA, YB = random_symmetric(rng, nf, NI + m), random_symmetric(rng, nf, NO + m)
    n = NI + m + NO + m
    Bu = fbsfast.signed_boolean([(NI + i, NI + m + NO + i) for i in range(m)], n)
    rows, cols = np.arange(NI + m, NI + m + NO), np.arange(NI)
    return {"YA": YA, "YB": YB, "Bu": Bu, "rows": rows, "cols": cols, "m": m,
            # numpy's best case: the blocks it needs, contiguous, made before the timing
            "YBoc": YB[:, :NO, NO:].copy(), "YBcc": YB[:, NO:, NO:].copy(),
            "YAcc": YA[:, NI:, NI:].copy(), "YAci": YA[:, NI:, :NI].copy()}



def _size(bench: Bench, nf: int, m: int) -> tuple[list[Contender], dict]:
    d = _data(nf, m, seed=m)
    YA, YB, Bu, rows, cols = d["YA"], d["YB"], d["Bu"], d["rows"], d["cols"]
    YBoc, YBcc, YAcc, YAci = d["YBoc"], d["YBcc"], d["YAcc"], d["YAci"]
    th = bench.threads
    cs = [
        Contender(f"m={m}: numpy solve + matmul, 1 BLAS thread",
                  one_blas_thread(lambda: YBoc @ np.linalg.solve(YAcc + YBcc, YAci)), "numpy",
                  "contiguous blocks made before the timing"),
        Contender(f"m={m}: fbsfast lm_fbs lu, threads=1",
                  lambda: fbsfast.lm_fbs([YA, YB], Bu, rows=rows, cols=cols, method="lu", threads=1), "fbsfast",
                  "reads the blocks in place from the full Y_A, Y_B"),
        Contender(f"m={m}: fbsfast lm_fbs svd, threads=1",
                  lambda: fbsfast.lm_fbs([YA, YB], Bu, rows=rows, cols=cols, threads=1), "fbsfast",
                  "the certified LU (no line needs truncation)"),
        Contender(f"m={m}: fbsfast kernel lu, threads=1",
                  one_blas_thread(lambda: fbsfast.kernel(YBoc, YAcc + YBcc, YAci, method="lu", threads=1)), "fbsfast",
                  "the same contiguous blocks as numpy (the sum Cc in the timing, as numpy's)"),
        Contender(f"m={m}: fbsfast lm_fbs lu, all threads",
                  lambda: fbsfast.lm_fbs([YA, YB], Bu, rows=rows, cols=cols, method="lu", threads=th), "fbsfast"),
    ]
    return cs, d


def _rank_deficient(bench: Bench, nf: int) -> tuple[list[Contender], int, int]:
    """m = 60 with Cc of rank 50 on every line: the truncation acts everywhere."""
    m, r = 60, 50
    rng = np.random.default_rng(7)
    Y = random_symmetric(rng, nf, NO + m)
    x, y = Y[:, :NO, NO:].copy(), Y[:, NO:, :NI].copy()
    U = rng.standard_normal((nf, m, r)) + 1j * rng.standard_normal((nf, m, r))
    C = U @ np.swapaxes(U, 1, 2)                       # complex symmetric, rank r
    rtol = 1e-10

    def lapack():
        u, s, vh = np.linalg.svd(C, full_matrices=False)
        keep = s > rtol * s[:, :1]
        inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
        return x @ (np.conj(np.swapaxes(vh, 1, 2)) @ (inv[:, :, None] * (np.conj(np.swapaxes(u, 1, 2)) @ y)))

    cs = [
        Contender("rank 50 of 60: numpy zgesdd + products, 1 BLAS thread", one_blas_thread(lapack), "numpy",
                  "np.linalg.svd, truncation at rtol 1e-10, x V S^-1 U^H y"),
        Contender("rank 50 of 60: fbsfast kernel svd, threads=1",
                  lambda: fbsfast.kernel(x, C, y, rtol=rtol, threads=1), "fbsfast"),
    ]
    return cs, m, r


def run(bench: Bench) -> CaseResult:
    nf = max(16, NF // bench.div)
    per: dict[int, dict[str, float]] = {}
    main: list[Contender] = []
    data60 = None
    for m in SIZES_M:
        cs, d = _size(bench, nf, m)
        check = ErrorCheck(cs[0].name)
        interleave("15", cs, bench.repeat, check)
        per[m] = {c.name.split(": ", 1)[1]: c.measured.best for c in cs}
        errs = [c.error for c in cs[1:] if c.error is not None]
        per[m]["max_err"] = max(errs) if errs else float("nan")
        if m == 60:
            main, data60 = cs, {k: d[k] for k in ("m",)}
        del d
        release_memory()
    rd, m_rd, r_rd = _rank_deficient(bench, nf)
    check = ErrorCheck(rd[0].name)
    interleave("15", rd, bench.repeat, check)
    cores = bench.cores()
    res = CaseResult("15", f"per core: the small-interface solve against LAPACK ({nf} lines, {NO} outputs x "
                     f"{NI} inputs, m = 30 / 60 / 120; table: m = 60)", nf,
                     {"nf": nf, "outputs": NO, "inputs": NI, "m": list(SIZES_M), "cores": cores},
                     nf * NO * NI * 16, main + rd, main[0].name, main[1].name)
    p, q, m = NO, NI, data60["m"]
    attach_roofline(res, bench, Work(nf * 16 * (p * m + 2 * m * m + m * q + p * q),
                                     nf * (8 / 3 * m**3 + 8 * m * m * q + 8 * p * m * q),
                                     "m = 60, all cores: read x, Cc's blocks, y, write Y_C; LU, solve, product"))
    numpy1 = "numpy solve + matmul, 1 BLAS thread"
    for m in SIZES_M:
        t = per[m]
        us = {k: v / nf * 1e6 for k, v in t.items() if k != "max_err"}
        res.notes.append(
            f"m = {m}: numpy (1 BLAS thread) {us[numpy1]:.0f} us/line; fbsfast threads=1: lm_fbs lu "
            f"{us['fbsfast lm_fbs lu, threads=1']:.0f}, lm_fbs svd {us['fbsfast lm_fbs svd, threads=1']:.0f}, kernel "
            f"lu {us['fbsfast kernel lu, threads=1']:.0f} us/line; {cores} threads lm_fbs lu "
            f"{us['fbsfast lm_fbs lu, all threads']:.0f} us/line; max rel err {t['max_err']:.1e}")
        for row, thr in (("fbsfast lm_fbs lu, threads=1", 1.5), ("fbsfast lm_fbs svd, threads=1", 1.5),
                         ("fbsfast kernel lu, threads=1", 1.5), ("fbsfast lm_fbs lu, all threads", 3.0)):
            res.targets.append(Target(f"m={m}: {row} vs numpy on one BLAS thread", t[numpy1] / t[row], thr, "x"))
    res.targets.append(Target(f"rank {r_rd} of {m_rd}: fbsfast svd per core vs zgesdd + products",
                              rd[0].measured.best / rd[1].measured.best, 1.0, "x"))
    res.notes.append("lm_fbs reads x = Y_B[outputs, interface] in place: 201 pieces of 60 values, one per row "
                     "of Y_B, each on its own page (the hardware prefetcher hardly starts on them); numpy was "
                     "given them contiguous. The kernel rows read the same contiguous blocks as numpy.")
    return res
