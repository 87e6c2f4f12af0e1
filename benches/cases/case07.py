"""Case 7: modal FRF synthesis (eq. 4.41), 4096 lines x 200 outputs x 60 inputs x
200 modes: ``ModalModel.frf`` vs einsum references."""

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
)


def run(bench: Bench) -> CaseResult:
    s = SIZES
    nf, p, q, r = bench.nf("c7_nf"), s["c7_out"], s["c7_in"], s["c7_modes"]
    rng = np.random.default_rng(0)
    n = p + q
    phi = rng.standard_normal((n, r)) / np.sqrt(n)
    fr = np.sort(rng.uniform(5.0, 2000.0, r))
    model = fbsfast.ModalModel(fr, phi, [f"d{i}:+Z" for i in range(n)], damping=0.025)
    freq = np.linspace(1.0, 1000.0, nf)
    outs, ins = model.dofs[:p], model.dofs[p:]
    th = bench.threads
    # modal receptances (cheap, shared by every contender's formula)
    w, wr, z = 2 * np.pi * freq, 2 * np.pi * fr, 0.025
    d = 1.0 / (wr[None, :] ** 2 - w[:, None] ** 2 + 2j * z * wr[None, :] * w[:, None])
    L, R = phi[:p], phi[p:]

    cs = [
        Contender("numpy einsum (pyFBS frf_synth style)", lambda: np.einsum("or,kr,ir->koi", L, d, R), "numpy",
                  "np.einsum('or,kr,ir->koi', phi_o, d, phi_i) on precomputed modal receptances"),
        Contender("fbsfast ModalModel.frf", lambda: model.frf(freq, outs, ins, threads=th).data, "fbsfast",
                  "includes computing the modal receptances"),
        Contender("fbsfast ModalModel.frf, threads=1", lambda: model.frf(freq, outs, ins, threads=1).data,
                  "fbsfast", "one core"),
        Contender("numpy einsum optimize=True", lambda: np.einsum("or,kr,ir->koi", L, d, R, optimize=True),
                  "numpy", "einsum's BLAS contraction path"),
    ]
    check = ErrorCheck(cs[0].name)
    interleave("7", cs, bench.repeat, check)
    res = CaseResult("7", f"modal synthesis, {nf} lines x {p} outputs x {q} inputs x {r} modes", nf,
                     {"nf": nf, "outputs": p, "inputs": q, "modes": r}, nf * p * q * 16, cs, cs[0].name,
                     "fbsfast ModalModel.frf")
    # write the output once; a complex multiply-add per (line, output, input, mode)
    attach_roofline(res, bench, Work(nf * p * q * 16, 8.0 * nf * p * q * r,
                                     "write H; one complex multiply-add per line, output, input and mode"))
    attach_threads(res, "fbsfast ModalModel.frf", "fbsfast ModalModel.frf, threads=1", bench)
    res.targets.append(Target("fbsfast synthesis >= 5x faster than the einsum reference",
                              res.speedup(cs[0].name, "fbsfast ModalModel.frf"), 5.0, "x"))
    return res
