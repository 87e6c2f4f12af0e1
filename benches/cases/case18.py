"""Case 18: confidence bands — uncertainty of a coupled FRF (issue 15).

Two parts, both on the road-noise vehicle (seed 0), the cabin microphone
``B/mic:reri:S`` from the two tyre-patch inputs of the left front wheel, the
body B measured with a 1 % relative random error (``FRFUncertainty.relative``):

* **first-order propagation** on L (4096 lines, interface 60 DoFs):
  ``fbsfast.uncertainty.propagate`` (one factorisation per line, the
  adjoint products ``L``, ``R`` and the variance sandwich) against the
  coupling itself (``Assembly.couple``, ``method="lu"``) — the target is a
  cost of at most 3 couplings — and against numpy given its best case: the
  interface blocks ``Cc``, ``x``, ``y``, ``D`` and B's variances at the
  entries needed already gathered (made before the timing), two batched
  ``np.linalg.solve`` and the sandwich ``|L|² var |R|²`` by stacked
  matmuls;
* **Monte Carlo** on M (2048 lines, interface 30 DoFs), 1000 samples in one
  call (``fbsfast.uncertainty.monte_carlo``; target under 30 s), against
  the numpy Monte Carlo of the same model (complex normal draws of B's
  needed entries, added to the gathered blocks through the signed Boolean
  maps, batched ``np.linalg.solve``) on the first 16 lines, scaled per
  line.
"""

from __future__ import annotations

import time

import numpy as np

from fbsfast import uncertainty as U
from harness import (
    Bench,
    CaseResult,
    Contender,
    ErrorCheck,
    Target,
    Work,
    attach_roofline,
    attach_threads,
    interleave,
    one_blas_thread,
    release_memory,
)

OUTS = ["B/mic:reri:S"]
INS = ["A/ti_l:INP:+Z", "A/ti_l:INP:+RX"]
LEVEL = 0.01
N_MC = 1000
MC_SUB = 16                    # lines of the numpy Monte Carlo
TARGET_LINEAR, TARGET_MC = 3.0, 30.0

COUPLE, COUPLE1 = "fbsfast Assembly.couple (lu)", "fbsfast Assembly.couple (lu), threads=1"
LINEAR, LINEAR1 = "fbsfast uncertainty.propagate", "fbsfast uncertainty.propagate, threads=1"
NUMPY_LINEAR = "numpy first-order propagation (blocks given)"
NUMPY_LINEAR1 = "numpy first-order propagation (blocks given), 1 BLAS thread"
MC, MC1 = f"fbsfast monte_carlo, {N_MC} samples (M)", f"fbsfast monte_carlo, {N_MC} samples (M), threads=1"
NUMPY_MC = f"numpy Monte Carlo, {N_MC} samples (M, {MC_SUB} lines)"


def _numpy_linear(C, X, Yy, var, part) -> np.ndarray:
    """First-order std: ``a = x Z``, ``b = Z y``, ``L = E_o − a B_r``, ``R = E_i − B_cᵀ b``, ``√(|L|² v |R|²)``."""
    b = np.linalg.solve(C, Yy)
    a = np.linalg.solve(C.transpose(0, 2, 1), X.transpose(0, 2, 1)).transpose(0, 2, 1)
    L = part.E_o[None] - a @ part.B_r
    R = part.E_i[None] - np.swapaxes(part.B_c, 0, 1)[None] @ b
    return np.sqrt((np.abs(L) ** 2 @ var) @ np.abs(R) ** 2)


def _numpy_mc(C, X, Yy, D, sig, part, n, seed) -> np.ndarray:
    """The std of ``D − x C⁻¹ y`` over ``n`` perturbations of B's part (its rows: the output and the
    interface; columns: the interface) entering through ``G = [[D, x], [y, Cc]] += P δ Q``."""
    rng = np.random.default_rng(seed)
    p = X.shape[1]
    P = np.concatenate([part.E_o, part.B_r], axis=0)           # (p + m, r)
    Q = np.concatenate([part.E_i.T, part.B_c], axis=0).T       # (c, q + m)
    nf = C.shape[0]
    out = np.empty((n, nf) + D.shape[1:], dtype=complex)
    chunk = 100
    for s0 in range(0, n, chunk):
        k = min(chunk, n - s0)
        z = (rng.standard_normal((k, nf) + sig.shape[1:]) + 1j * rng.standard_normal((k, nf) + sig.shape[1:]))
        dG = P @ (z * (sig / np.sqrt(2))[None]) @ Q                # (k, nf, p + m, q + m)
        q = D.shape[2]
        Cs, Xs, Ys, Ds = (C[None] + dG[..., p:, q:], X[None] + dG[..., :p, q:], Yy[None] + dG[..., p:, :q],
                          D[None] + dG[..., :p, :q])
        out[s0:s0 + k] = Ds - Xs @ np.linalg.solve(Cs, Ys)
    return np.sqrt(np.mean(np.abs(out - out.mean(axis=0)) ** 2, axis=0))


