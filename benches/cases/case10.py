"""Case 10: the road-noise dataset XL (16384 lines, 120 interface DoFs), B written
to HDF5 (complex64) and coupled chunk by chunk with
``Assembly.couple_to_hdf5``; the error against the exact model."""

from __future__ import annotations

import time

import numpy as np

import fbsfast
from data import machine_mem_gb
from harness import (
    HERE,
    Bench,
    CaseResult,
    Contender,
    ErrorCheck,
    PeakMemory,
    Work,
    attach_roofline,
    interleave,
    max_rel_err,
)


def run(bench: Bench) -> CaseResult:
    """XL: B on disk (HDF5, complex64), coupled chunk by chunk."""
    from fbsfast.datasets import road_noise
    from fbsfast.io import open_hdf5

    size = "M" if bench.quick else "XL"
    work = HERE / "out"
    work.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    with PeakMemory() as gen_mem:
        ds = road_noise(size, seed=0, threads=bench.threads, path=work if size == "XL" else None)
    t_gen = time.perf_counter() - t0
    lazy = not isinstance(ds.B, fbsfast.FRF)
    asm = ds.assembly()
    A, B = ds.A, ds.B
    nf, m = ds.freq.size, ds.interface_dofs
    outs = [f"A/{o}" for o in A.outputs] + [f"B/{o}" for o in B.outputs]
    ins = ["A/ti_l:INP:+Z", "A/ti_l:INP:+RX"]
    target = work / f"road_noise_{size}_coupled.h5"
    chunk = 256
    th = bench.threads

    def stream():
        return asm.couple_to_hdf5(target, outs, ins, chunk_lines=chunk, overwrite=True, threads=th)

    cs = [Contender("fbsfast Assembly.couple_to_hdf5 svd", stream, "fbsfast",
                    f"B read from HDF5 {chunk} lines at a time, result written to HDF5 (complex128)",
                    max_repeat=2, to_lines=lambda path: np.zeros((1, 1, 1)))]
    check = ErrorCheck(cs[0].name)
    interleave("10", cs, min(bench.repeat, 2), check)
    coupled = open_hdf5(target).read_block(None, outputs=list(ds.exact.outputs), inputs=list(ds.exact.inputs))
    exact_err = max_rel_err(coupled.data, ds.exact.data)
    b_rows, b_cols = len(B.outputs), len(B.inputs)
    b128 = nf * b_rows * b_cols * 16 / 1e9
    y_full = nf * len(outs) * (len(A.inputs) + b_cols) * 16 / 1e9
    disk = (work / f"road_noise_{size}_B.h5").stat().st_size / 1e9 if lazy else 0.0
    res = CaseResult("10", f"road-noise dataset {size} streamed: {nf} lines, {len(ds.body_channels)} body "
                     f"channels, {m} interface DoFs, B on disk, all {len(outs)} outputs x {len(ins)} inputs",
                     nf, {"size": size, "nf": nf, "m": m, "outputs": len(outs), "inputs": len(ins),
                          "chunk_lines": chunk, "generate_s": t_gen, "generate_peak_mb": gen_mem.extra_mb,
                          "fbsfast_vs_exact": exact_err, "B_on_disk_gb": disk},
                     nf * len(outs) * len(ins) * 16, cs, cs[0].name, cs[0].name)
    res.notes += [
        f"dataset generation {t_gen:.0f} s (peak +{gen_mem.extra_mb:.0f} MB; B written to HDF5 as complex64, "
        f"{disk:.1f} GB on disk, never in memory; the timings: "
        + ", ".join(f"{k} {v:.0f} s" for k, v in ds.timings.items()) + ").",
        f"fbsfast against the exact FRFs of the assembled model: max rel err {exact_err:.1e} (B stored as "
        f"complex64: single-precision data, so about 1e-7 is the floor).",
        f"the peers cannot run this size: B alone is {nf} x {b_rows} x {b_cols} complex128 = {b128:.0f} GB and "
        f"the block-diagonal Y of the pyFBS and SDynPy expressions {y_full:.0f} GB, on a "
        f"{machine_mem_gb():.0f} GB machine; chunked by lines they are the case-8 expressions (case 8 gives "
        f"their speed per line).",
    ]
    # the floor: B's columns on the interface and the output rows read from disk (complex64), A read, the
    # result written; an LU, a solve and a product per line. The HDF5 page cache holds B after the first run,
    # so the bandwidth is that of memory.
    p, q = len(outs), len(ins)
    attach_roofline(res, bench, Work(nf * (8 * b_rows * m + 16 * (2 * m * m + m * q + p * q)),
                                     nf * (8 / 3 * m**3 + 8 * m * m * q + 8 * p * m * q),
                                     "read B's interface columns (complex64), Cc's blocks, y; write Y_C; "
                                     "LU, solve, product per line"))
    ds = asm = coupled = None  # free the data (the timed closure keeps the names)
    target.unlink(missing_ok=True)
    return res
