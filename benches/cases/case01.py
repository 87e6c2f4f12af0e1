"""Case 1: ``fbsfast.pinv`` vs ``np.linalg.pinv`` on a (4096, 60, 60) complex stack."""

from __future__ import annotations

import numpy as np

import fbsfast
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
    nf, k = bench.nf("c1_nf"), SIZES["c1_k"]
    a = random_complex(np.random.default_rng(0), (nf, k, k))
    th = bench.threads
    cs = [
        Contender("np.linalg.pinv(a)", lambda: np.linalg.pinv(a), "numpy"),
        Contender("fbsfast.pinv(a)", lambda: fbsfast.pinv(a, threads=th), "fbsfast"),
        Contender("fbsfast.pinv(a), threads=1", lambda: fbsfast.pinv(a, threads=1), "fbsfast", "one core"),
        Contender("fbsfast.pinv(a, return_info=True)", lambda: fbsfast.pinv(a, return_info=True, threads=th)[0],
                  "fbsfast", "every line's singular values computed and reported"),
    ]
    check = ErrorCheck(cs[0].name)
    interleave("1", cs, bench.repeat, check)
    res = CaseResult("1", f"pinv of a ({nf}, {k}, {k}) random complex stack", nf,
                     {"nf": nf, "k": k}, nf * k * k * 16, cs, cs[0].name, cs[1].name)
    # a lower bound of the SVD: the Householder bidiagonalisation every SVD starts with (8/3 k^3 real
    # flops, x4 complex), then V S^-1 U^H (8 k^3)
    attach_roofline(res, bench, Work(2 * nf * k * k * 16, nf * (32 / 3 + 8) * k**3,
                                     "read a, write pinv(a); a complex bidiagonalisation + one product per line "
                                     "(a lower bound of any SVD route)"))
    attach_threads(res, cs[1].name, "fbsfast.pinv(a), threads=1", bench)
    res.targets.append(Target("fbsfast.pinv >= 1.5x faster than np.linalg.pinv",
                              res.speedup(cs[0].name, cs[1].name), 1.5, "x"))
    return res
