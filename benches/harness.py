"""The benchmark harness: timing and peak memory of one call, contenders run
interleaved, the error of every result against the case's reference, and
the result records (targets, limits) every case fills in.

Timing: ``time.perf_counter`` around the call only. Before every run
(outside the timing) the garbage collector runs, ``malloc_trim(0)`` hands
freed heap memory back to the OS and the script pauses 0.25 s so that
OpenBLAS threads still spinning after the previous contender's call have
gone to sleep; peak memory is ``/proc/self/clear_refs`` + ``VmHWM`` (else
2 ms ``VmRSS`` sampling), peak − RSS before the call, result included.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

import fbsfast

#: the benches folder (case 10 writes its HDF5 files under benches/out)
HERE = Path(__file__).resolve().parent

MB = 1024.0 * 1024.0
QUICK_DIVISOR = 16
MEMORY_SLACK_MB = 64.0          # case 2: fbsfast peak <= output + 64 MB
SLOW_PEER_SECONDS = 20.0        # a numpy peer whose first run takes longer ...
SLOW_PEER_RUNS = 2              # ... is run at most this many times
SETTLE_SECONDS = 0.25           # idle pause before every timed run (outside the timing)
NOISY_SPREAD = 1.3              # flag a contender whose second-best run is 30 % above its best
MD_BEGIN = "<!-- bench:begin -->"
MD_END = "<!-- bench:end -->"

# Full-size parameters (``--quick`` divides every nf and the chunk by QUICK_DIVISOR).
SIZES = {
    "c1_nf": 4096, "c1_k": 60,
    "c2_nf": 1024, "c2_nA": 100, "c2_nB": 220, "c2_m": 60,
    "c3_nf": 4096, "c3_in": 6, "c3_m": 60, "c3_out": 201, "c3_chunk": 256,
    "c3_peer_repeat": 2,       # the chunked pyFBS peer of case 3 takes ~10 s a run
    "c5_nf": 4096, "c5_n": 200, "c5_bands": 8,
    "c6_nf": 4096, "c6_n": 200, "c6_bands": 8, "c6_r": 20,
    "c7_nf": 4096, "c7_out": 200, "c7_in": 60, "c7_modes": 200,
    "c8_size": "L",            # the road-noise dataset of case 8 (--quick: S)
    "c12_size": "M", "c12_variants": 1000, "c12_compare": 100,
    "c11_nf": 4096, "c11_vps": 4, "c11_sensors": 4, "c11_impacts": 12, "c11_pass_out": 200, "c11_pass_in": 2,
}



# ======================================================================================
# Measuring: time and peak memory
# ======================================================================================

def status_kb(field_name: str) -> int:
    """A ``Vm*`` field of /proc/self/status, in kB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field_name + ":"):
                return int(line.split()[1])
    raise KeyError(field_name)


try:
    _LIBC = ctypes.CDLL("libc.so.6")
except OSError:  # not glibc
    _LIBC = None


def release_memory() -> None:
    """Collect garbage and hand freed heap memory back to the OS (outside any timing)."""
    gc.collect()
    if _LIBC is not None:
        with contextlib.suppress(AttributeError):
            _LIBC.malloc_trim(0)


def _reset_peak() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _clear_refs_works() -> bool:
    """Whether writing 5 to clear_refs really resets VmHWM (checked with a 64 MB block)."""
    if not _reset_peak():
        return False
    block = np.ones(8 * 1024 * 1024)  # 64 MB, touched
    high = status_kb("VmHWM")
    del block
    release_memory()
    if not _reset_peak():
        return False
    return status_kb("VmHWM") < high - 32 * 1024


class PeakMemory:
    """Peak resident memory added by a block of code, in MB (``.extra_mb``).

    Resets the kernel's high-water mark (``echo 5 > /proc/self/clear_refs``)
    and reads ``VmHWM`` afterwards; where that is not possible, a thread
    samples ``VmRSS`` every 2 ms. The figure is peak − RSS before the block,
    so it includes the result the block returns.
    """

    method = "clear_refs"  # set by select_memory_method()

    def __enter__(self) -> PeakMemory:
        if PeakMemory.method == "clear_refs":
            _reset_peak()
            self.before = status_kb("VmRSS")
        else:
            self.before = status_kb("VmRSS")
            self.peak = self.before
            self._stop = threading.Event()
            self._thread = threading.Thread(target=self._sample, daemon=True)
            self._thread.start()
        return self

    def _sample(self) -> None:
        while not self._stop.wait(0.002):
            self.peak = max(self.peak, status_kb("VmRSS"))

    def __exit__(self, *exc: Any) -> None:
        if PeakMemory.method == "clear_refs":
            peak = status_kb("VmHWM")
        else:
            self._stop.set()
            self._thread.join()
            peak = max(self.peak, status_kb("VmRSS"))
        self.extra_mb = max(0, peak - self.before) / 1024.0


