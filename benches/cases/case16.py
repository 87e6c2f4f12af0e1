"""Case 16: component TPA, blocked forces from operating data (issue 14).

4096 lines, 120 indicator channels, 48 blocked forces (8 points x 6 DoF),
200 operating cases: ``f = H⁺ u`` per line. ``H`` is random complex with
singular values falling four decades (ill-posed, like an interface seen
from the receiver), the forces are known, the responses are ``H f`` plus
1 % noise; all made before the timing, numpy given its best case
(contiguous arrays). Contenders, interleaved:

* numpy ``np.linalg.pinv(H) @ u`` (what pyFBS users write: a fixed
  truncation at numpy's ``rcond``), all BLAS threads and one;
* ``fbsfast.tpa.blocked_forces`` on an FRF and an Operating built before the
  timing: ``method="pinv"`` (numpy's answer), Tikhonov and TSVD with the
  parameter chosen per line by GCV, Tikhonov with one parameter per band of
  16 lines (two passes), all threads and one;
* the CSD form (120 x 120 per line, ``Operating.to_csd``): numpy
  ``P S Pᴴ`` with ``P = pinv(H)`` against fbsfast pinv and Tikhonov-GCV;
* Sandia's ForceFinder (``tests/forcefinder_reference.py``), one case per
  object and slow, on a subset of 64 lines x 4 cases against fbsfast on the
  same subset, per line·case (its object build excluded).
"""

from __future__ import annotations

import sys
import warnings

import numpy as np

import fbsfast
from fbsfast import tpa
from harness import (
    HERE,
    MB,
    MEMORY_SLACK_MB,
    Bench,
    CaseResult,
    Contender,
    ErrorCheck,
    Measured,
    PeakMemory,
    Target,
    Work,
    attach_roofline,
    attach_threads,
    interleave,
    max_rel_err,
    one_blas_thread,
    release_memory,
)

NF, M, N, CASES = 4096, 120, 48, 200       # lines, indicator channels, forces (8 points x 6 DoF), cases
DECADES = 4.0                              # singular values of H fall this many decades
NOISE = 0.01                               # response noise, relative to each line's H f
BANDS = 16                                 # lines per band of the band-choice row
SUB_LINES, SUB_CASES = 64, 4               # the ForceFinder subset
CHUNK = 128                                # lines per chunk while making the data
TARGET_NUMPY, TARGET_FF = 5.0, 20.0
CHANNELS = [f"i{j}:+X" for j in range(M)]
FORCES = [f"p{j // 6}:{('+X', '+Y', '+Z', '+RX', '+RY', '+RZ')[j % 6]}" for j in range(N)]

NP_ALL = "numpy pinv(H) @ u"
NP_ONE = "numpy pinv(H) @ u, 1 BLAS thread"
FB_PINV, FB_PINV1 = "fbsfast pinv", "fbsfast pinv, threads=1"
FB_TIK, FB_TIK1 = "fbsfast tikhonov + GCV", "fbsfast tikhonov + GCV, threads=1"
FB_TSVD, FB_TSVD1 = "fbsfast tsvd + GCV", "fbsfast tsvd + GCV, threads=1"
FB_BAND = f"fbsfast tikhonov + GCV, bands={BANDS}"
CSD_NP, CSD_PINV, CSD_TIK = "CSD: numpy P @ S @ P^H", "CSD: fbsfast pinv", "CSD: fbsfast tikhonov + GCV"
SUB = f"subset {SUB_LINES} lines x {SUB_CASES} cases"
FF_ROW = f"{SUB}: ForceFinder tikhonov (fixed lam)"
SUB_FIX, SUB_GCV = f"{SUB}: fbsfast tikhonov (fixed lam)", f"{SUB}: fbsfast tikhonov + GCV"


def _unitary(rng: np.random.Generator, shape: tuple[int, int, int]) -> np.ndarray:
    """Orthonormal columns per line (QR of a complex Gaussian block)."""
    a = rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
    return np.linalg.qr(a)[0]


