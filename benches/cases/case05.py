"""Case 5: ``fbsfast.symmetrise`` of a (4096, 200, 200) FRF matrix, 8 bands, vs the
numpy implementation of eqs. 4.30-4.33 and a hand-optimised one."""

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
    nf, n, nb = bench.nf("c5_nf"), SIZES["c5_n"], SIZES["c5_bands"]
    rng = np.random.default_rng(0)
    H = np.empty((nf, n, n), dtype=np.complex128)
    for s0 in range(0, nf, 128):      # partly reciprocal FRFs: H + 0.9 Hᵀ
        r = random_complex(rng, (min(nf, s0 + 128) - s0, n, n))
        np.add(r, 0.9 * r.transpose(0, 2, 1), out=H[s0:s0 + r.shape[0]])
    bands = fbsfast.coupling.conditioning.line_bands(nb, nf)
    iu, ju = np.triu_indices(n, 1)
    th = bench.threads

    def numpy_svd():
        # eqs. 4.30-4.33 as written: the SVD of every pair's 2 x n_band matrix
        out = H.copy()
        for a, b in bands:
            P = np.stack([H[a:b, iu, ju].T, H[a:b, ju, iu].T], axis=1)      # (pairs, 2, n_band)
            U, S, Vh = np.linalg.svd(P, full_matrices=False)
            h = (S[:, 0] * U[:, :, 0].mean(axis=1))[:, None] * Vh[:, 0, :]  # mean of the rank-1 rows
            out[a:b, iu, ju] = h.T
            out[a:b, ju, iu] = h.T
        return out

    def numpy_gram():
        # hand-optimised: the 2 x 2 Gram matrix of every pair and its eigenvector in closed form
        out = H.copy()
        for a, b in bands:
            x, y = H[a:b, iu, ju], H[a:b, ju, iu]
            aa, bb = np.sum(np.abs(x) ** 2, axis=0), np.sum(np.abs(y) ** 2, axis=0)
            ab = np.sum(x * y.conj(), axis=0)
            hd = 0.5 * (aa - bb)
            l1 = 0.5 * (aa + bb) + np.hypot(hd, np.abs(ab))
            u1 = np.where(hd >= 0, l1 - bb, ab)
            u2 = np.where(hd >= 0, ab.conj(), l1 - aa)
            nrm = np.sqrt(np.abs(u1) ** 2 + np.abs(u2) ** 2)
            u1, u2 = u1 / nrm, u2 / nrm
            mean = 0.5 * (u1 + u2)
            h = mean * (u1.conj() * x + u2.conj() * y)
            out[a:b, iu, ju] = h
            out[a:b, ju, iu] = h
        return out

    cs = [
        Contender("numpy, SVD per pair", numpy_svd, "numpy",
                  f"np.linalg.svd of the (pairs, 2, n_band) stack per band, {nb} bands"),
        Contender("fbsfast.symmetrise", lambda: fbsfast.symmetrise(H, bands=nb, threads=th), "fbsfast"),
        Contender("fbsfast.symmetrise, threads=1", lambda: fbsfast.symmetrise(H, bands=nb, threads=1), "fbsfast",
                  "one core"),
        Contender("hand-optimised numpy, 2x2 Gram", numpy_gram, "numpy",
                  "closed-form principal direction of each pair's 2 x 2 Gram matrix"),
    ]
    check = ErrorCheck(cs[0].name)
    interleave("5", cs, bench.repeat, check)
    res = CaseResult("5", f"symmetrise a ({nf}, {n}, {n}) FRF matrix, {nb} bands, {iu.size} pairs", nf,
                     {"nf": nf, "n": n, "bands": nb, "pairs": int(iu.size)}, nf * n * n * 16, cs,
                     cs[0].name, "fbsfast.symmetrise")
    # read H, write it: the 2 x 2 Gram matrix of each pair on each line (3 complex products) is all the arithmetic
    attach_roofline(res, bench, Work(2 * nf * n * n * 16, nf * iu.size * 3 * 8,
                                     "read H, write the symmetrised H; a 2 x 2 Gram matrix per pair and line"))
    attach_threads(res, "fbsfast.symmetrise", "fbsfast.symmetrise, threads=1", bench)
    res.targets.append(Target("fbsfast.symmetrise >= 3x faster than the numpy implementation",
                              res.speedup(cs[0].name, "fbsfast.symmetrise"), 3.0, "x"))
    return res