def select_memory_method() -> str:
    PeakMemory.method = "clear_refs" if _clear_refs_works() else "sampling VmRSS every 2 ms"
    return PeakMemory.method


class Timer:
    """Wall-clock time of a block (``.seconds``), ``time.perf_counter``."""

    def __enter__(self) -> Timer:
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.seconds = time.perf_counter() - self._t0


def run_once(fn: Callable[[], Any]) -> tuple[float, float, Any]:
    """One call: (seconds, peak extra MB, result)."""
    release_memory()
    # OpenBLAS worker threads keep spinning for ~0.1 s after a BLAS call; without a pause
    # they would steal the cores from whichever contender runs next (measured: fbsfast
    # 20-100 % slower right after a numpy call). Same pause before every contender.
    time.sleep(SETTLE_SECONDS)
    with PeakMemory() as mem, Timer() as t:
        result = fn()
    return t.seconds, mem.extra_mb, result


class Measured(NamedTuple):
    """What ``measure`` returns: best time, all times, peak extra MB (max over runs), result."""

    best: float
    times: list[float]
    peak_mb: float
    result: Any = None


def measure(fn: Callable[[], Any], repeat: int) -> Measured:
    """Run ``fn`` ``repeat`` times; best time, all times, peak MB, last result."""
    times, peaks, result = [], [], None
    for _ in range(repeat):
        result = None
        t, mb, result = run_once(fn)
        times.append(t)
        peaks.append(mb)
    return Measured(min(times), times, max(peaks), result)


@dataclass
class Contender:
    name: str
    fn: Callable[[], Any] | None
    kind: str                                   # "fbsfast" or "numpy"
    note: str = ""
    max_repeat: int | None = None               # fewer runs for a slow peer
    to_lines: Callable[[Any], np.ndarray] | None = None   # result -> (nf, r, c) for the check
    work: float = 1.0                           # the fraction of the case's work this row does (a subset
                                                # row: its lines x cases over the case's); lines/s and
                                                # t / t_fbsfast are per unit of work
    prepare: Callable[[], Any] | None = None    # run before each timed run, outside the timing (case 10:
                                                # drop a file's pages from the cache)
    runs: int = 0                               # filled in by interleave
    measured: Measured | None = None
    error: float | None = None

    @property
    def spread(self) -> float | None:
        """Second-best over best time: how far the runs agree (None for one run)."""
        t = sorted(self.measured.times)
        return t[1] / t[0] if len(t) > 1 and t[0] > 0 else None


def interleave(case: str, contenders: list[Contender], repeat: int, check: ErrorCheck) -> None:
    """Run the contenders round-robin (A, B, A, B, ...), ``repeat`` rounds.

    The first result of each contender goes to ``check`` (the reference must
    come first) and is then dropped, so at most the reference and one other
    result are alive at a time. A numpy peer whose first run takes longer
    than SLOW_PEER_SECONDS is capped to SLOW_PEER_RUNS runs.
    """
    times: dict[str, list[float]] = {c.name: [] for c in contenders}
    peaks: dict[str, list[float]] = {c.name: [] for c in contenders}
    cap = {c.name: min(repeat, c.max_repeat or repeat) for c in contenders}
    for rnd in range(repeat):
        for c in contenders:
            if len(times[c.name]) >= cap[c.name]:
                continue
            if c.prepare is not None:
                c.prepare()
            t, mb, result = run_once(c.fn)
            times[c.name].append(t)
            peaks[c.name].append(mb)
            if rnd == 0:
                check(c, result)
                if c.kind != "fbsfast" and t > SLOW_PEER_SECONDS and cap[c.name] > SLOW_PEER_RUNS:
                    cap[c.name] = SLOW_PEER_RUNS
                    c.note = _join(c.note, f"{SLOW_PEER_RUNS} runs only (first run took {t:.0f} s)")
            del result
            print(f"  [case {case}] round {rnd + 1}/{repeat}  {c.name:<34} {t:9.4f} s  "
                  f"peak +{mb:8.1f} MB", flush=True)
    for c in contenders:
        c.runs = len(times[c.name])
        c.measured = Measured(min(times[c.name]), times[c.name], max(peaks[c.name]))
        if c.runs < repeat and c.max_repeat is not None and "runs only" not in c.note:
            c.note = _join(c.note, f"{c.runs} runs only (slow peer)")
        c.error = check.errors.get(c.name)
        c.fn = c.prepare = None   # the closures hold the case's data: let them go with the case
    check.ref = None
    release_memory()