def _data(nf: int, seed: int = 16) -> dict:
    """``H`` (nf, M, N), the exact forces (nf, N, CASES) and ``u = H f + noise``, in chunks of lines."""
    rng = np.random.default_rng(seed)
    H = np.empty((nf, M, N), dtype=np.complex128)
    f = np.empty((nf, N, CASES), dtype=np.complex128)
    u = np.empty((nf, M, CASES), dtype=np.complex128)
    decay = np.logspace(0.0, -DECADES, N)
    for s in range(0, nf, CHUNK):
        e = min(nf, s + CHUNK)
        k = e - s
        level = 10.0 ** rng.uniform(-1.0, 1.0, (k, 1))         # the FRF level varies from line to line
        sv = level * decay * np.exp(0.05 * rng.standard_normal((k, N)))
        sv = -np.sort(-sv, axis=1)
        H[s:e] = (_unitary(rng, (k, M, N)) * sv[:, None, :]) @ _unitary(rng, (k, N, N)).conj().transpose(0, 2, 1)
        f[s:e] = rng.standard_normal((k, N, CASES)) + 1j * rng.standard_normal((k, N, CASES))
        clean = H[s:e] @ f[s:e]
        sd = NOISE * np.sqrt(np.mean(np.abs(clean) ** 2, axis=(1, 2), keepdims=True) / 2)
        u[s:e] = clean + sd * (rng.standard_normal(clean.shape) + 1j * rng.standard_normal(clean.shape))
    return {"H": H, "f": f, "u": u}


def _rel(x: np.ndarray, ref: np.ndarray) -> float:
    """``‖x − ref‖_F / ‖ref‖_F`` over the whole stack, in chunks of lines."""
    num = den = 0.0
    for s in range(0, ref.shape[0], CHUNK):
        num += float(np.sum(np.abs(x[s:s + CHUNK] - ref[s:s + CHUNK]) ** 2))
        den += float(np.sum(np.abs(ref[s:s + CHUNK]) ** 2))
    return float(np.sqrt(num / den))


class _Check(ErrorCheck):
    """The error against the reference where a row computes the same
    quantity (``same``); for every row, the error against the exact forces."""

    def __init__(self, reference: str, same: set[str], exact: np.ndarray):
        super().__init__(reference)
        self.same = same
        self.exact = exact
        self.truth: dict[str, float] = {}

    def __call__(self, c: Contender, result) -> None:
        arr = c.to_lines(result) if c.to_lines else result
        self.truth[c.name] = _rel(arr, self.exact)
        if c.name == self.reference or c.name in self.same:
            super().__call__(c, result)
        else:
            self.errors[c.name] = None



def _values(r: tpa.Forces) -> np.ndarray:
    return r.values


def _forcefinder():
    """The ForceFinder adapters (tests/forcefinder_reference.py) and whether they can run."""
    tests = str(HERE.parent / "tests")
    if tests not in sys.path:
        sys.path.insert(0, tests)
    import forcefinder_reference as ffr

    ok, why = ffr.available()
    return ffr, ok, why


def _spectra(bench: Bench, d: dict, frf: fbsfast.FRF, op: fbsfast.Operating) -> tuple[list[Contender], _Check]:
    H, u = d["H"], d["u"]
    th = bench.threads

    def bf(**kw):
        return lambda: tpa.blocked_forces(frf, op, **kw)

    cs = [
        Contender(NP_ALL, lambda: np.linalg.pinv(H) @ u, "numpy",
                  "np.linalg.pinv(H) @ u: SVD, truncation at numpy's rcond 1e-15, all BLAS threads"),
        Contender(NP_ONE, one_blas_thread(lambda: np.linalg.pinv(H) @ u), "numpy", "the same, threadpoolctl limits=1"),
        Contender(FB_PINV, bf(method="pinv", threads=th), "fbsfast", "tpa.blocked_forces, FRF + Operating in",
                  to_lines=_values),
        Contender(FB_PINV1, bf(method="pinv", threads=1), "fbsfast", "one core", to_lines=_values),
        Contender(FB_TIK, bf(method="tikhonov", choice="gcv", threads=th), "fbsfast",
                  "lam per line by GCV on 200 grid values (no numpy equal)", to_lines=_values),
        Contender(FB_TIK1, bf(method="tikhonov", choice="gcv", threads=1), "fbsfast", "one core", to_lines=_values),
        Contender(FB_TSVD, bf(method="tsvd", choice="gcv", threads=th), "fbsfast",
                  "rank per line by GCV (no numpy equal)", to_lines=_values),
        Contender(FB_TSVD1, bf(method="tsvd", choice="gcv", threads=1), "fbsfast", "one core", to_lines=_values),
        Contender(FB_BAND, bf(method="tikhonov", choice="gcv", bands=BANDS, threads=th), "fbsfast",
                  f"one lam per band of {BANDS} lines: the GCV curves of every line, then a fixed-lam pass",
                  to_lines=_values),
    ]
    return cs, _Check(NP_ALL, {NP_ONE, FB_PINV, FB_PINV1}, d["f"])


