"""Case 6: ``fbsfast.smooth`` of a (4096, 200, 200) FRF matrix, 8 bands, 20
components, vs numpy (the SVD of each band's observation matrix, eq. 4.27)
and hand-optimised numpy (Gram matrix + eigh)."""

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
    nf, n, nb, r = bench.nf("c6_nf"), SIZES["c6_n"], SIZES["c6_bands"], SIZES["c6_r"]
    rng = np.random.default_rng(0)
    H = np.empty((nf, n, n), dtype=np.complex128)
    for s0 in range(0, nf, 128):
        H[s0:s0 + 128] = random_complex(rng, (min(nf, s0 + 128) - s0, n, n))
    bands = fbsfast.coupling.conditioning.line_bands(nb, nf)
    th = bench.threads

    def project(out, a, b, U):
        Ur = U[:, :r]
        out[a:b] = Ur @ (Ur.conj().T @ H[a:b])

    def numpy_svd():
        # eq. 4.27 as written: the SVD of the band's outputs x (inputs . lines) matrix
        out = H.copy()
        for a, b in bands:
            obs = H[a:b].transpose(1, 0, 2).reshape(n, -1)   # the observation matrix
            U, _, _ = np.linalg.svd(obs, full_matrices=False)
            project(out, a, b, U)
        return out

    def numpy_gram():
        out = H.copy()
        for a, b in bands:
            obs = H[a:b].transpose(1, 0, 2).reshape(n, -1)
            w, V = np.linalg.eigh(obs @ obs.conj().T)
            project(out, a, b, V[:, ::-1])
        return out

    cs = [
        Contender("numpy, SVD per band", numpy_svd, "numpy",
                  f"np.linalg.svd of each band's ({n}, {n} x n_band) matrix, {nb} bands, r = {r}"),
        Contender("fbsfast.smooth", lambda: fbsfast.smooth(H, r, bands=nb, threads=th).H, "fbsfast"),
        Contender("fbsfast.smooth, threads=1", lambda: fbsfast.smooth(H, r, bands=nb, threads=1).H, "fbsfast",
                  "one core"),
        Contender("hand-optimised numpy, Gram + eigh", numpy_gram, "numpy",
                  "O Oᴴ by BLAS, eigh, projection"),
    ]
    check = ErrorCheck(cs[0].name)
    interleave("6", cs, bench.repeat, check)
    res = CaseResult("6", f"smooth a ({nf}, {n}, {n}) FRF matrix, {nb} bands, {r} components", nf,
                     {"nf": nf, "n": n, "bands": nb, "components": r}, nf * n * n * 16, cs,
                     cs[0].name, "fbsfast.smooth")
    # read H, write it; the band's n x n Gram matrix (8 n^3 per line) and the projection (2 x 8 n^2 r per line)
    attach_roofline(res, bench, Work(2 * nf * n * n * 16, nf * (8 * n**3 + 16 * n * n * r),
                                     "read H, write the smoothed H; the Gram matrix and the rank-r projection"))
    attach_threads(res, "fbsfast.smooth", "fbsfast.smooth, threads=1", bench)
    res.targets.append(Target("fbsfast.smooth >= 3x faster than the numpy implementation",
                              res.speedup(cs[0].name, "fbsfast.smooth"), 3.0, "x"))
    return res
