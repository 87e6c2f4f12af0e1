"""Case 14: fictitious-mass modal coupling (seed 001, eqs. 1, 5–14) of two frame
components to 4096 lines, at 200 modes per component and at 20: fbsfast's
``ModalCoupling.frf`` (one dense LU of the coupled modal system per line, the
products with the mode rows in Rust), the same solve in numpy (batched
``np.linalg.solve`` over chunks of lines, the modal matrices built per chunk),
and the direct FRF coupling of the same components (LM-FBS of their FRFs,
``Assembly.couple``, the component FRFs given — and, separately, synthesised
from the same modes)."""

from __future__ import annotations

import numpy as np

import fbsfast
from harness import Bench, CaseResult, Contender, ErrorCheck, Work, attach_roofline, attach_threads, interleave

NF = 4096
CHUNK = 64


def plate(nx: int, ny: int, name: str):
    """A grid of steel beams, nx × ny nodes 0.1 m apart (6 DoFs per node)."""
    from fbsfast.models import frame

    xs, ys = np.meshgrid(np.arange(nx) * 0.1, np.arange(ny) * 0.1, indexing="ij")
    nodes = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    idx = np.arange(nx * ny).reshape(nx, ny)
    el = [(idx[i, j], idx[i + 1, j]) for i in range(nx - 1) for j in range(ny)]
    el += [(idx[i, j], idx[i, j + 1]) for i in range(nx) for j in range(ny - 1)]
    return frame(nodes, el, A=2e-4, Iy=2e-9, Iz=2e-9, J=4e-9, damping=(1.0, 2e-6),
                 node_names=[f"{name}{k}" for k in range(nx * ny)]), idx