def _csd(bench: Bench, H: np.ndarray, frf: fbsfast.FRF, S: fbsfast.Operating, exact: np.ndarray
         ) -> tuple[list[Contender], _Check]:
    th = bench.threads
    s = S.data

    def numpy_csd():
        P = np.linalg.pinv(H)
        return P @ s @ P.conj().transpose(0, 2, 1)

    cs = [
        Contender(CSD_NP, numpy_csd, "numpy",
                  f"P = np.linalg.pinv(H); P @ S @ P^H, S {M} x {M} per line; the reference of the CSD rows"),
        Contender(CSD_PINV, lambda: tpa.blocked_forces(frf, S, method="pinv", threads=th), "fbsfast",
                  "error against the CSD numpy row", to_lines=_values),
        Contender(CSD_TIK, lambda: tpa.blocked_forces(frf, S, method="tikhonov", choice="gcv", threads=th),
                  "fbsfast", "lam per line by GCV of the CSD (no numpy equal)", to_lines=_values),
    ]
    return cs, _Check(CSD_NP, {CSD_PINV}, exact)


def _subset(bench: Bench, H: np.ndarray, u: np.ndarray, work: float) -> tuple[list[Contender], dict]:
    """ForceFinder's manual Tikhonov against fbsfast (fixed lam and GCV) on SUB_LINES x SUB_CASES."""
    nl = min(SUB_LINES, H.shape[0])
    Hs, Us = np.ascontiguousarray(H[:nl]), np.ascontiguousarray(u[:nl, :, :SUB_CASES])
    mu = 1e-3 * float(np.mean(np.linalg.svd(Hs, compute_uv=False)[:, 0] ** 2))  # ForceFinder's default
    lam = np.sqrt(mu)          # ForceFinder's filter is s / (s^2 + mu): fbsfast's lam^2 = mu
    freq = np.arange(1.0, nl + 1.0)
    frf = fbsfast.FRF(freq, Hs, CHANNELS, FORCES)
    op = fbsfast.Operating.spectra(freq, Us, CHANNELS)
    th = bench.threads
    cs = [
        Contender(SUB_FIX, lambda: tpa.blocked_forces(frf, op, lam=lam, threads=th), "fbsfast",
                  f"lam = sqrt(mu), mu = {mu:.3g} (ForceFinder's convention)", to_lines=_values, work=work),
        Contender(SUB_GCV, lambda: tpa.blocked_forces(frf, op, method="tikhonov", choice="gcv", threads=th),
                  "fbsfast", "lam per line by GCV", to_lines=_values, work=work),
    ]
    info: dict = {"nl": nl, "mu": mu, "frf": frf, "op": op, "lam": lam}
    ffr, ok, why = _forcefinder()
    if not ok:
        c = Contender(FF_ROW + " (not installed)", None, "forcefinder", why, work=work)
        c.measured, c.runs = Measured(float("nan"), [float("nan")], 0.0), 0
        info["ff"] = c
        return cs, info
    # the forces of the first case, for the error check (its object build takes ~10 s, untimed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref0 = ffr.tikhonov(None, Hs, Us[:, :, :1], mu)
        with PeakMemory() as mem:
            t = ffr.run_forcefinder_benchmark(Hs, Us, method="tikhonov", lam=mu, repeats=bench.repeat)
    c = Contender(FF_ROW, None, "forcefinder",
                  f"LinearSourcePathReceiver.manual_inverse(method='tikhonov'), one object per case; the sum over "
                  f"the {SUB_CASES} cases of the best of {bench.repeat} inverse calls each "
                  "(run_forcefinder_benchmark); the object build excluded; peak memory includes the builds",
                  work=work)
    c.measured, c.runs = Measured(t, [t], mem.extra_mb), bench.repeat
    info.update(ff=c, ref0=ref0, why=why)
    return cs, info


