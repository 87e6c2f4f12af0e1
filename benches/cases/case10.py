"""Case 10: the road-noise dataset XL (16384 lines, 120 interface DoFs), B written
to HDF5 (complex64) and coupled chunk by chunk with
``Assembly.couple_to_hdf5``; the error against the exact model.

Where B's file does not fit in the memory available, every run reads it from
disk and the floor counts those bytes at the disk's read bandwidth, measured
in the same run (a cold read of B's file). ``--quick`` (road-noise M, its B
written to HDF5 too) drops B's pages from the cache before every run, so the
disk row is exercised at a small size."""

from __future__ import annotations

import time

import numpy as np

import fbsfast
from data import machine_mem_gb, mem_available_bytes
from harness import (
    HERE,
    Bench,
    CaseResult,
    Contender,
    ErrorCheck,
    PeakMemory,
    Work,
    attach_roofline,
    disk_read_bandwidth,
    drop_cached_pages,
    interleave,
    io_read_bytes,
    max_rel_err,
)


def run(bench: Bench) -> CaseResult:
    """XL: B on disk (HDF5, complex64), coupled chunk by chunk."""
    from fbsfast.datasets import road_noise
    from fbsfast.io import open_hdf5, write_hdf5

    size = "M" if bench.quick else "XL"
    work = HERE / "out"
    work.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    with PeakMemory() as gen_mem:
        ds = road_noise(size, seed=0, threads=bench.threads, path=work if size == "XL" else None)
    b_file = work / f"road_noise_{size}_B.h5"
    B = ds.B
    if isinstance(B, fbsfast.FRF):          # --quick: B to HDF5 as XL writes it, then streamed from there
        write_hdf5(b_file, B, dtype=np.complex64, chunk_lines=256, overwrite=True)
        B = open_hdf5(b_file)
    t_gen = time.perf_counter() - t0
    asm = ds.assembly(B=B)
    A = ds.A
    nf, m = ds.freq.size, ds.interface_dofs
    outs = [f"A/{o}" for o in A.outputs] + [f"B/{o}" for o in B.outputs]
    ins = ["A/ti_l:INP:+Z", "A/ti_l:INP:+RX"]
    target = work / f"road_noise_{size}_coupled.h5"
    chunk = 256
    th = bench.threads

    # every chunk of B's file spans all its rows and columns: the coupling reads the whole file per run
    b_bytes = b_file.stat().st_size
    avail = mem_available_bytes()
    streams = b_bytes > avail               # the page cache cannot hold B: every run reads it from disk
    cold = streams or bench.quick           # quick: as if it did not fit, B's pages dropped before each run
    reads: list[int] = []

    def stream():
        r0 = io_read_bytes()
        out = asm.couple_to_hdf5(target, outs, ins, chunk_lines=chunk, overwrite=True, threads=th)
        r1 = io_read_bytes()
        if r0 is not None and r1 is not None:
            reads.append(r1 - r0)
        return out

    cs = [Contender("fbsfast Assembly.couple_to_hdf5 svd", stream, "fbsfast",
                    f"B read from HDF5 {chunk} lines at a time, result written to HDF5 (complex128)"
                    + ("; B's pages dropped from the cache before each run" if cold else ""),
                    max_repeat=2, to_lines=lambda path: np.zeros((1, 1, 1)),
                    prepare=(lambda: drop_cached_pages(b_file)) if cold else None)]
    check = ErrorCheck(cs[0].name)
    interleave("10", cs, min(bench.repeat, 2), check)
    coupled = open_hdf5(target).read_block(None, outputs=list(ds.exact.outputs), inputs=list(ds.exact.inputs))
    exact_err = max_rel_err(coupled.data, ds.exact.data)
    b_rows, b_cols = len(B.outputs), len(B.inputs)
    b128 = nf * b_rows * b_cols * 16 / 1e9
    y_full = nf * len(outs) * (len(A.inputs) + b_cols) * 16 / 1e9
    disk = b_bytes / 1e9
    res = CaseResult("10", f"road-noise dataset {size} streamed: {nf} lines, {len(ds.body_channels)} body "
                     f"channels, {m} interface DoFs, B on disk, all {len(outs)} outputs x {len(ins)} inputs",
                     nf, {"size": size, "nf": nf, "m": m, "outputs": len(outs), "inputs": len(ins),
                          "chunk_lines": chunk, "generate_s": t_gen, "generate_peak_mb": gen_mem.extra_mb,
                          "fbsfast_vs_exact": exact_err, "B_on_disk_gb": disk, "mem_available_gb": avail / 1e9,
                          "streams_from_disk": streams, "cold_runs": cold, "read_from_disk_bytes": reads},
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
    # the floor: B's columns on the interface and the output rows read (complex64), A read, the result
    # written; an LU, a solve and a product per line. Where B fits in memory the page cache holds it after
    # the first run: the bandwidth is that of memory. Where it does not (or the run is cold), every run reads
    # B's file from disk: its bytes at the disk's measured read bandwidth.
    p, q = len(outs), len(ins)
    dr = disk_read_bandwidth(b_file)
    best = int(np.argmin(cs[0].measured.times))
    # B "fits" but the best run read most of it from disk all the same (the cache did not keep it): count it
    evicted = not cold and len(reads) == len(cs[0].measured.times) and reads[best] >= 0.5 * b_bytes
    res.params["disk_term"] = cold or evicted
    res.notes.append(
        f"B's file {b_bytes / 1e9:.2f} GB, {avail / 1e9:.1f} GB of memory available: "
        + ("does not fit, every run reads it from disk" if streams else
           "dropped from the page cache before each run (quick: as if it did not fit)" if cold else
           "fits, but the fastest run read it from disk (the cache did not keep it): the disk term counted"
           if evicted else "fits, read from the page cache after the first run (the disk term not counted)")
        + "; read from disk per run (/proc/self/io): "
        + (", ".join(f"{r / 1e6:,.0f} MB" for r in reads) or "not available")
        + f"; disk read bandwidth {dr.bytes_per_s / 1e9:.2f} GB/s ({dr.nbytes / 1e6:,.0f} MB of "
        + ("B's file" if dr.path == str(b_file) else "a scratch file beside it") + " read "
        + ("cold" if dr.cold else "from the cache: the pages could not be dropped") + ").")
    attach_roofline(res, bench, Work(nf * (8 * b_rows * m + 16 * (2 * m * m + m * q + p * q)),
                                     nf * (8 / 3 * m**3 + 8 * m * m * q + 8 * p * m * q),
                                     "read B's interface columns (complex64), Cc's blocks, y; write Y_C; "
                                     "LU, solve, product per line"
                                     + ("; B's file read from disk" if cold or evicted else "")),
                    disk_bytes=b_bytes if cold or evicted else 0.0, disk=dr)
    ds = asm = coupled = None  # free the data (the timed closure keeps the names)
    target.unlink(missing_ok=True)
    if size != "XL":
        b_file.unlink(missing_ok=True)
    return res
