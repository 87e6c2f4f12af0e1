"""Case 3: ``fbsfast.lm_fbs`` with ``rows``/``cols`` (nf=4096, 201 outputs x 6 inputs,
m=60) vs the pyFBS expression in chunks of lines and hand-optimised numpy
(pinv and solve)."""

from __future__ import annotations

import numpy as np

import fbsfast
from data import blockdiag, case3_data, interface_matrix, mem_available_bytes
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
    nf = bench.nf("c3_nf")
    chunk = max(1, SIZES["c3_chunk"] // bench.div)
    d = case3_data(nf)
    Y_A, Y_B, Bu = d["Y_A"], d["Y_B"], d["Bu"]
    Bf = Bu
    ca, cb, ia, ob, rows, cols = d["ca"], d["cb"], d["ia"], d["ob"], d["rows"], d["cols"]
    n = d["nA"] + d["nB"]
    bench.cc_stack = (interface_matrix(Y_A, Y_B, ca, cb), "case 3")
    th = bench.threads

    # The pyFBS user holds the block-diagonal Y (7 GB at full size). Build it once,
    # outside the timing, if it fits; otherwise assemble each chunk inside the loop.
    need = nf * n * n * 16 + 6 * chunk * n * n * 16 + (1 << 30)
    Y = blockdiag([Y_A, Y_B]) if mem_available_bytes() > need else None

    def pyfbs_chunked():
        out = np.empty((nf, rows.size, cols.size), dtype=np.complex128)
        for s in range(0, nf, chunk):
            e = min(nf, s + chunk)
            Yc = Y[s:e] if Y is not None else blockdiag([Y_A[s:e], Y_B[s:e]])
            YC = Yc - Yc @ Bf.T @ np.linalg.pinv(Bu @ Yc @ Bf.T) @ Bu @ Yc
            out[s:e] = YC[:, rows][:, :, cols]
        return out

    # Hand-optimised: x = (Y Bfᵀ)[rows] = −Y_B[ob, cb], y = (Bu Y)[:, cols] = Y_A[ca, ia],
    # Y[rows, cols] = 0 (off-diagonal block), so Y_C = −x Cc⁺ y = Y_B[ob, cb] Cc⁺ Y_A[ca, ia].
    def hand_gather():
        Cc = Y_A[:, ca[:, None], ca] + Y_B[:, cb[:, None], cb]
        xg = Y_B[:, ob[:, None], cb]       # −x (the sign cancels the subtraction's)
        y = Y_A[:, ca[:, None], ia]
        return Cc, xg, y

    def hand_pinv():
        Cc, xg, y = hand_gather()
        return xg @ (np.linalg.pinv(Cc) @ y)

    def hand_solve():
        Cc, xg, y = hand_gather()
        return xg @ np.linalg.solve(Cc, y)

    how = ("block-diagonal Y built once outside the timing" if Y is not None else
           "not enough free memory for the full block-diagonal Y: each chunk's block diagonal "
           "is assembled inside the timed loop")
    cs = [
        Contender("(a) pyFBS expression, chunked", pyfbs_chunked, "numpy",
                  f"Python loop over chunks of {chunk} lines, then [:, rows][:, :, cols]",
                  max_repeat=SIZES["c3_peer_repeat"]),
        Contender("fbsfast.lm_fbs svd",
                  lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu, rows=rows, cols=cols, threads=th), "fbsfast"),
        Contender("(b) hand-optimised, pinv", hand_pinv, "numpy", "gathers, pinv(Cc), two matmuls"),
        Contender("fbsfast.lm_fbs lu",
                  lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu, rows=rows, cols=cols, method="lu", threads=th),
                  "fbsfast"),
        Contender("(b) hand-optimised, solve", hand_solve, "numpy", "gathers, solve(Cc, y), one matmul"),
        Contender("fbsfast.lm_fbs lu, threads=1",
                  lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu, rows=rows, cols=cols, method="lu", threads=1),
                  "fbsfast", "one core"),
        Contender("fbsfast.lm_fbs svd, return_info",
                  lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu, rows=rows, cols=cols, return_info=True, threads=th)[0],
                  "fbsfast", "every line's singular values computed and reported"),
    ]
    check = ErrorCheck(cs[0].name)
    interleave("3", cs, bench.repeat, check)
    Y = None  # the closure keeps the name: rebinding frees the array
    out_bytes = nf * rows.size * cols.size * 16
    res = CaseResult("3", f"lm_fbs targeted (nf={nf}, {rows.size} outputs on B x {cols.size} inputs on A, "
                     f"m={d['m']})", nf,
                     {"nf": nf, "n_A": d["nA"], "n_B": d["nB"], "m": d["m"], "n": n,
                      "rows": int(rows.size), "cols": int(cols.size), "chunk_lines": chunk},
                     int(out_bytes), cs, cs[0].name, "fbsfast.lm_fbs svd")
    p, q, m = rows.size, cols.size, d["m"]
    attach_roofline(res, bench, Work(nf * 16 * (p * m + 2 * m * m + m * q + p * q),
                                     nf * (8 / 3 * m**3 + 8 * m * m * q + 8 * p * m * q),
                                     "read x = Y_B[ob, cb], Y_A[ca, ca], Y_B[cb, cb], y = Y_A[ca, ia], write Y_C; "
                                     "LU of Cc, one solve, one p x m x q product per line"))
    attach_threads(res, "fbsfast.lm_fbs lu", "fbsfast.lm_fbs lu, threads=1", bench)
    res.targets += [
        Target("fbsfast svd >= 50x faster than (a) chunked pyFBS",
               res.speedup(cs[0].name, "fbsfast.lm_fbs svd"), 50.0, "x"),
        Target("fbsfast svd >= 2x faster than (b) pinv",
               res.speedup("(b) hand-optimised, pinv", "fbsfast.lm_fbs svd"), 2.0, "x"),
        Target("fbsfast lu >= 2x faster than (b) solve",
               res.speedup("(b) hand-optimised, solve", "fbsfast.lm_fbs lu"), 2.0, "x"),
    ]
    res.notes.append(f"(a): the full block-diagonal Y at full size is 4096x327x327 complex = 7.0 GB and the "
                     f"expression's n x n temporaries would not fit in 24 GB, so it is evaluated in chunks of "
                     f"{chunk} lines ({how}).")
    if res.get(cs[0].name).runs < bench.repeat:
        res.notes.append(f"(a) is run {res.get(cs[0].name).runs} times (slow peer), the others {bench.repeat}.")
    return res