def run(bench: Bench) -> CaseResult:
    nf = max(SUB_LINES, NF // bench.div)
    th = bench.threads
    d = _data(nf)
    H, u = d["H"], d["u"]
    freq = np.linspace(1.0, 2048.0, nf)
    frf = fbsfast.FRF(freq, H, CHANNELS, FORCES)
    op = fbsfast.Operating.spectra(freq, u, CHANNELS)
    u_mb = u.nbytes / MB
    # the ForceFinder subset (small copies) before the big arrays go
    sub_work = min(SUB_LINES, nf) * SUB_CASES / (nf * CASES)
    sub, sub_info = _subset(bench, H, u, sub_work)
    sub_exact = np.ascontiguousarray(d["f"][:sub_info["nl"], :, :SUB_CASES])

    # where the memory above the output goes: the selection of the indicators (untimed)
    release_memory()
    with PeakMemory() as mem:
        sel = np.ascontiguousarray(op.sel(CHANNELS).data)
    sel_mb, sel_contig = mem.extra_mb, op.sel(CHANNELS).data.flags.c_contiguous
    del sel
    release_memory()
    cs, check = _spectra(bench, d, frf, op)
    interleave("16", cs, bench.repeat, check)
    truth = dict(check.truth)
    del check
    release_memory()

    # the CSD form: S = u u^H / cases, the exact force CSD f f^H / cases
    S = op.to_csd()
    f = d.pop("f")
    exact_csd = np.empty((nf, N, N), dtype=np.complex128)
    for s in range(0, nf, CHUNK):
        exact_csd[s:s + CHUNK] = f[s:s + CHUNK] @ f[s:s + CHUNK].conj().transpose(0, 2, 1) / CASES
    del f, op, u
    d.pop("u")
    release_memory()
    ccs, ccheck = _csd(bench, H, frf, S, exact_csd)
    interleave("16", ccs, bench.repeat, ccheck)
    truth.update(ccheck.truth)
    del ccheck, exact_csd, S
    release_memory()

    # the subset: fbsfast rows interleaved, the error of every row against ForceFinder's first case
    ff: Contender = sub_info["ff"]
    scheck = _Check(SUB_FIX, set(), sub_exact)
    interleave("16", sub, bench.repeat, scheck)
    truth.update(scheck.truth)
    if "ref0" in sub_info:  # ForceFinder's first case against fbsfast's fixed-lam forces (outside the timing)
        fix = tpa.blocked_forces(sub_info["frf"], sub_info["op"], lam=sub_info["lam"], threads=th).values
        ff.error = max_rel_err(sub_info["ref0"], fix[:, :, :1])
        ff.note += f"; error: its case 0 against {SUB_FIX}"
    res = CaseResult("16", f"component TPA: blocked forces, {nf} lines, {M} indicators x {N} forces (8 points x "
                     f"6 DoF), {CASES} operating cases; CSD {M} x {M}", nf,
                     {"nf": nf, "indicators": M, "forces": N, "cases": CASES, "decades": DECADES, "noise": NOISE,
                      "bands": BANDS, "subset": [sub_info["nl"], SUB_CASES]},
                     nf * N * CASES * 16, cs + ccs + sub + [ff], NP_ALL, FB_TIK)
    res.notes.append(f"memory: Operating.sel(indicators), the selection identify_forces makes of the responses "
                     f"(u is {u_mb:,.0f} MB), adds {sel_mb:,.0f} MB: every channel in order is a view "
                     f"({'C-contiguous' if sel_contig else 'strided'}), read in place by the kernel; any other "
                     "selection is one copy of the selected channels.")
    return _finish(res, bench, nf, truth, sub_info, sub, ff)


def _finish(res: CaseResult, bench: Bench, nf: int, truth: dict[str, float], sub_info: dict, sub: list[Contender],
            ff: Contender) -> CaseResult:
    best = {c.name: c.measured.best for c in res.contenders}
    cores = bench.cores()
    # targets
    res.targets.append(Target(f"{FB_TIK} vs {NP_ALL}", best[NP_ALL] / best[FB_TIK], TARGET_NUMPY, "x"))
    nl = sub_info["nl"]
    if np.isfinite(ff.measured.best):
        # the target is on the case's data: ForceFinder cannot run the full case (one object per case,
        # ~10 s to build each), so its time per line·case on the subset stands for it; fbsfast's subset
        # rows (4 cases: the per-line factorisation dominates) are shown beside it, not held to it
        ff_lc = ff.measured.best / (nl * SUB_CASES)
        res.targets.append(Target(f"{FB_TIK} (full case) vs ForceFinder tikhonov (fixed lam), per line·case",
                                  ff_lc / (best[FB_TIK] / (res.nf * CASES)), TARGET_FF, "x"))
        res.notes.append(f"on the subset alone (4 cases, where the per-line factorisation is most of fbsfast's "
                         f"time): {SUB_GCV} {ff.measured.best / best[SUB_GCV]:.1f}x and {SUB_FIX} "
                         f"{ff.measured.best / best[SUB_FIX]:.1f}x ForceFinder")
    else:
        res.notes.append(f"ForceFinder: {ff.note}; its rows and targets are left out of this run.")
    out_mb = res.output_bytes / MB
    res.targets.append(Target(f"peak memory of {FB_TIK} (output {out_mb:.0f} MB + {MEMORY_SLACK_MB:g} MB)",
                              res.get(FB_TIK).measured.peak_mb, out_mb + MEMORY_SLACK_MB, "MB"))
    # the floor of the Tikhonov-GCV row: read H and u, write f; a thin SVD and the two products per line
    m, n, c = M, N, CASES
    svd = (4 * m * n**2 + 22 * n**3) * 4
    attach_roofline(res, bench, Work(nf * 16 * (m * n + m * c + n * c), nf * (svd + 8 * n * m * c + 8 * n * n * c),
                                     f"read H and u, write f; per line a thin complex SVD, (4 m n^2 + 22 n^3) x 4 = "
                                     f"{svd / 1e6:.1f} Mflop (Golub & Van Loan's R-SVD order, x4 for complex "
                                     f"arithmetic), U^H u (8 n m c) and V (Phi U^H u) (8 n n c)"))
    attach_threads(res, FB_TIK, FB_TIK1, bench)
    # per line and per core
    full = [x for x in res.contenders if x.work == 1.0 and np.isfinite(x.measured.best)]
    res.notes.append("us per line (lines per second): " + "; ".join(
        f"{x.name} {x.measured.best / nf * 1e6:,.0f} ({nf / x.measured.best:,.0f})" for x in full))
    one = best[NP_ONE]
    res.notes.append(
        f"per core (one thread against numpy on one BLAS thread, {one / nf * 1e6:,.0f} us/line): "
        f"pinv {one / best[FB_PINV1]:.2f}x, tikhonov + GCV {one / best[FB_TIK1]:.2f}x, tsvd + GCV "
        f"{one / best[FB_TSVD1]:.2f}x; on {cores} cores fbsfast tikhonov + GCV is {best[NP_ALL] / best[FB_TIK]:.2f}x "
        f"numpy on all BLAS threads ({best[NP_ONE] / best[NP_ALL]:.2f}x from numpy's threads).")
    np_best = min(best[NP_ALL], best[NP_ONE])
    res.notes.append(f"against numpy's best of its two rows ({np_best:.3f} s; OpenBLAS's threads collapse when the "
                     f"other core is busy): {FB_TIK} {np_best / best[FB_TIK]:.2f}x, {FB_TSVD} "
                     f"{np_best / best[FB_TSVD]:.2f}x, {FB_PINV} {np_best / best[FB_PINV]:.2f}x.")
    res.notes.append(
        "error against the exact forces (relative Frobenius over the stack; 1 % noise, singular values over "
        f"{DECADES:g} decades): " + "; ".join(f"{k} {v:.3f}" for k, v in truth.items())
        + ". The pinv rows amplify the noise by the small singular values; the regularised rows have no numpy "
        "equal (their error column is empty) and are compared with the exact forces here.")
    res.notes.append(f"the CSD rows' errors are against {CSD_NP} and their truth is the exact force CSD f f^H / "
                     f"{CASES}; lines/s and t / t_fbsfast of the CSD rows count the same {nf} lines.")
    # the subset
    per = {x.name: x.measured.best / (nl * SUB_CASES) * 1e6 for x in [*sub, ff] if np.isfinite(x.measured.best)}
    text = (f"ForceFinder subset: the first {nl} lines x {SUB_CASES} cases (ForceFinder builds one "
            f"LinearSourcePathReceiver per case, each about 10 s at 256 lines: excluded from its time, as "
            "run_forcefinder_benchmark does by default); rows marked 'subset' have lines/s and t / t_fbsfast per "
            f"line·case scaled to the full case; us per line·case: "
            + "; ".join(f"{k.split(': ', 1)[1]} {v:,.1f}" for k, v in per.items()))
    res.notes.append(text + f"; the ForceFinder row's error is against {SUB_FIX}.")
    full_lc = best[FB_TIK] / (nf * CASES) * 1e6
    res.notes.append(f"at full size {FB_TIK} takes {full_lc:.2f} us per line·case"
                     + (f", {ff.measured.best / (nl * SUB_CASES) * 1e6 / full_lc:,.0f}x less than ForceFinder on the "
                        "subset" if np.isfinite(ff.measured.best) else ""))
    return res