def _join(a: str, b: str) -> str:
    return f"{a}; {b}" if a else b


# ======================================================================================
# Correctness
# ======================================================================================

def max_rel_err(x: np.ndarray, ref: np.ndarray, chunk: int = 32) -> float:
    """max over lines of ||x_l − ref_l||_F / ||ref_l||_F (lines: the first axis)."""
    if x.shape != ref.shape:
        raise ValueError(f"result shape {x.shape} differs from the reference {ref.shape}")
    worst = 0.0
    for s in range(0, x.shape[0], chunk):
        d = np.asarray(x[s:s + chunk]) - np.asarray(ref[s:s + chunk])
        axes = tuple(range(1, d.ndim))
        num = np.sqrt(np.sum(np.abs(d) ** 2, axis=axes))
        den = np.sqrt(np.sum(np.abs(np.asarray(ref[s:s + chunk])) ** 2, axis=axes))
        rel = np.where(den > 0, num / np.where(den > 0, den, 1.0), num)
        worst = max(worst, float(np.max(rel)))
    return worst


class ErrorCheck:
    """Keeps the reference result and the error of every other contender against it."""

    def __init__(self, reference: str):
        self.reference = reference
        self.ref: np.ndarray | None = None
        self.errors: dict[str, float | None] = {}

    def __call__(self, c: Contender, result: Any) -> None:
        arr = c.to_lines(result) if c.to_lines else result
        if c.name == self.reference:
            self.ref = arr
            self.errors[c.name] = None       # the reference itself
            return
        if self.ref is None:
            raise RuntimeError(f"reference {self.reference!r} must run before {c.name!r}")
        self.errors[c.name] = max_rel_err(arr, self.ref)



# ======================================================================================
# Cases
# ======================================================================================

def one_blas_thread(fn: Callable[[], Any]) -> Callable[[], Any]:
    """``fn`` run with numpy's BLAS limited to one thread (threadpoolctl): the
    per-core reference row of a case."""
    from threadpoolctl import threadpool_limits

    def run() -> Any:
        with threadpool_limits(limits=1, user_api="blas"):
            return fn()
    return run


def describe_target(text: str, value: float, threshold: float, unit: str) -> str:
    """One target as the report writes it (the one home of its format)."""
    if unit == "x":
        return f"{text}: {value:.2f}x (target >= {threshold:g}x)"
    if unit == "x_max":
        return f"{text}: {value:.2f}x (target <= {threshold:g}x)"
    if unit == "s":
        return f"{text}: {value:.1f} s (target <= {threshold:g} s)"
    return f"{text}: {value:.1f} MB (target <= {threshold:.1f} MB)"


@dataclass
class Target:
    text: str
    value: float
    threshold: float
    unit: str                     # "x" (speed-up, >=), "x_max" (cost ratio, <=), "MB" (memory, <=), "s" (time, <=)

    @property
    def met(self) -> bool:
        return self.value >= self.threshold if self.unit == "x" else self.value <= self.threshold

    def describe(self) -> str:
        return describe_target(self.text, self.value, self.threshold, self.unit)


@dataclass
class CaseResult:
    case: str
    title: str
    nf: int
    params: dict[str, Any]
    output_bytes: int
    contenders: list[Contender]
    reference: str
    fbsfast_ref: str                 # the fbsfast row the ratios are against
    targets: list[Target] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    limit: dict[str, Any] | None = None
    threads: dict[str, Any] | None = None

    def get(self, name: str) -> Contender:
        return next(c for c in self.contenders if c.name == name)

    def speedup(self, peer: str, fast: str) -> float:
        return self.get(peer).measured.best / self.get(fast).measured.best