def run(bench: Bench) -> CaseResult:
    from fbsfast.models.cms import Component, Link, ModalCoupling

    nf = max(64, NF // bench.div)
    th = bench.threads
    A, ia = plate(12, 10, "a")  # 720 DoFs each
    B, ib = plate(12, 10, "b")
    # the edge nodes a[11, j] joined to b[0, j] by bushings in 3 translations (30 link pairs)
    edge = [(f"a{ia[11, j]}", f"b{ib[0, j]}") for j in range(10)]
    dirs = ("+X", "+Y", "+Z")
    a_dofs = [f"{a}:{d}" for a, _ in edge for d in dirs]
    b_dofs = [f"{b}:{d}" for _, b in edge for d in dirs]
    k = 2e6
    freq = np.linspace(2.0, 400.0, nf)
    outs_a, outs_b = [f"a{ia[2, 3]}:+Z", f"a{ia[6, 5]}:+Z"], [f"b{ib[5, 5]}:+Z", f"b{ib[10, 2]}:+Z"]
    ins_a = [f"a{ia[1, 1]}:+Z"]
    outs = [f"A/{x}" for x in outs_a] + [f"B/{x}" for x in outs_b]
    ins = [f"A/{x}" for x in ins_a]
    contenders = []
    systems = {}
    for r in (200, 20):
        ca = Component("A", A, a_dofs, fictitious_mass={"X": 0.5, "Y": 0.5, "Z": 0.5}, n_modes=r)
        cb = Component("B", B, b_dofs, fictitious_mass={"X": 0.5, "Y": 0.5, "Z": 0.5}, n_modes=r)
        links = [Link.spring("bushings", [f"A/{x}" for x in a_dofs], [f"B/{x}" for x in b_dofs], stiffness=k)]
        mc = ModalCoupling([ca, cb], links)
        systems[r] = mc
        Po = mc.rows(outs) @ mc.T
        Pi = mc.rows(ins) @ mc.T
        M, Bm, K = mc.M, mc.B, mc.K + 1j * mc.KE
        w = 2 * np.pi * freq

        def numpy_route(M=M, Bm=Bm, K=K, Po=Po, Pi=Pi, w=w):
            out = np.empty((w.size, Po.shape[0], Pi.shape[0]), complex)
            for s in range(0, w.size, CHUNK):
                ww = w[s:s + CHUNK, None, None]
                W = K[None] - ww**2 * M[None] + 1j * ww * Bm[None]
                X = np.linalg.solve(W, np.broadcast_to(Pi.T, (W.shape[0],) + Pi.T.shape))
                out[s:s + CHUNK] = Po @ X
            return out

        contenders.append(Contender(f"numpy modal coupling, {r} modes each", numpy_route, "numpy",
                                    f"eq. 1 per line: W = K + iK_E - w^2 M + iwB ({mc.n} x {mc.n}), batched "
                                    f"np.linalg.solve over chunks of {CHUNK} lines, then Phi_o @"))
        contenders.append(Contender(f"fbsfast ModalCoupling.frf, {r} modes each",
                                    lambda mc=mc: mc.frf(freq, outs, ins, threads=th).data, "fbsfast",
                                    "one dense LU per line in Rust, Phi_o W^-1 Phi_i^T formed there"))
    # the direct FRF coupling of the same components (exact component FRFs, given)
    fa = A.frf(freq, outs_a + ins_a + a_dofs, ins_a + a_dofs, threads=th)
    fb = B.frf(freq, outs_b + b_dofs, b_dofs, threads=th)
    asm = fbsfast.Assembly()
    asm.add("A", fa)
    asm.add("B", fb)
    asm.connect("A", a_dofs, "B", b_dofs, connector=fbsfast.Spring(k), name="bushings")
    contenders.append(Contender("fbsfast Assembly.couple (FRFs given)",
                                lambda: asm.couple(outs, ins, threads=th).data, "fbsfast",
                                f"LM-FBS of the components' exact FRFs ({len(a_dofs)} pairs); the FRFs "
                                "are computed before the timing"))
    # the same FBS coupling with the component FRFs synthesised from 200 free-interface modes
    ma, mb = A.modal(200), B.modal(200)

    def fbs_from_modes():
        a_ = ma.frf(freq, outs_a + ins_a + a_dofs, ins_a + a_dofs, threads=th)
        b_ = mb.frf(freq, outs_b + b_dofs, b_dofs, threads=th)
        s = fbsfast.Assembly().add("A", a_).add("B", b_)
        s.connect("A", a_dofs, "B", b_dofs, connector=fbsfast.Spring(k), name="bushings")
        return s.couple(outs, ins, threads=th).data

    contenders.append(Contender("fbsfast synthesis + Assembly.couple, 200 free modes each", fbs_from_modes,
                                "fbsfast", "ModalModel.frf of both components, then LM-FBS"))
    # per core: fbsfast on one thread against numpy on one BLAS thread, 200 modes
    from threadpoolctl import threadpool_limits

    mc200 = systems[200]
    numpy200 = contenders[0].fn

    def numpy_one_thread():
        with threadpool_limits(limits=1, user_api="blas"):
            return numpy200()

    contenders.append(Contender("numpy modal coupling, 200 modes, 1 BLAS thread", numpy_one_thread, "numpy",
                                "the same, threadpoolctl limits=1"))
    contenders.append(Contender("fbsfast ModalCoupling.frf, 200 modes, threads=1",
                                lambda: mc200.frf(freq, outs, ins, threads=1).data, "fbsfast", "one core"))
    check = ErrorCheck(contenders[0].name)
    interleave("14", contenders, bench.repeat, check)
    res = CaseResult("14", f"fictitious-mass modal coupling of two {A.n}-DoF frames, {nf} lines, "
                     f"{len(outs)} outputs x {len(ins)} input, {len(a_dofs)} link pairs", nf,
                     {"nf": nf, "dofs": A.n, "pairs": len(a_dofs), "modes": [200, 20]},
                     nf * len(outs) * len(ins) * 16, contenders, contenders[0].name,
                     "fbsfast ModalCoupling.frf, 200 modes each")
    # accuracy of each route against the assembled FE model (the modal routes truncate)
    ref = systems[200].assembled().frf(freq, outs, ins, threads=th).data
    for r, mc in systems.items():
        e = np.max(np.abs(mc.frf(freq, outs, ins, threads=th).data - ref)) / np.max(np.abs(ref))
        res.notes.append(f"{r} modes per component: max error against the assembled FE model "
                         f"{e:.2e} (relative to max |H|), {mc.n} generalised coordinates")
    e = np.max(np.abs(asm.couple(outs, ins, threads=th).data - ref)) / np.max(np.abs(ref))
    res.notes.append(f"FBS of the exact component FRFs: {e:.2e} against the assembled model (exact up to rounding)")
    res.notes.append("the error column compares every route with the numpy modal coupling at 200 modes: the "
                     "20-mode and FBS rows differ from it by their truncation, not by rounding")
    # the floor: the LU of the n x n complex modal system per line (the solves and products are O(n^2))
    n = mc200.n
    attach_roofline(res, bench, Work(nf * len(outs) * len(ins) * 16, nf * 8 / 3 * n**3,
                                     f"an LU of the {n} x {n} complex coupled modal system per line"))
    attach_threads(res, "fbsfast ModalCoupling.frf, 200 modes each", "fbsfast ModalCoupling.frf, 200 modes, threads=1",
                   bench)
    return res
