"""Case 11: the virtual point transformation (van der Seijs et al. 2013; the point FRFs of §4.4) of a measured body."""

from __future__ import annotations

import numpy as np

from data import random_complex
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
    """Virtual point transformation of a measured body (van der Seijs et al. 2013; the point FRFs of §4.4): a few
    instrumented interfaces among many passed-through channels."""
    from scipy.linalg import block_diag

    from fbsfast import vpt

    s = SIZES
    nf, n_vp, n_s, n_i = bench.nf("c11_nf"), s["c11_vps"], s["c11_sensors"], s["c11_impacts"]
    p_out, p_in = s["c11_pass_out"], s["c11_pass_in"]
    rng = np.random.default_rng(0)
    labels, pos, dirs, groups, ilabels, ipos, idirs, igroups, points = [], [], [], [], [], [], [], [], []
    for v in range(n_vp):
        c = rng.uniform(-1, 1, 3)
        points.append(vpt.VirtualPoint(f"VP{v}", c))
        for k in range(n_s):
            p = c + 0.05 * rng.standard_normal(3)
            for d, e in zip("XYZ", np.eye(3)):
                labels.append(f"v{v}s{k}:+{d}"), pos.append(p), dirs.append(e), groups.append(f"VP{v}")
        for k in range(n_i):
            e = rng.standard_normal(3)
            ilabels.append(f"v{v}i{k}:S"), ipos.append(c + 0.05 * rng.standard_normal(3))
            idirs.append(e / np.linalg.norm(e)), igroups.append(f"VP{v}")
    for k in range(p_out):
        labels.append(f"body{k}:+Z"), pos.append(np.zeros(3)), dirs.append(np.eye(3)[2]), groups.append(None)
    for k in range(p_in):
        ilabels.append(f"drive{k}:+Z"), ipos.append(np.zeros(3)), idirs.append(np.eye(3)[2]), igroups.append(None)
    ch = vpt.Channels(tuple(labels), np.array(pos), np.array(dirs), tuple(groups))
    imp = vpt.Channels(tuple(ilabels), np.array(ipos), np.array(idirs), tuple(igroups))
    V = vpt.VPT(ch, imp, points)
    Y = random_complex(rng, (nf, len(ch), len(imp)))
    # the dense matrices pyFBS builds (block-diagonal IDMs plus identity for the other channels)
    Tu = block_diag(*[V.Tu[p.name] for p in points], np.eye(p_out))
    Tf = block_diag(*[V.Tf[p.name] for p in points], np.eye(p_in))
    g_o, g_i = 3 * n_s * n_vp, n_i * n_vp
    Tu_g, Tf_g = Tu[: 6 * n_vp, :g_o], Tf[:g_i, : 6 * n_vp]

    def hand() -> np.ndarray:
        out = np.empty((nf, 6 * n_vp + p_out, 6 * n_vp + p_in), complex)
        Yg = Y[:, :g_o, :g_i]
        out[:, : 6 * n_vp, : 6 * n_vp] = Tu_g @ Yg @ Tf_g
        out[:, : 6 * n_vp, 6 * n_vp:] = Tu_g @ Y[:, :g_o, g_i:]
        out[:, 6 * n_vp:, : 6 * n_vp] = Y[:, g_o:, :g_i] @ Tf_g
        out[:, 6 * n_vp:, 6 * n_vp:] = Y[:, g_o:, g_i:]
        return out

    th = bench.threads
    cs = [
        Contender("pyFBS VPT.apply_VPT (Tu @ Y @ Tf)", lambda: Tu @ Y @ Tf, "numpy",
                  "dense Tu, Tf with identity blocks for the passed-through channels, as pyFBS builds them"),
        Contender("fbsfast VPT.transform", lambda: V.transform(Y, threads=th), "fbsfast",
                  "block products in Rust, passed-through channels gathered"),
        Contender("fbsfast VPT.transform, threads=1", lambda: V.transform(Y, threads=1), "fbsfast", "one core"),
        Contender("hand-optimised numpy (blocks)", hand, "numpy", "the four blocks, BLAS matmuls"),
    ]
    check = ErrorCheck(cs[0].name)
    interleave("11", cs, bench.repeat, check)
    res = CaseResult("11", f"virtual point transformation, {nf} lines, {n_vp} VPs x ({n_s} triaxial sensors, "
                     f"{n_i} impacts) + {p_out} outputs / {p_in} inputs passed through", nf,
                     {"nf": nf, "vps": n_vp, "channels": len(ch), "impacts": len(imp)},
                     nf * Tu.shape[0] * Tf.shape[1] * 16, cs, cs[0].name, "fbsfast VPT.transform")
    no, ni = Tu.shape[0], Tf.shape[1]
    attach_roofline(res, bench, Work(nf * 16 * (Y.shape[1] * Y.shape[2] + no * ni),
                                     nf * 8 * (Tu_g.shape[0] * g_o * g_i + Tu_g.shape[0] * g_i * Tf_g.shape[1]
                                               + Tu_g.shape[0] * g_o * p_in + p_out * g_i * Tf_g.shape[1]),
                                     "read Y, write the transformed Y; the block products Tu Y Tf"))
    attach_threads(res, "fbsfast VPT.transform", "fbsfast VPT.transform, threads=1", bench)
    res.targets.append(Target("fbsfast VPT >= 3x faster than pyFBS's dense Tu @ Y @ Tf",
                              res.speedup(cs[0].name, "fbsfast VPT.transform"), 3.0, "x"))
    return res
