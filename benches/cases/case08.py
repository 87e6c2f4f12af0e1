"""Case 8: the road-noise dataset L (4096 lines, 1000 body channels, 60 interface
DoFs through bushings and K(w) mounts): ``Assembly.couple`` vs the pyFBS and
SDynPy expressions (chunked) and hand numpy; the error against the exact
assembled model, the generation times and the limit row."""

from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from data import ds_bytes, roadnoise_problem
from harness import (
    SIZES,
    Bench,
    CaseResult,
    Contender,
    ErrorCheck,
    Target,
    Work,
    attach_limit,
    attach_roofline,
    attach_threads,
    interleave,
    max_rel_err,
    release_memory,
    run_once,
)


def run(bench: Bench) -> CaseResult:
    size = "S" if bench.quick else SIZES["c8_size"]
    from fbsfast.datasets import road_noise

    gen = {}
    for sz in (("S",) if bench.quick else ("S", "M")) + ((size,) if size not in ("S", "M") else ()):
        t0 = time.perf_counter()
        ds = road_noise(sz, seed=0, threads=bench.threads)
        gen[sz] = time.perf_counter() - t0
        if sz != size:
            del ds
            release_memory()
    p = roadnoise_problem(ds)
    A, B, nf, m, G = p["A"], p["B"], p["nf"], p["m"], p["G"]
    ao, ai, bo, bi, cols = p["ao"], p["ai"], p["bo"], p["bi"], p["cols"]
    Bu, Bf = p["Bu"], p["Bf"]
    nAo = A.data.shape[1]
    asm = ds.assembly()
    outs, ins = p["outputs"], p["inputs"]
    chunk = max(1, SIZES["c3_chunk"] // bench.div)
    th = bench.threads
    diag = np.arange(m)

    def blockdiag_chunk(sl):
        a, b = A.data[sl], B.data[sl]
        Y = np.zeros((a.shape[0], a.shape[1] + b.shape[1], a.shape[2] + b.shape[2]), dtype=np.complex128)
        Y[:, :a.shape[1], :a.shape[2]] = a
        Y[:, a.shape[1]:, a.shape[2]:] = b
        return Y

    def gamma_chunk(sl):
        Gm = np.zeros((G[sl].shape[0], m, m), dtype=np.complex128)
        Gm[:, diag, diag] = G[sl]
        return Gm

    # pyFBS: Y = blockdiag(Y_A, Y_B), Y_C = Y - Y Bfᵀ (Bu Y Bfᵀ + Γ)⁺ Bu Y, then the columns wanted
    def pyfbs_chunked():
        out = np.empty((nf, Bu.shape[1], cols.size), dtype=np.complex128)
        for lo in range(0, nf, chunk):
            sl = slice(lo, min(nf, lo + chunk))
            Y = blockdiag_chunk(sl)
            Yc = Y - Y @ Bf.T @ np.linalg.pinv(Bu @ Y @ Bf.T + gamma_chunk(sl)) @ Bu @ Y
            out[sl] = Yc[:, :, cols]
        return out

    # SDynPy substructure_by_constraint_matrix: H - H Bᵀ solve(B H Bᵀ, B H) on (n, n, nf) data
    def sdynpy_chunked():
        out = np.empty((nf, Bu.shape[1], cols.size), dtype=np.complex128)
        for lo in range(0, nf, chunk):
            sl = slice(lo, min(nf, lo + chunk))
            H = blockdiag_chunk(sl)
            HC = H - H @ Bf.T @ np.linalg.solve(Bu @ H @ Bf.T + gamma_chunk(sl), Bu @ H)
            out[sl] = HC[:, :, cols]
        return out

    # Hand-optimised: gathers with signs; only the wanted columns of Bu Y (A's tyre inputs)
    ib_all = np.array_equal(bi, np.arange(B.data.shape[2]))

    def hand(solver):
        Cc = A.data[:, ao[:, None], ai] + B.data[:, bo[:, None], bi]
        Cc[:, diag, diag] += G                                   # + Γ (eq. 4.55 flexible interface)
        z = solver(Cc, A.data[:, ao[:, None], cols])             # (Bu Y)[:, cols]: A rows only
        out = np.empty((nf, nAo + B.data.shape[1], cols.size), dtype=np.complex128)
        out[:, :nAo] = A.data[:, :, cols] - A.data[:, :, ai] @ z
        xb = B.data if ib_all else B.data[:, :, bi]              # −(Y Bfᵀ) on B's rows
        np.matmul(xb, z, out=out[:, nAo:])
        return out

    cs = [
        Contender("(a) pyFBS expression, chunked", pyfbs_chunked, "numpy",
                  f"blockdiag + Y - Y Bf.T pinv(Bu Y Bf.T + Gamma) Bu Y per chunk of {chunk} lines, "
                  f"then [:, :, cols]", max_repeat=SIZES["c3_peer_repeat"]),
        Contender("fbsfast Assembly.couple svd", lambda: asm.couple(outs, ins, threads=th).data, "fbsfast",
                  "labelled FRFs in, labelled FRF out (all outputs x the two tyre-patch inputs)"),
        Contender("(b) SDynPy-style expression, chunked", sdynpy_chunked, "numpy",
                  f"H - H Bf.T solve(Bu H Bf.T + Gamma, Bu H) per chunk of {chunk} lines",
                  max_repeat=SIZES["c3_peer_repeat"]),
        Contender("fbsfast Assembly.couple lu", lambda: asm.couple(outs, ins, method="lu", threads=th).data,
                  "fbsfast"),
        Contender("fbsfast Assembly.couple svd, threads=1", lambda: asm.couple(outs, ins, threads=1).data, "fbsfast",
                  "one core"),
        Contender("(c) hand-optimised, pinv", lambda: hand(lambda C, y: np.linalg.pinv(C) @ y), "numpy",
                  "signed gathers, pinv(Cc + Gamma), two matmuls, only the wanted columns"),
        Contender("(c) hand-optimised, solve", lambda: hand(np.linalg.solve), "numpy",
                  "signed gathers, solve(Cc + Gamma, y), two matmuls"),
    ]
    check = ErrorCheck(cs[0].name)
    interleave("8", cs, bench.repeat, check)
    fb = asm.couple(ds.exact.outputs, ds.exact.inputs, threads=th)
    exact_err = max_rel_err(fb.data, ds.exact.data)
    del fb
    out_bytes = nf * len(outs) * len(ins) * 16
    n_body = len(ds.body_channels)
    res = CaseResult("8", f"road-noise dataset {size}: {nf} lines, {n_body} body channels, {m} interface DoFs "
                     f"(bushings + K(w) mounts), all {len(outs)} outputs x {len(ins)} tyre-patch inputs", nf,
                     {"size": size, "nf": nf, "body_channels": n_body, "m": m, "outputs": len(outs),
                      "inputs": len(ins), "A_shape": list(A.data.shape), "B_shape": list(B.data.shape),
                      "chunk_lines": chunk, "generate_s": gen, "fbsfast_vs_exact": exact_err},
                     int(out_bytes), cs, cs[0].name, "fbsfast Assembly.couple svd")
    res.targets += [
        Target("fbsfast svd >= 50x faster than (a) chunked pyFBS",
               res.speedup(cs[0].name, "fbsfast Assembly.couple svd"), 50.0, "x"),
        Target("fbsfast svd >= 2x faster than (c) pinv",
               res.speedup("(c) hand-optimised, pinv", "fbsfast Assembly.couple svd"), 2.0, "x"),
        Target("fbsfast lu >= 2x faster than (c) solve",
               res.speedup("(c) hand-optimised, solve", "fbsfast Assembly.couple lu"), 2.0, "x"),
    ]
    full_gb = nf * Bu.shape[1] * Bf.shape[1] * 16 / 1e9
    res.notes += [
        "dataset generation (fbsfast.datasets.road_noise, seed 0, exact assembly included): "
        + ", ".join(f"{k} {v:.1f} s" for k, v in gen.items()) + ".",
        f"fbsfast against the exact FRFs of the assembled model (direct solve): max rel err {exact_err:.1e}.",
        f"(a), (b): the block-diagonal Y of the whole set is {nf} x {Bu.shape[1]} x {Bf.shape[1]} complex = "
        f"{full_gb:.1f} GB and the expressions' temporaries are as large, beside the {ds_bytes(A, B):.1f} GB "
        f"of A and B: evaluated in chunks of {chunk} lines (block diagonal built inside the loop, as pyFBS's "
        f"LMFBS class does). SDynPy's own function also holds the (n, n, nf) ordinate and solves B H Bᵀ "
        f"without regularisation; the rigid SDynPy call has no Γ term, which is added here.",
    ]
    if res.get(cs[0].name).runs < bench.repeat:
        res.notes.append(f"(a), (b) are run {res.get(cs[0].name).runs} times (slow peers), the others "
                         f"{bench.repeat}.")
    # the floor: x (every output row's interface columns), Cc's blocks, y, the output; LU + solve + product
    p_, q_ = len(outs), len(ins)
    attach_roofline(res, bench, Work(nf * 16 * (p_ * m + 2 * m * m + m * q_ + p_ * q_ + m),
                                     nf * (8 / 3 * m**3 + 8 * m * m * q_ + 8 * p_ * m * q_),
                                     "read x, Cc's blocks, y and Gamma, write Y_C; LU of Cc + Gamma, one solve, "
                                     "one p x m x q product per line"))
    attach_threads(res, "fbsfast Assembly.couple svd", "fbsfast Assembly.couple svd, threads=1", bench)
    # for reference: one LAPACK SVD of this data's interface matrix per line / cores
    Cc = A.data[:, ao[:, None], ai] + B.data[:, bo[:, None], bi]
    Cc[:, diag, diag] += G
    with threadpool_limits(limits=1, user_api="blas"):
        t_svd = min(run_once(lambda: np.linalg.svd(Cc, compute_uv=True))[0] for _ in range(min(3, bench.repeat)))
    Cc = None  # frees the stack (the timed lambda keeps the name)
    attach_limit(res, {"svd_stack_seconds": t_svd, "lines": nf, "cores": bench.cores(),
                       "seconds_per_line": t_svd / nf, "cc_from": "this dataset's Cc + Gamma"})
    return res