def _linear_part(bench: Bench, size: str, check_fns: dict) -> tuple[list[Contender], int, int, float]:
    """The first-order rows on ``size``; returns them with the lines, the interface size and the generation time."""
    from fbsfast.datasets import road_noise

    th = bench.threads
    t0 = time.perf_counter()
    big = road_noise(size, seed=0, threads=th)
    gen = time.perf_counter() - t0
    asm = big.assembly()
    unc = {"B": U.FRFUncertainty.relative(big.B, LEVEL)}
    nf = big.B.n_lines
    # numpy's best case: the blocks and the variances at the needed entries, gathered before the timing
    C, X, Yy, _ = asm.blocks(OUTS, INS, threads=th)
    part = _Part(asm, big.B, LEVEL)
    var = part.var
    ref_std = U.propagate(asm, OUTS, INS, unc, threads=th).std
    check_fns[LINEAR] = lambda r: (r.std, ref_std)
    check_fns[NUMPY_LINEAR] = lambda r: (r, ref_std)
    check_fns[NUMPY_LINEAR1] = lambda r: (r, ref_std)
    cs = [
        Contender(COUPLE, lambda: asm.couple(OUTS, INS, method="lu", threads=th), "fbsfast",
                  f"the coupling alone ({size}: {nf} lines, interface {asm.n_pairs})"),
        Contender(COUPLE1, lambda: asm.couple(OUTS, INS, method="lu", threads=1), "fbsfast", "one core"),
        Contender(LINEAR, lambda: U.propagate(asm, OUTS, INS, unc, threads=th), "fbsfast",
                  "from the Assembly: blocks, one factorisation per line, L and R, the variance sandwich"),
        Contender(LINEAR1, lambda: U.propagate(asm, OUTS, INS, unc, threads=1), "fbsfast", "one core"),
        Contender(NUMPY_LINEAR, lambda: _numpy_linear(C, X, Yy, var, part), "numpy",
                  "blocks and variances given (gathered before the timing), two batched np.linalg.solve, "
                  "stacked matmuls"),
        Contender(NUMPY_LINEAR1, one_blas_thread(lambda: _numpy_linear(C, X, Yy, var, part)), "numpy",
                  "the same on one BLAS thread (threadpoolctl limits=1): the per-core reference"),
    ]
    return cs, nf, asm.n_pairs, gen


def _mc_part(bench: Bench, size: str, check_fns: dict) -> tuple[list[Contender], int, int, float]:
    """The Monte Carlo rows on ``size``; returns them with the lines, the numpy subset and the generation time."""
    from fbsfast.datasets import road_noise

    th = bench.threads
    t0 = time.perf_counter()
    mid = road_noise(size, seed=0, threads=th)
    gen = time.perf_counter() - t0
    asm = mid.assembly()
    unc = {"B": U.FRFUncertainty.relative(mid.B, LEVEL)}
    nfm = mid.B.n_lines
    sub = slice(0, min(MC_SUB, nfm))
    Cm, Xm, Ym, Dm = (b[sub].copy() for b in asm.blocks(OUTS, INS, threads=th))
    part = _Part(asm, mid.B, LEVEL)
    sig = np.sqrt(part.var[sub])
    lin = U.propagate(asm, OUTS, INS, unc, threads=th).std
    # Monte Carlo against Monte Carlo: fbsfast's (every line) is the reference of numpy's (its first lines);
    # against the first-order std the median ratio goes into a note (the max is where linearisation fails)
    seen = {}

    def mc_ref(r):
        seen["mc"] = r.std
        seen["ratio"] = float(np.median(r.std / lin))
        return r.std, r.std

    check_fns[MC] = mc_ref
    check_fns[NUMPY_MC] = lambda r: (r, seen["mc"])
    check_fns["_seen"] = seen
    n_sub = sub.stop - sub.start
    cs = [
        Contender(MC, lambda: U.monte_carlo(asm, OUTS, INS, unc, n=N_MC, seed=1, threads=th), "fbsfast",
                  f"one call: {N_MC} x {nfm} (sample, line) solves, statistics per line in the core; 2 runs only "
                  "(a long row)", max_repeat=2),
        Contender(MC1, lambda: U.monte_carlo(asm, OUTS, INS, unc, n=N_MC, seed=1, threads=1), "fbsfast",
                  "one core; 1 runs only (a long row)", max_repeat=1),
        Contender(NUMPY_MC, lambda: _numpy_mc(Cm, Xm, Ym, Dm, sig, part, N_MC, 1), "numpy",
                  f"blocks given; numpy draws, dense maps, batched solve on the first {n_sub} lines; scaled per "
                  "line; 2 runs only (a long row)", max_repeat=2, work=n_sub / nfm),
    ]
    return cs, nfm, n_sub, gen


