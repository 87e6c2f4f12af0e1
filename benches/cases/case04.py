"""Case 4: the floor, one LAPACK SVD of the m x m interface matrix per line (numpy
``np.linalg.svd`` on the case-3 ``Cc`` stack, one BLAS thread) divided by
the cores; shown beside cases 2 and 3."""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_limits

import fbsfast
from data import case3_data, interface_matrix
from harness import Bench, CaseResult, Contender, ErrorCheck, interleave, release_memory


def run(bench: Bench) -> CaseResult:
    if bench.cc_stack is None:
        d = case3_data(bench.nf("c3_nf"))
        bench.cc_stack = (interface_matrix(d["Y_A"], d["Y_B"], d["ca"], d["cb"]), "case 3")
        del d
        release_memory()
    Cc, source = bench.cc_stack
    nf, m = Cc.shape[0], Cc.shape[1]
    cores = bench.cores()
    th = bench.threads
    cs = [
        Contender("np.linalg.svd(Cc), 1 BLAS thread", lambda: np.linalg.svd(Cc, compute_uv=True), "numpy",
                  "one LAPACK zgesdd per line, sequential",
                  to_lines=lambda r: r.S[:, None, :]),
        Contender("fbsfast.svd(Cc)", lambda: fbsfast.svd(Cc, threads=th), "fbsfast",
                  "for comparison; error on the singular values",
                  to_lines=lambda r: r.S[:, None, :]),
    ]
    check = ErrorCheck(cs[0].name)
    with threadpool_limits(limits=1, user_api="blas"):
        interleave("4", cs, bench.repeat, check)
    t_svd = cs[0].measured.best
    res = CaseResult("4", f"limit: one LAPACK SVD of the {m}x{m} interface matrix per line "
                     f"({nf} lines, Cc of {source}) / {cores} cores", nf,
                     {"nf": nf, "m": m, "cores": cores, "cc_from": source}, nf * m * m * 16, cs,
                     cs[0].name, "fbsfast.svd(Cc)")
    res.limit = {"svd_stack_seconds": t_svd, "lines": nf, "cores": cores,
                 "seconds_per_line": t_svd / nf, "floor_seconds": t_svd / cores, "cc_from": source}
    res.notes.append(f"floor = {t_svd:.4f} s / {cores} cores = {t_svd / cores:.4f} s for {nf} lines "
                     f"({t_svd / nf * 1e6:.1f} us per line per core).")
    bench.cc_stack = None
    return res
