"""Case 2: ``fbsfast.lm_fbs`` full output (nf=1024, n_A=100, n_B=220, m=60) vs the
pyFBS expression, the SDynPy-style expression and hand-optimised numpy."""

from __future__ import annotations

import numpy as np

import fbsfast
from data import blockdiag, interface_matrix, random_symmetric
from harness import (
    MB,
    MEMORY_SLACK_MB,
    SIZES,
    Bench,
    CaseResult,
    Contender,
    ErrorCheck,
    Target,
    Work,
    attach_roofline,
    attach_threads,
    interleave,
)


def run(bench: Bench) -> CaseResult:
    s = SIZES
    nf, nA, nB, m = bench.nf("c2_nf"), s["c2_nA"], s["c2_nB"], s["c2_m"]
    n = nA + nB
    rng = np.random.default_rng(0)
    Y_A = random_symmetric(rng, nf, nA)
    Y_B = random_symmetric(rng, nf, nB)
    ca = np.arange(nA - m, nA)        # the last 60 DoFs of A (A-local)
    cb = np.arange(m)                 # the first 60 DoFs of B (B-local)
    Bu = fbsfast.signed_boolean([(int(i), nA + int(j)) for i, j in zip(ca, cb)], n)
    Bf = Bu
    # Outside the timing: what the pyFBS user holds (block-diagonal Y) and what
    # the SDynPy user holds (frequency-last ordinate, (out, in, nf) contiguous).
    Y = blockdiag([Y_A, Y_B])
    H_sdynpy = np.ascontiguousarray(np.moveaxis(Y, 0, -1))
    th = bench.threads
    if bench.cc_stack is None:
        bench.cc_stack = (interface_matrix(Y_A, Y_B, ca, cb), "case 2")

    def pyfbs():
        return Y - Y @ Bf.T @ np.linalg.pinv(Bu @ Y @ Bf.T) @ Bu @ Y

    def sdynpy():
        H = np.moveaxis(H_sdynpy, -1, 0)                       # (nf, n, n) view
        B = Bu
        HC = H - H @ B.T @ (np.linalg.pinv(B @ H @ B.T) @ (B @ H))
        return np.ascontiguousarray(np.moveaxis(HC, 0, -1))    # back to (n, n, nf)

    # Hand-optimised: every product with the signed Boolean B becomes a gather with
    # signs; Y_A[:, ca[:, None], ca] is Y_A[:, ca][:, :, ca] in one gather (no temporary).
    def hand():
        Cc = Y_A[:, ca[:, None], ca] + Y_B[:, cb[:, None], cb]           # Bu Y Bfᵀ
        YBt = np.concatenate([Y_A[:, :, ca], -Y_B[:, :, cb]], axis=1)    # Y Bfᵀ (nf, n, m)
        BuY = np.concatenate([Y_A[:, ca, :], -Y_B[:, cb, :]], axis=2)    # Bu Y  (nf, m, n)
        K = YBt @ (np.linalg.pinv(Cc) @ BuY)
        return np.subtract(Y, K, out=K)

    cs = [
        Contender("pyFBS expression", pyfbs, "numpy",
                  "Y - Y @ Bf.T @ pinv(Bu @ Y @ Bf.T) @ Bu @ Y on blockdiag(Y_A, Y_B)"),
        Contender("fbsfast.lm_fbs svd", lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu, threads=th), "fbsfast"),
        Contender("SDynPy-style expression", sdynpy, "numpy",
                  "H - H @ B.T @ (pinv(B H Bᵀ) @ (B @ H)), pinv in place of SDynPy's solve; "
                  "includes moveaxis (n,n,nf)->(nf,n,n) and the copy back",
                  to_lines=lambda r: np.moveaxis(r, -1, 0)),
        Contender("fbsfast.lm_fbs lu", lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu, method="lu", threads=th),
                  "fbsfast"),
        Contender("fbsfast.lm_fbs svd, threads=1", lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu, threads=1), "fbsfast",
                  "one core"),
        Contender("fbsfast.lm_fbs svd, return_info",
                  lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu, return_info=True, threads=th)[0], "fbsfast",
                  "every line's singular values computed and reported"),
        Contender("hand-optimised numpy", hand, "numpy",
                  "gathers with signs, pinv(Cc), two matmuls, subtraction in place"),
    ]
    check = ErrorCheck(cs[0].name)
    interleave("2", cs, bench.repeat, check)
    out_bytes = nf * n * n * 16
    res = CaseResult("2", f"lm_fbs full output (nf={nf}, n_A={nA}, n_B={nB}, m={m})", nf,
                     {"nf": nf, "n_A": nA, "n_B": nB, "m": m, "n": n}, out_bytes, cs,
                     cs[0].name, "fbsfast.lm_fbs svd")
    # Y_A, Y_B read once, the output written once; an LU of Cc (8/3 m^3), Cc^-1 (Bu Y) (8 m^2 n), x (...) (8 n^2 m)
    attach_roofline(res, bench, Work(nf * 16 * (nA * nA + nB * nB + n * n),
                                     nf * (8 / 3 * m**3 + 8 * m * m * n + 8 * n * n * m),
                                     "read Y_A, Y_B, write Y_C; LU of Cc, one solve, one n x m x n product per line"))
    attach_threads(res, "fbsfast.lm_fbs svd", "fbsfast.lm_fbs svd, threads=1", bench)
    res.targets.append(Target("fbsfast svd >= 8x faster than the pyFBS expression",
                              res.speedup("pyFBS expression", "fbsfast.lm_fbs svd"), 8.0, "x"))
    for meth in ("svd", "lu"):
        res.targets.append(Target(f"fbsfast {meth} peak memory <= output + {MEMORY_SLACK_MB:g} MB",
                                  res.get(f"fbsfast.lm_fbs {meth}").measured.peak_mb,
                                  out_bytes / MB + MEMORY_SLACK_MB, "MB"))
    res.notes.append("SDynPy-style row: np.linalg.pinv used for the constrained matrix (as pyFBS); "
                     "SDynPy's own choice of pinv/solve was not checked here.")
    res.notes.append("Block-diagonal Y and the SDynPy (n, n, nf) copy are built once, outside the timing.")
    return res