class _Part:
    """B's part of the query from the public Assembly API: its rows (the output, then its interface DoFs) and
    columns (its interface DoFs; the inputs are on A), ``E_o``, ``E_i`` and the signed Boolean ``B_r``,
    ``B_c`` on them, and the variances of the 1 % relative model at those entries."""

    def __init__(self, asm, frf, level: float):
        iface = asm.interface_dofs("B")
        out = [x.partition("/")[2] for x in OUTS]
        rows = list(dict.fromkeys(out + iface))
        cols = list(iface)
        m = asm.n_pairs
        ri, ci = {x: k for k, x in enumerate(rows)}, {x: k for k, x in enumerate(cols)}
        self.E_o = np.zeros((len(OUTS), len(rows)))
        for o, x in enumerate(out):
            self.E_o[o, ri[x]] = 1.0
        self.E_i = np.zeros((len(cols), len(INS)))          # no input on B
        self.B_r, self.B_c = np.zeros((m, len(rows))), np.zeros((m, len(cols)))
        j = 0
        for c in asm.connections:
            for k in range(len(c.a_dofs)):
                for sub, lab, w in ((c.a, c.a_dofs[k], 1.0), (c.b, None if c.b is None else c.b_dofs[k], -1.0)):
                    if sub == "B":
                        self.B_r[j, ri[lab]] += w
                        self.B_c[j, ci[lab]] += w
                j += 1
        H = frf.data[:, frf.output_index(rows)][:, :, frf.input_index(cols)]
        self.var = np.ascontiguousarray((level * np.abs(H)) ** 2)


class _StdCheck(ErrorCheck):
    """The std rows against fbsfast's first-order std (max relative error over lines and entries)."""

    def __init__(self, fns: dict):
        super().__init__("")
        self.fns = fns

    def __call__(self, c: Contender, result) -> None:
        if c.name in self.fns:
            arr, ref = self.fns[c.name](result)
            k = min(arr.shape[0], ref.shape[0])
            self.errors[c.name] = float(np.max(np.abs(arr[:k] - ref[:k]) / np.abs(ref[:k])))


def run(bench: Bench) -> CaseResult:
    sizes = ("S", "S") if bench.quick else ("L", "M")
    fns: dict = {}
    check = _StdCheck(fns)
    cs, nf, m, gen_l = _linear_part(bench, sizes[0], fns)
    interleave("18", cs, bench.repeat, check)
    release_memory()
    mc_cs, nfm, n_sub, gen_m = _mc_part(bench, sizes[1], fns)
    interleave("18", mc_cs, bench.repeat, check)
    best = {c.name: c.measured.best for c in cs + mc_cs}
    ratio = fns["_seen"].get("ratio", float("nan"))

    res = CaseResult("18", f"Confidence bands: first-order propagation ({sizes[0]}, {nf} lines) and {N_MC} "
                     f"Monte Carlo samples ({sizes[1]}, {nfm} lines), mic from two tyre inputs", nf,
                     {"linear_size": sizes[0], "mc_size": sizes[1], "level": LEVEL, "samples": N_MC,
                      "numpy_mc_lines": n_sub},
                     nf * 2 * 8, cs + mc_cs, NUMPY_LINEAR, LINEAR)
    res.targets.append(Target(f"{LINEAR} / {COUPLE} (cost of the propagation in couplings)",
                              best[LINEAR] / best[COUPLE], TARGET_LINEAR, "x_max"))
    res.targets.append(Target(f"{MC}", best[MC], TARGET_MC, "s"))
    res.notes.append(f"per core: propagate {best[LINEAR1] / best[COUPLE1]:.2f} couplings on one thread, "
                     f"{best[NUMPY_LINEAR1] / best[LINEAR1]:.2f}x numpy on one BLAS thread; "
                     f"Monte Carlo {best[MC1] / (N_MC * nfm) * 1e6:.1f} us per (sample, line) on one core; "
                     f"numpy Monte Carlo {best[NUMPY_MC] / (N_MC * n_sub) * 1e6:.1f} us per (sample, line) "
                     f"({best[NUMPY_MC] / n_sub * nfm / best[MC]:.1f}x fbsfast's time at the full {nfm} lines).")
    res.notes.append("errors: the linear rows' std against fbsfast's first-order std (two transcriptions); the "
                     f"numpy Monte Carlo's std against fbsfast's Monte Carlo on its {n_sub} lines (two independent "
                     f"samples of {N_MC}: a Monte Carlo error of about {1 / np.sqrt(2 * N_MC):.1%} each); the "
                     f"median Monte Carlo / first-order std ratio over the lines is {ratio:.3f} "
                     "(the largest deviations are at the lightly damped lines where 1 % errors are no longer small "
                     "against the interface matrix's distance from singularity).")
    res.notes.append(f"dataset generation: {sizes[0]} {gen_l:.1f} s, {sizes[1]} {gen_m:.1f} s (not timed).")
    # the floor of the propagation: read B's entries at the needed rows × columns and the blocks, one LU per
    # line with the two adjoint solves (m³·8/3 + 2·m²·(p + q)·8 flops)
    rows = (1 + m) * m
    attach_roofline(res, bench, Work(nf * 16 * (rows + 2 * m * m + 2 * m * 3),
                                     nf * (8 / 3 * m**3 + 16 * m * m * 3 + 8 * rows * 3),
                                     "read B's needed entries (as |H|² for the relative model) and the blocks; "
                                     "one LU per line and the adjoint solves"))
    attach_threads(res, LINEAR, LINEAR1, bench)
    return res
