"""Case 1: ``fbsfast.pinv`` vs ``np.linalg.pinv`` on a (4096, 60, 60) complex stack."""

from __future__ import annotations

import numpy as np

import fbsfast
from data import random_complex
from harness import SIZES, Bench, CaseResult, Contender, ErrorCheck, Target, interleave


def run(bench: Bench) -> CaseResult:
    nf, k = bench.nf("c1_nf"), SIZES["c1_k"]
    a = random_complex(np.random.default_rng(0), (nf, k, k))
    th = bench.threads
    cs = [
        Contender("np.linalg.pinv(a)", lambda: np.linalg.pinv(a), "numpy"),
        Contender("fbsfast.pinv(a)", lambda: fbsfast.pinv(a, threads=th), "fbsfast"),
        Contender("fbsfast.pinv(a, return_info=True)", lambda: fbsfast.pinv(a, return_info=True, threads=th)[0],
                  "fbsfast", "every line's singular values computed and reported"),
    ]
    check = ErrorCheck(cs[0].name)
    interleave("1", cs, bench.repeat, check)
    res = CaseResult("1", f"pinv of a ({nf}, {k}, {k}) random complex stack", nf,
                     {"nf": nf, "k": k}, nf * k * k * 16, cs, cs[0].name, cs[1].name)
    res.targets.append(Target("fbsfast.pinv >= 1.5x faster than np.linalg.pinv",
                              res.speedup(cs[0].name, cs[1].name), 1.5, "x"))
    return res
