"""Case 12: a connector sweep on road-noise M in one Rust call vs a numpy loop."""

from __future__ import annotations

import numpy as np

import fbsfast
from harness import (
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
    measure,
)


def run(bench: Bench) -> CaseResult:
    """Connector sweep: the road-noise mic response for many bushing
    stiffness sets (one Rust call) against a loop of couplings."""
    from fbsfast import sensitivity as sens
    from fbsfast.datasets import road_noise

    size = "S" if bench.quick else SIZES["c12_size"]
    P = max(8, SIZES["c12_variants"] // bench.div)
    n_cmp = max(4, SIZES["c12_compare"] // bench.div)
    ds = road_noise(size, seed=0, threads=bench.threads)
    asm = ds.assembly()
    springs = [c.name for c in asm.connections if isinstance(c.connector, fbsfast.Spring)]
    rng = np.random.default_rng(0)
    variants = [{f"stiffness.{n}": float(10 ** rng.uniform(4.5, 6.5)) for n in springs} for _ in range(P)]
    outs, ins = ["B/mic:reri:S"], [f"A/{x}" for x in ("ti_l:INP:+Z", "ti_l:INP:+RX")]
    th = bench.threads
    sub = variants[:n_cmp]
    # the numpy peer gets the gathered blocks for free (a careful user would gather once too)
    base = sens.variant_flexibility(asm, sub)
    G = base[0][:, 0, :]                       # (n_cmp, m): the springs are frequency independent
    C, X, Yy, D = base[3].blocks(outs, ins, threads=th)
    eye = np.arange(C.shape[1])

    def numpy_loop() -> np.ndarray:
        out = np.empty((len(sub),) + D.shape, complex)
        for v in range(len(sub)):
            Cv = C.copy()
            Cv[:, eye, eye] += G[v]
            out[v] = D - X @ np.linalg.solve(Cv, Yy)
        return out

    def fbsfast_loop() -> np.ndarray:
        return np.stack([sens.apply(asm, v).couple(outs, ins, method="lu", threads=th).data for v in sub])

    cs = [
        Contender("numpy loop (hand solve per variant)", numpy_loop, "numpy",
                  "D - x @ np.linalg.solve(Cc + Γ_v, y) per variant, blocks gathered once beforehand"),
        Contender("fbsfast sweep (one call)", lambda: sens.sweep(asm, outs, ins, sub, threads=th).data,
                  "fbsfast", "parameters to Γ, blocks gathered once, (variant, line) tasks in Rust"),
        Contender("fbsfast sweep (one call), threads=1", lambda: sens.sweep(asm, outs, ins, sub, threads=1).data,
                  "fbsfast", "one core"),
        Contender("Python loop over fbsfast couple", fbsfast_loop, "fbsfast",
                  "apply() + Assembly.couple(method='lu') per variant"),
    ]
    check = ErrorCheck(cs[0].name)
    interleave("12", cs, bench.repeat, check)
    nf = ds.freq.size
    res = CaseResult("12", f"connector sweep, road-noise {size} ({nf} lines, {ds.interface_dofs} interface DoFs): "
                     f"mic response, {len(springs)} bushing stiffnesses varied, {n_cmp} variants "
                     "(lines/s = variant-lines per second)", nf * n_cmp,
                     {"size": size, "variants": n_cmp, "springs": len(springs)},
                     n_cmp * nf * 2 * 16, cs, cs[0].name, "fbsfast sweep (one call)")
    m_ = C.shape[1]
    p_, q_ = D.shape[1], D.shape[2]
    attach_roofline(res, bench, Work(16 * (nf * (m_ * m_ + p_ * m_ + m_ * q_ + p_ * q_) + n_cmp * nf * p_ * q_),
                                     n_cmp * nf * (8 / 3 * m_**3 + 8 * m_ * m_ * q_ + 8 * p_ * m_ * q_),
                                     "the blocks read once, every variant's output written; an LU, a solve and a "
                                     "product per variant and line"))
    attach_threads(res, "fbsfast sweep (one call)", "fbsfast sweep (one call), threads=1", bench)
    full = measure(lambda: sens.sweep(asm, outs, ins, variants, threads=th).data, 1)
    res.notes.append(f"all {P} variants in one sweep: {full.best:.1f} s "
                     f"({P * nf / full.best:,.0f} variant-lines/s), peak +{full.peak_mb:.0f} MB")
    res.targets.append(Target(f"{P} variants of the {size} mic response in one sweep", full.best,
                              30.0 if not bench.quick else 60.0, "s"))
    res.targets.append(Target("fbsfast sweep >= 1.5x faster than the Python loop over couple",
                              res.speedup("Python loop over fbsfast couple", "fbsfast sweep (one call)"), 1.5, "x"))
    return res