class Bench:
    """Settings and shared state of one benchmark run."""

    def __init__(self, quick: bool, repeat: int, threads: int | None):
        self.quick = quick
        self.repeat = repeat
        self.threads = threads
        self.div = QUICK_DIVISOR if quick else 1
        self.cc_stack: tuple[np.ndarray, str] | None = None   # Cc for the limit (case 4)
        self._gemm: dict[int, float] = {}

    def gemm_rate(self, threads: int) -> float:
        """:func:`gemm_rate`, measured once per run and thread count."""
        if threads not in self._gemm:
            self._gemm[threads] = gemm_rate(threads)
        return self._gemm[threads]

    def nf(self, key: str) -> int:
        return max(1, SIZES[key] // self.div)

    def cores(self) -> int:
        avail = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        return max(1, min(self.fbsfast_threads(), avail))

    def fbsfast_threads(self) -> int:
        """The threads fbsfast runs with (``--threads``, else its own default)."""
        return fbsfast.SolveOptions(threads=self.threads).resolved_threads


def attach_limit(res: CaseResult, limit: dict[str, Any]) -> None:
    """The case-4 figure (one LAPACK SVD per line / cores) beside a case, for
    reference: fbsfast does not compute an SVD on a certified line, so this
    is not a floor; :func:`attach_roofline` gives the floor."""
    t = limit["seconds_per_line"] * res.nf / limit["cores"]
    fb = res.get(res.fbsfast_ref).measured.best
    res.notes.append(f"one LAPACK SVD of Cc per line ({limit['cc_from']}) / {limit['cores']} cores would take "
                     f"{t:.4f} s; {res.fbsfast_ref} takes {fb / t:.2f}x that (not a floor: no SVD is needed "
                     "where an LU is certified).")


# ======================================================================================
# The roofline: the least time the work can take on this machine
# ======================================================================================

@dataclass
class Work:
    """What a case's answer needs at the least, whoever computes it: the bytes
    that must be read and written (inputs used, output written once) and the
    real floating-point operations (a complex multiply-add is 8)."""
    bytes: float
    flops: float
    what: str


GEMM_N = 1024                  # the complex matmul whose rate is the compute roof
COPY_CAP_BYTES = 1 << 30       # the copy that measures bandwidth moves at most this much


def _best(fn: Callable[[], Any], k: int = 3) -> float:
    t = []
    for _ in range(k):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    return min(t)


def copy_bandwidth(nbytes: float) -> float:
    """Bytes per second of a numpy copy moving ``nbytes`` (half read, half
    written; at most :data:`COPY_CAP_BYTES`), into a buffer touched before."""
    n = int(max(1 << 20, min(nbytes, COPY_CAP_BYTES)) // 32)       # complex128 elements per side
    src = np.ones(n, dtype=np.complex128)
    dst = np.empty_like(src)
    dst[:] = 0
    t = _best(lambda: np.copyto(dst, src))
    return 32.0 * n / t


DISK_CAP_BYTES = 1 << 30       # the cold read that measures the disk reads at most this much
DISK_BLOCK = 8 << 20           # in blocks of this size


def io_read_bytes() -> int | None:
    """Bytes this process has had read from storage (``read_bytes`` of
    /proc/self/io: page-cache hits do not count); None where not available."""
    try:
        with open("/proc/self/io") as f:
            for line in f:
                if line.startswith("read_bytes:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None


def drop_cached_pages(path: Path) -> None:
    """Evict a file's pages from the page cache (``posix_fadvise`` DONTNEED,
    after an fsync: dirty pages cannot be dropped), so its next read comes
    from the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)


@dataclass
class DiskRead:
    """A cold sequential read of a file: the disk's read bandwidth as this
    run sees it. ``cold``: /proc/self/io confirms the bytes came from
    storage (else a page-cache figure, an upper bound)."""
    bytes_per_s: float
    nbytes: int
    from_disk: int | None
    cold: bool
    path: str


def disk_read_bandwidth(path: Path, repeat: int = 2) -> DiskRead:
    """Read bandwidth of the disk holding ``path``: a large file read
    sequentially in :data:`DISK_BLOCK` blocks, its pages dropped before each
    of ``repeat`` passes; the best pass. The file is ``path``'s first
    :data:`DISK_CAP_BYTES`, or where ``path`` is smaller a scratch file of
    that size beside it (a small file's cold read overstates the disk:
    read-ahead and the host's cache of a virtual disk)."""
    if os.stat(path).st_size >= DISK_CAP_BYTES:
        return _cold_read(path, repeat)
    scratch = path.parent / f".{path.name}.disk-bandwidth.tmp"
    try:
        with open(scratch, "wb") as f:
            rng = np.random.default_rng(0)
            for _ in range(DISK_CAP_BYTES // DISK_BLOCK):
                f.write(rng.bytes(DISK_BLOCK))
        return _cold_read(scratch, repeat)
    finally:
        scratch.unlink(missing_ok=True)


def _cold_read(path: Path, repeat: int) -> DiskRead:
    n = min(os.stat(path).st_size, DISK_CAP_BYTES)
    buf = bytearray(DISK_BLOCK)
    view = memoryview(buf)
    best: tuple[float, int | None] = (float("inf"), None)
    for _ in range(repeat):
        drop_cached_pages(path)
        r0 = io_read_bytes()
        fd = os.open(path, os.O_RDONLY)
        try:
            got, t0 = 0, time.perf_counter()
            while got < n:
                k = os.readv(fd, [view[:min(DISK_BLOCK, n - got)]])
                if k == 0:
                    break
                got += k
            t = time.perf_counter() - t0
        finally:
            os.close(fd)
        r1 = io_read_bytes()
        if t < best[0]:
            best = (t, None if r0 is None or r1 is None else r1 - r0)
    t, from_disk = best
    return DiskRead(n / t, n, from_disk, from_disk is not None and from_disk >= 0.9 * n, str(path))


def gemm_rate(threads: int) -> float:
    """Real flop/s of a large complex matmul (numpy's BLAS zgemm, ``threads``
    BLAS threads): the compute roof."""
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(0)
    a = rng.standard_normal((GEMM_N, GEMM_N)) + 1j * rng.standard_normal((GEMM_N, GEMM_N))
    b = a.T.copy()
    with threadpool_limits(limits=threads, user_api="blas"):
        a @ b
        t = _best(lambda: a @ b)
    return 8.0 * GEMM_N**3 / t


def attach_roofline(res: CaseResult, bench: Bench, work: Work, disk_bytes: float = 0.0,
                    disk: DiskRead | None = None) -> None:
    """The limit row of a case: ``max(bytes / copy bandwidth, flops / GEMM rate
    on the cores fbsfast ran on)``, measured in this run, and fbsfast's time
    as a multiple of it. Data streamed from disk (it does not fit in memory):
    ``disk_bytes`` read from it at ``disk``'s measured read bandwidth is a
    third term of the max."""
    cores = bench.cores()
    bw = copy_bandwidth(work.bytes)
    rate = bench.gemm_rate(cores)
    t_mem, t_flop = work.bytes / bw, work.flops / rate
    t_disk = disk_bytes / disk.bytes_per_s if disk is not None and disk_bytes > 0 else 0.0
    floor = max(t_mem, t_flop, t_disk)
    fb = res.get(res.fbsfast_ref).measured.best
    bound = "disk" if t_disk >= max(t_mem, t_flop) else "memory" if t_mem >= t_flop else "compute"
    res.limit = {"kind": "roofline", "bytes": work.bytes, "flops": work.flops, "what": work.what,
                 "copy_GBps": bw / 1e9, "gemm_Gflops": rate / 1e9, "cores": cores,
                 "memory_s": t_mem, "compute_s": t_flop, "floor_seconds": floor,
                 "lines_per_s": res.nf / floor, "fbsfast_over_floor": fb / floor, "bound": bound}
    terms = (f"{work.bytes / 1e6:,.0f} MB / {bw / 1e9:.1f} GB/s numpy copy = {t_mem:.4f} s, "
             f"{work.flops / 1e9:,.2f} Gflop / {rate / 1e9:.1f} Gflop/s zgemm on {cores} cores = {t_flop:.4f} s")
    if disk is not None:
        res.limit.update(disk_bytes=disk_bytes, disk_read_GBps=disk.bytes_per_s / 1e9, disk_s=t_disk,
                         disk_cold=disk.cold)
        if disk_bytes > 0:
            terms += (f", {disk_bytes / 1e6:,.0f} MB read from disk / {disk.bytes_per_s / 1e9:.2f} GB/s "
                      f"measured {'cold' if disk.cold else 'warm (the cache was not dropped: an upper bound)'} "
                      f"read = {t_disk:.4f} s")
    res.notes.append(f"limit row (roofline, {work.what}): max({terms}); {res.fbsfast_ref} takes "
                     f"{fb / floor:.2f}x the floor.")


def attach_threads(res: CaseResult, many: str, one: str, bench: Bench) -> None:
    """Parallel efficiency of the fbsfast row ``many`` (all threads) against
    the same call with one thread (row ``one``): ``t1 / (cores · tN)``."""
    cores = bench.cores()
    t1, tn = res.get(one).measured.best, res.get(many).measured.best
    res.threads = {"row": many, "one_thread_s": t1, "all_threads_s": tn, "cores": cores,
                   "speedup": t1 / tn, "efficiency": t1 / (cores * tn)}
    res.notes.append(f"threads: {many} takes {t1:.4f} s on one thread, {tn:.4f} s on {cores}: "
                     f"{t1 / tn:.2f}x, parallel efficiency {t1 / (cores * tn):.0%}.")
