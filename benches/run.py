#!/usr/bin/env python3
"""fbsfast benchmark: fbsfast against the numpy that pyFBS and SDynPy users write.

Every case runs fbsfast and its numpy peers on the same data in the same
process, interleaving the runs (A, B, A, B, ...), and reports the best
(minimum) of ``--repeat`` runs, the peak memory each call adds, and the
largest per-line relative Frobenius error of every result against the numpy
reference of the case.

Cases
  1  ``fbsfast.pinv`` vs ``np.linalg.pinv`` on a (4096, 60, 60) complex stack
  2  ``fbsfast.lm_fbs`` full output (nf=1024, n_A=100, n_B=220, m=60) vs the
     pyFBS expression, the SDynPy-style expression and hand-optimised numpy
  3  ``fbsfast.lm_fbs`` with ``rows``/``cols`` (nf=4096, 201 outputs x 6
     inputs, m=60) vs the pyFBS expression evaluated in chunks of lines and
     hand-optimised numpy (pinv and solve)
  4  the floor: one LAPACK SVD of the m x m interface matrix per line (numpy
     ``np.linalg.svd`` on the case-3 ``Cc`` stack, one BLAS thread) divided
     by the cores; it runs whenever case 2 or 3 does and is shown beside them
  5  ``fbsfast.symmetrise`` of a (4096, 200, 200) FRF matrix, 8 bands, vs the
     numpy implementation of eqs. 4.30-4.33 (an SVD per pair and band) and a
     hand-optimised numpy one (the 2 x 2 Gram matrix in closed form)
  6  ``fbsfast.smooth`` of a (4096, 200, 200) FRF matrix, 8 bands, 20
     components, vs numpy (the SVD of each band's observation matrix, eq. 4.27)
     and hand-optimised numpy (Gram matrix + eigh)
  7  modal FRF synthesis (eq. 4.41), 4096 lines x 200 outputs x 60 inputs x
     200 modes: ``fbsfast.ModalModel.frf`` vs the einsum reference of pyFBS's
     ``frf_synth`` style and einsum with ``optimize=True``
  8  the road-noise dataset L (``fbsfast.datasets.road_noise``: 4096 lines,
     1000 body channels, 60 interface DoFs through bushings and K(w) mounts):
     ``Assembly.couple`` of every output to the two tyre-patch inputs vs the
     pyFBS and SDynPy expressions (chunked: the whole set does not fit) and
     hand-optimised numpy, the error against the exact assembled model, the
     generation times of S, M and L, and the limit row of this Cc
  9  scaling curves (``benches/scaling.py``): time against lines, interface
     DoFs and channels, fbsfast and hand numpy, fitted exponents, PNG
 10  the road-noise dataset XL (16384 lines, 120 interface DoFs): generated
     with B written to HDF5 (complex64) chunk by chunk, coupled with
     ``Assembly.couple_to_hdf5`` reading B a chunk at a time; the peers
     cannot hold it (the table says why); the error against the exact model

Usage (from the repository root)::

    python benches/run.py                      # full run (idle machine!)
    python benches/run.py --quick              # smoke test, nf / 16, 2 runs
    python benches/run.py --cases 1,3 --repeat 7 --threads 2
    python benches/run.py --markdown docs/benchmarks.md

Timing: ``time.perf_counter`` around the call only. Before every run (outside
the timing) the garbage collector runs, ``malloc_trim(0)`` hands freed heap
memory back to the OS and the script pauses 0.25 s so that OpenBLAS threads
still spinning after the previous contender's call have gone to sleep; so
every call starts from the same state and its peak
memory (``/proc/self/clear_refs`` + ``VmHWM``, else 2 ms ``VmRSS`` sampling) is
peak − RSS before the call, result included. A contender whose second-best
run is more than 30 % above its best is flagged "noisy": rerun on an idle
machine (numpy's OpenBLAS threads degrade badly when a core is taken).

The full run needs about 14 GB of free memory (case 3 builds the 7 GB
block-diagonal admittance a pyFBS user would hold) and several minutes.
Results go to ``benches/results.json`` (``benches/results-quick.json`` with
``--quick``), merged per case: a run of some cases keeps the others' last
results (each case records its own date, commit and machine load). The
markdown tables are rendered from that file (``--render`` re-renders without
running anything).

Dependencies: the standard library, numpy, threadpoolctl, fbsfast.
"""

from __future__ import annotations

import json
import os
import sys

# --- run numpy at its best: no OpenBLAS core-type / cache-size overrides ---------------
# This must happen before numpy (and so OpenBLAS) is loaded.
_REEXEC_MARKER = "FBSFAST_BENCH_REEXECUTED"
_OPENBLAS_OVERRIDES = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")


def _reexec_without_openblas_overrides() -> None:
    """Re-execute this script once with the OpenBLAS overrides removed."""
    if os.environ.get(_REEXEC_MARKER):
        return
    found = {k: os.environ[k] for k in _OPENBLAS_OVERRIDES if k in os.environ}
    if not found:
        return
    env = {k: v for k, v in os.environ.items() if k not in _OPENBLAS_OVERRIDES}
    env[_REEXEC_MARKER] = json.dumps(found)
    argv = list(getattr(sys, "orig_argv", None) or [sys.executable, *sys.argv])
    print(f"[bench] re-executing without {', '.join(sorted(found))} so numpy's OpenBLAS picks its own kernels",
          flush=True)
    sys.stderr.flush()
    os.execve(sys.executable, argv, env)


if __name__ == "__main__":
    _reexec_without_openblas_overrides()

# ruff: noqa: E402  (imports after the re-exec on purpose)
import argparse
import ctypes
import gc
import platform
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Callable, NamedTuple

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

import fbsfast

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import scaling as scaling_mod  # noqa: E402  (benches/scaling.py, beside this script)

SCALING_PNG = "scaling.png"
MB = 1024.0 * 1024.0
QUICK_DIVISOR = 16
MEMORY_SLACK_MB = 64.0          # case 2: fbsfast peak <= output + 64 MB
SLOW_PEER_SECONDS = 20.0        # a numpy peer whose first run takes longer ...
SLOW_PEER_RUNS = 2              # ... is run at most this many times
SETTLE_SECONDS = 0.25           # idle pause before every timed run (outside the timing)
NOISY_SPREAD = 1.3              # flag a contender whose second-best run is 30 % above its best
MD_BEGIN = "<!-- bench:begin -->"
MD_END = "<!-- bench:end -->"
CASES = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12)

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

def _status_kb(field_name: str) -> int:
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
        try:
            _LIBC.malloc_trim(0)
        except AttributeError:
            pass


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
    high = _status_kb("VmHWM")
    del block
    release_memory()
    if not _reset_peak():
        return False
    return _status_kb("VmHWM") < high - 32 * 1024


class PeakMemory:
    """Peak resident memory added by a block of code, in MB (``.extra_mb``).

    Resets the kernel's high-water mark (``echo 5 > /proc/self/clear_refs``)
    and reads ``VmHWM`` afterwards; where that is not possible, a thread
    samples ``VmRSS`` every 2 ms. The figure is peak − RSS before the block,
    so it includes the result the block returns.
    """

    method = "clear_refs"  # set by select_memory_method()

    def __enter__(self) -> "PeakMemory":
        if PeakMemory.method == "clear_refs":
            _reset_peak()
            self.before = _status_kb("VmRSS")
        else:
            self.before = _status_kb("VmRSS")
            self.peak = self.before
            self._stop = threading.Event()
            self._thread = threading.Thread(target=self._sample, daemon=True)
            self._thread.start()
        return self

    def _sample(self) -> None:
        while not self._stop.wait(0.002):
            self.peak = max(self.peak, _status_kb("VmRSS"))

    def __exit__(self, *exc: Any) -> None:
        if PeakMemory.method == "clear_refs":
            peak = _status_kb("VmHWM")
        else:
            self._stop.set()
            self._thread.join()
            peak = max(self.peak, _status_kb("VmRSS"))
        self.extra_mb = max(0, peak - self.before) / 1024.0


def select_memory_method() -> str:
    PeakMemory.method = "clear_refs" if _clear_refs_works() else "sampling VmRSS every 2 ms"
    return PeakMemory.method


class Timer:
    """Wall-clock time of a block (``.seconds``), ``time.perf_counter``."""

    def __enter__(self) -> "Timer":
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
    with PeakMemory() as mem:
        with Timer() as t:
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
    runs: int = 0                               # filled in by interleave
    measured: Measured | None = None
    error: float | None = None

    @property
    def spread(self) -> float | None:
        """Second-best over best time: how far the runs agree (None for one run)."""
        t = sorted(self.measured.times)
        return t[1] / t[0] if len(t) > 1 and t[0] > 0 else None


def interleave(case: str, contenders: list[Contender], repeat: int, check: "ErrorCheck") -> None:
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
        c.fn = None          # the closure holds the case's data: let it go with the case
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
# Data
# ======================================================================================

def random_complex(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def random_symmetric(rng: np.random.Generator, nf: int, n: int, chunk: int = 128) -> np.ndarray:
    """(nf, n, n) complex symmetric (Y = Yᵀ, like a reciprocal receptance), in chunks of lines."""
    out = np.empty((nf, n, n), dtype=np.complex128)
    for s in range(0, nf, chunk):
        e = min(nf, s + chunk)
        r = random_complex(rng, (e - s, n, n))
        np.add(r, r.transpose(0, 2, 1), out=out[s:e])
        out[s:e] *= 0.5
    return out


def blockdiag(blocks: list[np.ndarray]) -> np.ndarray:
    """The (nf, n, n) block-diagonal admittance pyFBS works on."""
    nf = blocks[0].shape[0]
    n = sum(b.shape[1] for b in blocks)
    Y = np.zeros((nf, n, n), dtype=np.complex128)
    o = 0
    for b in blocks:
        k = b.shape[1]
        Y[:, o:o + k, o:o + k] = b
        o += k
    return Y


def mem_available_bytes() -> int:
    with open("/proc/meminfo") as f:
        for line in f:
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    return 0


def case3_data(nf: int) -> dict[str, Any]:
    """Case 3 substructures: A = 6 inputs + 60 interface, B = 60 interface + 201 outputs."""
    s = SIZES
    n_in, m, n_out = s["c3_in"], s["c3_m"], s["c3_out"]
    nA, nB = n_in + m, m + n_out
    rng = np.random.default_rng(0)
    Y_A = random_symmetric(rng, nf, nA)
    Y_B = random_symmetric(rng, nf, nB)
    ca = np.arange(n_in, nA)              # A's interface (A-local)
    cb = np.arange(m)                     # B's interface (B-local)
    ia = np.arange(n_in)                  # A's inputs (A-local)
    ob = np.arange(m, nB)                 # B's outputs (B-local)
    Bu = fbsfast.signed_boolean([(int(i), nA + int(j)) for i, j in zip(ca, cb)], nA + nB)
    return dict(Y_A=Y_A, Y_B=Y_B, nA=nA, nB=nB, m=m, ca=ca, cb=cb, ia=ia, ob=ob, Bu=Bu,
                rows=nA + ob, cols=ia)


def roadnoise_problem(ds: Any) -> dict[str, Any]:
    """What a numpy user builds from the road-noise FRFs: the signed Booleans
    Bu (on outputs) and Bf (on inputs) of the block-diagonal Y, the A- and
    B-local indices of every interface pair, and the connectors' flexibility
    Γ (nf, m) (1/k of every spring, 1/K(ω) of every mount)."""
    A, B = ds.A, ds.B
    pairs = [(a, b) for (_, ad, _, bdofs, _, _) in ds.connections for a, b in zip(ad, bdofs)]
    G = np.concatenate([conn.flexibility(ds.freq, ad) for (_, ad, _, _, conn, _) in ds.connections], axis=1)
    m = len(pairs)
    ao = np.array([A.outputs.index(a) for a, _ in pairs])
    ai = np.array([A.inputs.index(a) for a, _ in pairs])
    bo = np.array([B.outputs.index(b) for _, b in pairs])
    bi = np.array([B.inputs.index(b) for _, b in pairs])
    nAo, nAi = len(A.outputs), len(A.inputs)
    Bu = np.zeros((m, nAo + len(B.outputs)))
    Bf = np.zeros((m, nAi + len(B.inputs)))
    k = np.arange(m)
    Bu[k, ao], Bu[k, nAo + bo] = 1.0, -1.0
    Bf[k, ai], Bf[k, nAi + bi] = 1.0, -1.0
    inputs = ["A/ti_l:INP:+Z", "A/ti_l:INP:+RX"]
    return dict(A=A, B=B, nf=ds.freq.size, m=m, G=G, ao=ao, ai=ai, bo=bo, bi=bi, Bu=Bu, Bf=Bf,
                cols=np.array([A.inputs.index(i.split("/", 1)[1]) for i in inputs]), inputs=inputs,
                outputs=[f"A/{o}" for o in A.outputs] + [f"B/{o}" for o in B.outputs])


def machine_mem_gb() -> float:
    with open("/proc/meminfo") as f:
        return int(f.readline().split()[1]) / 1024 / 1024


def ds_bytes(*frfs: Any) -> float:
    return sum(f.data.nbytes for f in frfs) / 1e9


def interface_matrix(Y_A: np.ndarray, Y_B: np.ndarray, ca: np.ndarray, cb: np.ndarray) -> np.ndarray:
    """Cc = Bu Y Buᵀ = Y_A[ca, ca] + Y_B[cb, cb] for the signed Boolean of A-minus-B pairs."""
    return Y_A[:, ca[:, None], ca] + Y_B[:, cb[:, None], cb]


# ======================================================================================
# Cases
# ======================================================================================

@dataclass
class Target:
    text: str
    value: float
    threshold: float
    unit: str                     # "x" (speed-up, >=), "MB" (memory, <=) or "s" (time, <=)

    @property
    def met(self) -> bool:
        return self.value >= self.threshold if self.unit == "x" else self.value <= self.threshold

    def describe(self) -> str:
        if self.unit == "x":
            return f"{self.text}: {self.value:.2f}x (target >= {self.threshold:g}x)"
        if self.unit == "s":
            return f"{self.text}: {self.value:.1f} s (target <= {self.threshold:g} s)"
        return f"{self.text}: {self.value:.1f} MB (target <= {self.threshold:.1f} MB)"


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

    def nf(self, key: str) -> int:
        return max(1, SIZES[key] // self.div)

    # ---------------------------------------------------------------- case 1
    def case1(self) -> CaseResult:
        nf, k = self.nf("c1_nf"), SIZES["c1_k"]
        a = random_complex(np.random.default_rng(0), (nf, k, k))
        th = self.threads
        cs = [
            Contender("np.linalg.pinv(a)", lambda: np.linalg.pinv(a), "numpy"),
            Contender("fbsfast.pinv(a)", lambda: fbsfast.pinv(a, threads=th), "fbsfast"),
            Contender("fbsfast.pinv(a, return_info=True)", lambda: fbsfast.pinv(a, return_info=True, threads=th)[0],
                      "fbsfast", "every line's singular values computed and reported"),
        ]
        check = ErrorCheck(cs[0].name)
        interleave("1", cs, self.repeat, check)
        res = CaseResult("1", f"pinv of a ({nf}, {k}, {k}) random complex stack", nf,
                         {"nf": nf, "k": k}, nf * k * k * 16, cs, cs[0].name, cs[1].name)
        res.targets.append(Target("fbsfast.pinv >= 1.5x faster than np.linalg.pinv",
                                  res.speedup(cs[0].name, cs[1].name), 1.5, "x"))
        return res

    # ---------------------------------------------------------------- case 2
    def case2(self) -> CaseResult:
        s = SIZES
        nf, nA, nB, m = self.nf("c2_nf"), s["c2_nA"], s["c2_nB"], s["c2_m"]
        n = nA + nB
        rng = np.random.default_rng(0)
        Y_A = random_symmetric(rng, nf, nA)
        Y_B = random_symmetric(rng, nf, nB)
        ca = np.arange(nA - m, nA)        # the last 60 DoFs of A (A-local)
        cb = np.arange(m)                 # the first 60 DoFs of B (B-local)
        Bu = fbsfast.signed_boolean([(int(i), nA + int(j)) for i, j in zip(ca, cb)], n)
        Bf = Bu
        # Outside the timing: what the pyFBS user holds (block-diagonal Y) and what
        # the SDynPy user holds (frequency-last ordinate, (out, in, nf) contiguous).
        Y = blockdiag([Y_A, Y_B])
        H_sdynpy = np.ascontiguousarray(np.moveaxis(Y, 0, -1))
        th = self.threads
        if self.cc_stack is None:
            self.cc_stack = (interface_matrix(Y_A, Y_B, ca, cb), "case 2")

        def pyfbs():
            return Y - Y @ Bf.T @ np.linalg.pinv(Bu @ Y @ Bf.T) @ Bu @ Y

        def sdynpy():
            H = np.moveaxis(H_sdynpy, -1, 0)                       # (nf, n, n) view
            B = Bu
            HC = H - H @ B.T @ (np.linalg.pinv(B @ H @ B.T) @ (B @ H))
            return np.ascontiguousarray(np.moveaxis(HC, 0, -1))    # back to (n, n, nf)

        # Hand-optimised: every product with the signed Boolean B becomes a gather with
        # signs; Y_A[:, ca[:, None], ca] is Y_A[:, ca][:, :, ca] in one gather (no temporary).
        def hand():
            Cc = Y_A[:, ca[:, None], ca] + Y_B[:, cb[:, None], cb]           # Bu Y Bfᵀ
            YBt = np.concatenate([Y_A[:, :, ca], -Y_B[:, :, cb]], axis=1)    # Y Bfᵀ (nf, n, m)
            BuY = np.concatenate([Y_A[:, ca, :], -Y_B[:, cb, :]], axis=2)    # Bu Y  (nf, m, n)
            K = YBt @ (np.linalg.pinv(Cc) @ BuY)
            return np.subtract(Y, K, out=K)

        cs = [
            Contender("pyFBS expression", pyfbs, "numpy",
                      "Y - Y @ Bf.T @ pinv(Bu @ Y @ Bf.T) @ Bu @ Y on blockdiag(Y_A, Y_B)"),
            Contender("fbsfast.lm_fbs svd", lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu, threads=th), "fbsfast"),
            Contender("SDynPy-style expression", sdynpy, "numpy",
                      "H - H @ B.T @ (pinv(B H Bᵀ) @ (B @ H)), pinv in place of SDynPy's solve; "
                      "includes moveaxis (n,n,nf)->(nf,n,n) and the copy back",
                      to_lines=lambda r: np.moveaxis(r, -1, 0)),
            Contender("fbsfast.lm_fbs lu", lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu, method="lu", threads=th),
                      "fbsfast"),
            Contender("fbsfast.lm_fbs svd, return_info",
                      lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu, return_info=True, threads=th)[0], "fbsfast",
                      "every line's singular values computed and reported"),
            Contender("hand-optimised numpy", hand, "numpy",
                      "gathers with signs, pinv(Cc), two matmuls, subtraction in place"),
        ]
        check = ErrorCheck(cs[0].name)
        interleave("2", cs, self.repeat, check)
        out_bytes = nf * n * n * 16
        res = CaseResult("2", f"lm_fbs full output (nf={nf}, n_A={nA}, n_B={nB}, m={m})", nf,
                         {"nf": nf, "n_A": nA, "n_B": nB, "m": m, "n": n}, out_bytes, cs,
                         cs[0].name, "fbsfast.lm_fbs svd")
        res.targets.append(Target("fbsfast svd >= 8x faster than the pyFBS expression",
                                  res.speedup("pyFBS expression", "fbsfast.lm_fbs svd"), 8.0, "x"))
        for meth in ("svd", "lu"):
            res.targets.append(Target(f"fbsfast {meth} peak memory <= output + {MEMORY_SLACK_MB:g} MB",
                                      res.get(f"fbsfast.lm_fbs {meth}").measured.peak_mb,
                                      out_bytes / MB + MEMORY_SLACK_MB, "MB"))
        res.notes.append("SDynPy-style row: np.linalg.pinv used for the constrained matrix (as pyFBS); "
                         "SDynPy's own choice of pinv/solve was not checked here.")
        res.notes.append("Block-diagonal Y and the SDynPy (n, n, nf) copy are built once, outside the timing.")
        return res

    # ---------------------------------------------------------------- case 3
    def case3(self) -> CaseResult:
        nf = self.nf("c3_nf")
        chunk = max(1, SIZES["c3_chunk"] // self.div)
        d = case3_data(nf)
        Y_A, Y_B, Bu = d["Y_A"], d["Y_B"], d["Bu"]
        Bf = Bu
        ca, cb, ia, ob, rows, cols = d["ca"], d["cb"], d["ia"], d["ob"], d["rows"], d["cols"]
        n = d["nA"] + d["nB"]
        self.cc_stack = (interface_matrix(Y_A, Y_B, ca, cb), "case 3")
        th = self.threads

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
            Contender("fbsfast.lm_fbs svd, return_info",
                      lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu, rows=rows, cols=cols, return_info=True, threads=th)[0],
                      "fbsfast", "every line's singular values computed and reported"),
        ]
        check = ErrorCheck(cs[0].name)
        interleave("3", cs, self.repeat, check)
        del Y
        out_bytes = nf * rows.size * cols.size * 16
        res = CaseResult("3", f"lm_fbs targeted (nf={nf}, {rows.size} outputs on B x {cols.size} inputs on A, "
                         f"m={d['m']})", nf,
                         {"nf": nf, "n_A": d["nA"], "n_B": d["nB"], "m": d["m"], "n": n,
                          "rows": int(rows.size), "cols": int(cols.size), "chunk_lines": chunk},
                         int(out_bytes), cs, cs[0].name, "fbsfast.lm_fbs svd")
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
        if res.get(cs[0].name).runs < self.repeat:
            res.notes.append(f"(a) is run {res.get(cs[0].name).runs} times (slow peer), the others {self.repeat}.")
        return res

    # ---------------------------------------------------------------- case 4
    def case4(self) -> CaseResult:
        if self.cc_stack is None:
            d = case3_data(self.nf("c3_nf"))
            self.cc_stack = (interface_matrix(d["Y_A"], d["Y_B"], d["ca"], d["cb"]), "case 3")
            del d
            release_memory()
        Cc, source = self.cc_stack
        nf, m = Cc.shape[0], Cc.shape[1]
        cores = self.cores()
        th = self.threads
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
            interleave("4", cs, self.repeat, check)
        t_svd = cs[0].measured.best
        res = CaseResult("4", f"limit: one LAPACK SVD of the {m}x{m} interface matrix per line "
                         f"({nf} lines, Cc of {source}) / {cores} cores", nf,
                         {"nf": nf, "m": m, "cores": cores, "cc_from": source}, nf * m * m * 16, cs,
                         cs[0].name, "fbsfast.svd(Cc)")
        res.limit = {"svd_stack_seconds": t_svd, "lines": nf, "cores": cores,
                     "seconds_per_line": t_svd / nf, "floor_seconds": t_svd / cores, "cc_from": source}
        res.notes.append(f"floor = {t_svd:.4f} s / {cores} cores = {t_svd / cores:.4f} s for {nf} lines "
                         f"({t_svd / nf * 1e6:.1f} us per line per core).")
        self.cc_stack = None
        return res

    # ---------------------------------------------------------------- case 5
    def case5(self) -> CaseResult:
        nf, n, nb = self.nf("c5_nf"), SIZES["c5_n"], SIZES["c5_bands"]
        rng = np.random.default_rng(0)
        H = np.empty((nf, n, n), dtype=np.complex128)
        for s0 in range(0, nf, 128):      # partly reciprocal FRFs: H + 0.9 Hᵀ
            r = random_complex(rng, (min(nf, s0 + 128) - s0, n, n))
            np.add(r, 0.9 * r.transpose(0, 2, 1), out=H[s0:s0 + r.shape[0]])
        bands = fbsfast.conditioning._bands(nb, nf)
        iu, ju = np.triu_indices(n, 1)
        th = self.threads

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
            Contender("hand-optimised numpy, 2x2 Gram", numpy_gram, "numpy",
                      "closed-form principal direction of each pair's 2 x 2 Gram matrix"),
        ]
        check = ErrorCheck(cs[0].name)
        interleave("5", cs, self.repeat, check)
        res = CaseResult("5", f"symmetrise a ({nf}, {n}, {n}) FRF matrix, {nb} bands, {iu.size} pairs", nf,
                         {"nf": nf, "n": n, "bands": nb, "pairs": int(iu.size)}, nf * n * n * 16, cs,
                         cs[0].name, "fbsfast.symmetrise")
        res.targets.append(Target("fbsfast.symmetrise >= 3x faster than the numpy implementation",
                                  res.speedup(cs[0].name, "fbsfast.symmetrise"), 3.0, "x"))
        return res

    # ---------------------------------------------------------------- case 6
    def case6(self) -> CaseResult:
        nf, n, nb, r = self.nf("c6_nf"), SIZES["c6_n"], SIZES["c6_bands"], SIZES["c6_r"]
        rng = np.random.default_rng(0)
        H = np.empty((nf, n, n), dtype=np.complex128)
        for s0 in range(0, nf, 128):
            H[s0:s0 + 128] = random_complex(rng, (min(nf, s0 + 128) - s0, n, n))
        bands = fbsfast.conditioning._bands(nb, nf)
        th = self.threads

        def project(out, a, b, U):
            Ur = U[:, :r]
            out[a:b] = Ur @ (Ur.conj().T @ H[a:b])

        def numpy_svd():
            # eq. 4.27 as written: the SVD of the band's outputs x (inputs . lines) matrix
            out = H.copy()
            for a, b in bands:
                O = H[a:b].transpose(1, 0, 2).reshape(n, -1)
                U, _, _ = np.linalg.svd(O, full_matrices=False)
                project(out, a, b, U)
            return out

        def numpy_gram():
            out = H.copy()
            for a, b in bands:
                O = H[a:b].transpose(1, 0, 2).reshape(n, -1)
                w, V = np.linalg.eigh(O @ O.conj().T)
                project(out, a, b, V[:, ::-1])
            return out

        cs = [
            Contender("numpy, SVD per band", numpy_svd, "numpy",
                      f"np.linalg.svd of each band's ({n}, {n} x n_band) matrix, {nb} bands, r = {r}"),
            Contender("fbsfast.smooth", lambda: fbsfast.smooth(H, r, bands=nb, threads=th).H, "fbsfast"),
            Contender("hand-optimised numpy, Gram + eigh", numpy_gram, "numpy",
                      "O Oᴴ by BLAS, eigh, projection"),
        ]
        check = ErrorCheck(cs[0].name)
        interleave("6", cs, self.repeat, check)
        res = CaseResult("6", f"smooth a ({nf}, {n}, {n}) FRF matrix, {nb} bands, {r} components", nf,
                         {"nf": nf, "n": n, "bands": nb, "components": r}, nf * n * n * 16, cs,
                         cs[0].name, "fbsfast.smooth")
        res.targets.append(Target("fbsfast.smooth >= 3x faster than the numpy implementation",
                                  res.speedup(cs[0].name, "fbsfast.smooth"), 3.0, "x"))
        return res

    # ---------------------------------------------------------------- case 7
    def case7(self) -> CaseResult:
        s = SIZES
        nf, p, q, r = self.nf("c7_nf"), s["c7_out"], s["c7_in"], s["c7_modes"]
        rng = np.random.default_rng(0)
        n = p + q
        phi = rng.standard_normal((n, r)) / np.sqrt(n)
        fr = np.sort(rng.uniform(5.0, 2000.0, r))
        model = fbsfast.ModalModel(fr, phi, [f"d{i}:+Z" for i in range(n)], damping=0.025)
        freq = np.linspace(1.0, 1000.0, nf)
        outs, ins = model.dofs[:p], model.dofs[p:]
        th = self.threads
        # modal receptances (cheap, shared by every contender's formula)
        w, wr, z = 2 * np.pi * freq, 2 * np.pi * fr, 0.025
        d = 1.0 / (wr[None, :] ** 2 - w[:, None] ** 2 + 2j * z * wr[None, :] * w[:, None])
        L, R = phi[:p], phi[p:]

        cs = [
            Contender("numpy einsum (pyFBS frf_synth style)", lambda: np.einsum("or,kr,ir->koi", L, d, R), "numpy",
                      "np.einsum('or,kr,ir->koi', phi_o, d, phi_i) on precomputed modal receptances"),
            Contender("fbsfast ModalModel.frf", lambda: model.frf(freq, outs, ins, threads=th).data, "fbsfast",
                      "includes computing the modal receptances"),
            Contender("numpy einsum optimize=True", lambda: np.einsum("or,kr,ir->koi", L, d, R, optimize=True),
                      "numpy", "einsum's BLAS contraction path"),
        ]
        check = ErrorCheck(cs[0].name)
        interleave("7", cs, self.repeat, check)
        res = CaseResult("7", f"modal synthesis, {nf} lines x {p} outputs x {q} inputs x {r} modes", nf,
                         {"nf": nf, "outputs": p, "inputs": q, "modes": r}, nf * p * q * 16, cs, cs[0].name,
                         "fbsfast ModalModel.frf")
        res.targets.append(Target("fbsfast synthesis >= 5x faster than the einsum reference",
                                  res.speedup(cs[0].name, "fbsfast ModalModel.frf"), 5.0, "x"))
        return res

    # ---------------------------------------------------------------- case 12
    def case12(self) -> CaseResult:
        """Connector sweep: the road-noise mic response for many bushing
        stiffness sets (one Rust call) against a loop of couplings."""
        from fbsfast import sensitivity as sens
        from fbsfast.datasets import road_noise

        size = "S" if self.quick else SIZES["c12_size"]
        P = max(8, SIZES["c12_variants"] // self.div)
        n_cmp = max(4, SIZES["c12_compare"] // self.div)
        ds = road_noise(size, seed=0, threads=self.threads)
        asm = ds.assembly()
        springs = [c.name for c in asm.connections if isinstance(c.connector, fbsfast.Spring)]
        rng = np.random.default_rng(0)
        variants = [{f"stiffness.{n}": float(10 ** rng.uniform(4.5, 6.5)) for n in springs} for _ in range(P)]
        outs, ins = ["B/mic:reri:S"], [f"A/{x}" for x in ("ti_l:INP:+Z", "ti_l:INP:+RX")]
        th = self.threads
        sub = variants[:n_cmp]
        # the numpy peer gets the gathered blocks for free (a careful user would gather once too)
        base = sens._flex_from_variants(asm, sub, ds.interface_dofs)
        G = base[0][:, 0, :]                       # (n_cmp, m): the springs are frequency independent
        C, X, Yy, D = base[3].blocks(outs, ins, threads=th)
        eye = np.arange(C.shape[1])

        def numpy_loop() -> np.ndarray:
            out = np.empty((len(sub),) + D.shape, complex)
            for v in range(len(sub)):
                Cv = C.copy()
                Cv[:, eye, eye] += G[v]
                out[v] = D - X @ np.linalg.solve(Cv, Yy)
            return out

        def fbsfast_loop() -> np.ndarray:
            return np.stack([sens.apply(asm, v).couple(outs, ins, method="lu", threads=th).data for v in sub])

        cs = [
            Contender("numpy loop (hand solve per variant)", numpy_loop, "numpy",
                      "D - x @ np.linalg.solve(Cc + Γ_v, y) per variant, blocks gathered once beforehand"),
            Contender("fbsfast sweep (one call)", lambda: sens.sweep(asm, outs, ins, sub, threads=th).data,
                      "fbsfast", "parameters to Γ, blocks gathered once, (variant, line) tasks in Rust"),
            Contender("Python loop over fbsfast couple", fbsfast_loop, "fbsfast",
                      "apply() + Assembly.couple(method='lu') per variant"),
        ]
        check = ErrorCheck(cs[0].name)
        interleave("12", cs, self.repeat, check)
        nf = ds.freq.size
        res = CaseResult("12", f"connector sweep, road-noise {size} ({nf} lines, {ds.interface_dofs} interface DoFs): "
                         f"mic response, {len(springs)} bushing stiffnesses varied, {n_cmp} variants "
                         "(lines/s = variant-lines per second)", nf * n_cmp,
                         {"size": size, "variants": n_cmp, "springs": len(springs)},
                         n_cmp * nf * 2 * 16, cs, cs[0].name, "fbsfast sweep (one call)")
        full = measure(lambda: sens.sweep(asm, outs, ins, variants, threads=th).data, 1)
        res.notes.append(f"all {P} variants in one sweep: {full.best:.1f} s "
                         f"({P * nf / full.best:,.0f} variant-lines/s), peak +{full.peak_mb:.0f} MB")
        res.targets.append(Target(f"{P} variants of the {size} mic response in one sweep", full.best,
                                  30.0 if not self.quick else 60.0, "s"))
        res.targets.append(Target("fbsfast sweep >= 1.5x faster than the Python loop over couple",
                                  res.speedup("Python loop over fbsfast couple", "fbsfast sweep (one call)"), 1.5, "x"))
        return res

    # ---------------------------------------------------------------- case 11
    def case11(self) -> CaseResult:
        """Virtual point transformation of a measured body (§4.4): a few
        instrumented interfaces among many passed-through channels."""
        from scipy.linalg import block_diag

        from fbsfast import vpt

        s = SIZES
        nf, n_vp, n_s, n_i = self.nf("c11_nf"), s["c11_vps"], s["c11_sensors"], s["c11_impacts"]
        p_out, p_in = s["c11_pass_out"], s["c11_pass_in"]
        rng = np.random.default_rng(0)
        labels, pos, dirs, groups, ilabels, ipos, idirs, igroups, points = [], [], [], [], [], [], [], [], []
        for v in range(n_vp):
            c = rng.uniform(-1, 1, 3)
            points.append(vpt.VirtualPoint(f"VP{v}", c))
            for k in range(n_s):
                p = c + 0.05 * rng.standard_normal(3)
                for d, e in zip("XYZ", np.eye(3)):
                    labels.append(f"v{v}s{k}:+{d}"), pos.append(p), dirs.append(e), groups.append(f"VP{v}")
            for k in range(n_i):
                e = rng.standard_normal(3)
                ilabels.append(f"v{v}i{k}:S"), ipos.append(c + 0.05 * rng.standard_normal(3))
                idirs.append(e / np.linalg.norm(e)), igroups.append(f"VP{v}")
        for k in range(p_out):
            labels.append(f"body{k}:+Z"), pos.append(np.zeros(3)), dirs.append(np.eye(3)[2]), groups.append(None)
        for k in range(p_in):
            ilabels.append(f"drive{k}:+Z"), ipos.append(np.zeros(3)), idirs.append(np.eye(3)[2]), igroups.append(None)
        ch = vpt.Channels(tuple(labels), np.array(pos), np.array(dirs), tuple(groups))
        imp = vpt.Channels(tuple(ilabels), np.array(ipos), np.array(idirs), tuple(igroups))
        V = vpt.VPT(ch, imp, points)
        Y = random_complex(rng, (nf, len(ch), len(imp)))
        # the dense matrices pyFBS builds (block-diagonal IDMs plus identity for the other channels)
        Tu = block_diag(*[V.Tu[p.name] for p in points], np.eye(p_out))
        Tf = block_diag(*[V.Tf[p.name] for p in points], np.eye(p_in))
        g_o, g_i = 3 * n_s * n_vp, n_i * n_vp
        Tu_g, Tf_g = Tu[: 6 * n_vp, :g_o], Tf[:g_i, : 6 * n_vp]

        def hand() -> np.ndarray:
            out = np.empty((nf, 6 * n_vp + p_out, 6 * n_vp + p_in), complex)
            Yg = Y[:, :g_o, :g_i]
            out[:, : 6 * n_vp, : 6 * n_vp] = Tu_g @ Yg @ Tf_g
            out[:, : 6 * n_vp, 6 * n_vp:] = Tu_g @ Y[:, :g_o, g_i:]
            out[:, 6 * n_vp:, : 6 * n_vp] = Y[:, g_o:, :g_i] @ Tf_g
            out[:, 6 * n_vp:, 6 * n_vp:] = Y[:, g_o:, g_i:]
            return out

        th = self.threads
        cs = [
            Contender("pyFBS VPT.apply_VPT (Tu @ Y @ Tf)", lambda: Tu @ Y @ Tf, "numpy",
                      "dense Tu, Tf with identity blocks for the passed-through channels, as pyFBS builds them"),
            Contender("fbsfast VPT.transform", lambda: V.transform(Y, threads=th), "fbsfast",
                      "block products in Rust, passed-through channels gathered"),
            Contender("hand-optimised numpy (blocks)", hand, "numpy", "the four blocks, BLAS matmuls"),
        ]
        check = ErrorCheck(cs[0].name)
        interleave("11", cs, self.repeat, check)
        res = CaseResult("11", f"virtual point transformation, {nf} lines, {n_vp} VPs x ({n_s} triaxial sensors, "
                         f"{n_i} impacts) + {p_out} outputs / {p_in} inputs passed through", nf,
                         {"nf": nf, "vps": n_vp, "channels": len(ch), "impacts": len(imp)},
                         nf * Tu.shape[0] * Tf.shape[1] * 16, cs, cs[0].name, "fbsfast VPT.transform")
        res.targets.append(Target("fbsfast VPT >= 3x faster than pyFBS's dense Tu @ Y @ Tf",
                                  res.speedup(cs[0].name, "fbsfast VPT.transform"), 3.0, "x"))
        return res

    # ---------------------------------------------------------------- case 8
    def case8(self) -> CaseResult:
        size = "S" if self.quick else SIZES["c8_size"]
        from fbsfast.datasets import road_noise

        gen = {}
        for sz in (("S",) if self.quick else ("S", "M")) + ((size,) if size not in ("S", "M") else ()):
            t0 = time.perf_counter()
            ds = road_noise(sz, seed=0, threads=self.threads)
            gen[sz] = time.perf_counter() - t0
            if sz != size:
                del ds
                release_memory()
        p = roadnoise_problem(ds)
        A, B, nf, m, G = p["A"], p["B"], p["nf"], p["m"], p["G"]
        ao, ai, bo, bi, cols = p["ao"], p["ai"], p["bo"], p["bi"], p["cols"]
        Bu, Bf = p["Bu"], p["Bf"]
        nAo, nAi = A.data.shape[1], A.data.shape[2]
        asm = ds.assembly()
        outs, ins = p["outputs"], p["inputs"]
        chunk = max(1, SIZES["c3_chunk"] // self.div)
        th = self.threads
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
            Contender("(c) hand-optimised, pinv", lambda: hand(lambda C, y: np.linalg.pinv(C) @ y), "numpy",
                      "signed gathers, pinv(Cc + Gamma), two matmuls, only the wanted columns"),
            Contender("(c) hand-optimised, solve", lambda: hand(np.linalg.solve), "numpy",
                      "signed gathers, solve(Cc + Gamma, y), two matmuls"),
        ]
        check = ErrorCheck(cs[0].name)
        interleave("8", cs, self.repeat, check)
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
        if res.get(cs[0].name).runs < self.repeat:
            res.notes.append(f"(a), (b) are run {res.get(cs[0].name).runs} times (slow peers), the others "
                             f"{self.repeat}.")
        # the limit: one LAPACK SVD of this data's interface matrix per line / cores
        Cc = A.data[:, ao[:, None], ai] + B.data[:, bo[:, None], bi]
        Cc[:, diag, diag] += G
        with threadpool_limits(limits=1, user_api="blas"):
            t_svd = min(run_once(lambda: np.linalg.svd(Cc, compute_uv=True))[0] for _ in range(min(3, self.repeat)))
        del Cc
        attach_limit(res, {"svd_stack_seconds": t_svd, "lines": nf, "cores": self.cores(),
                           "seconds_per_line": t_svd / nf, "cc_from": f"this dataset's Cc + Gamma"})
        return res

    # ---------------------------------------------------------------- case 10
    def case10(self) -> CaseResult:
        """XL: B on disk (HDF5, complex64), coupled chunk by chunk."""
        from fbsfast.datasets import road_noise
        from fbsfast.io import open_hdf5

        size = "M" if self.quick else "XL"
        work = HERE / "out"
        work.mkdir(exist_ok=True)
        t0 = time.perf_counter()
        with PeakMemory() as gen_mem:
            ds = road_noise(size, seed=0, threads=self.threads, path=work if size == "XL" else None)
        t_gen = time.perf_counter() - t0
        lazy = not isinstance(ds.B, fbsfast.FRF)
        asm = ds.assembly()
        A, B = ds.A, ds.B
        nf, m = ds.freq.size, ds.interface_dofs
        outs = [f"A/{o}" for o in A.outputs] + [f"B/{o}" for o in B.outputs]
        ins = ["A/ti_l:INP:+Z", "A/ti_l:INP:+RX"]
        target = work / f"road_noise_{size}_coupled.h5"
        chunk = 256
        th = self.threads

        def stream():
            return asm.couple_to_hdf5(target, outs, ins, chunk_lines=chunk, overwrite=True, threads=th)

        cs = [Contender("fbsfast Assembly.couple_to_hdf5 svd", stream, "fbsfast",
                        f"B read from HDF5 {chunk} lines at a time, result written to HDF5 (complex128)",
                        max_repeat=2, to_lines=lambda path: np.zeros((1, 1, 1)))]
        check = ErrorCheck(cs[0].name)
        interleave("10", cs, min(self.repeat, 2), check)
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
        del ds, asm, coupled
        target.unlink(missing_ok=True)
        return res

    def cores(self) -> int:
        avail = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        return max(1, min(self.fbsfast_threads(), avail))

    def fbsfast_threads(self) -> int:
        if self.threads:
            return self.threads
        env = os.environ.get("FBSFAST_NUM_THREADS", "").strip()
        if env.isdigit() and int(env) > 0:
            return int(env)
        try:
            return int(fbsfast._core.available_threads())
        except AttributeError:
            return len(os.sched_getaffinity(0))


def attach_limit(res: CaseResult, limit: dict[str, Any]) -> None:
    """The case-4 floor scaled to this case's lines, shown beside the case."""
    t = limit["seconds_per_line"] * res.nf / limit["cores"]
    fb = res.get(res.fbsfast_ref).measured.best
    res.limit = {**limit, "floor_seconds": t, "lines_per_s": res.nf / t, "fbsfast_over_floor": fb / t}
    res.notes.append(f"limit row: {limit['seconds_per_line'] * 1e6:.1f} us per line (LAPACK SVD of Cc, "
                     f"{limit['cc_from']}) x {res.nf} lines / {limit['cores']} cores; "
                     f"{res.fbsfast_ref} takes {fb / t:.2f}x the floor.")


# ======================================================================================
# Machine, reporting, files
# ======================================================================================

def machine_info(bench: Bench) -> dict[str, Any]:
    info: dict[str, Any] = {}
    model, cores = None, set()
    try:
        phys = None
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, val = line.partition(":")
                key, val = key.strip(), val.strip()
                if key == "model name" and model is None:
                    model = val
                elif key == "physical id":
                    phys = val
                elif key == "core id":
                    cores.add((phys, val))
    except OSError:
        pass
    info["cpu_model"] = model or platform.processor() or "unknown"
    info["logical_cpus"] = os.cpu_count()
    info["usable_cpus"] = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    info["physical_cores"] = len(cores) or None
    try:
        with open("/proc/meminfo") as f:
            info["mem_total_gb"] = round(int(f.readline().split()[1]) / 1024 / 1024, 1)
        with open("/proc/loadavg") as f:
            info["loadavg_at_start"] = f.read().split()[:3]
    except OSError:
        pass
    info["date"] = datetime.now().astimezone().isoformat(timespec="seconds")
    info["python"] = platform.python_version()
    info["platform"] = platform.platform()
    info["numpy"] = np.__version__
    info["fbsfast"] = fbsfast.__version__
    info["fbsfast_threads"] = bench.fbsfast_threads()
    info["blas"] = [
        {**{k: d.get(k) for k in ("user_api", "internal_api", "version", "num_threads", "architecture",
                                   "threading_layer")},
         "library": os.path.basename(d.get("filepath", ""))}
        for d in threadpool_info()
    ]
    removed = os.environ.get(_REEXEC_MARKER)
    info["openblas_env_removed"] = json.loads(removed) if removed else {}
    still = {k: os.environ[k] for k in _OPENBLAS_OVERRIDES if k in os.environ}
    if still:
        info["openblas_env_still_set"] = still
    info["memory_method"] = PeakMemory.method
    try:
        root = HERE.parent
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        info["git_commit"] = commit + ("+dirty" if dirty else "") if commit else None
    except (OSError, subprocess.SubprocessError):
        info["git_commit"] = None
    return info


def _fmt_t(t: float) -> str:
    return f"{t:.4f}" if t < 10 else f"{t:.2f}"


def _fmt_rate(r: float) -> str:
    return f"{r:,.0f}"


def table_rows(case: dict[str, Any]) -> list[list[str]]:
    """contender | time (s) | lines/s | t / t_fbsfast | peak extra MB | max rel err | runs, from a case's JSON."""
    fb = next(c for c in case["contenders"] if c["name"] == case["ratios_against"])["best_s"]
    rows = []
    for c in case["contenders"]:
        b = c["best_s"]
        err = "reference" if c["is_reference"] else (f"{c['max_rel_err']:.1e}" if c["max_rel_err"] is not None else "—")
        rows.append([c["name"], _fmt_t(b), _fmt_rate(c["lines_per_s"]), f"{b / fb:.2f}", f"{c['peak_extra_mb']:.1f}",
                     err, str(c["runs"])])
    lim = case.get("limit")
    if lim is not None and "lines_per_s" in lim:
        t = lim["floor_seconds"]
        rows.append(["limit (LAPACK SVD of Cc x lines / cores)", _fmt_t(t), _fmt_rate(lim["lines_per_s"]),
                     f"{t / fb:.2f}", "—", "—", "—"])
    return rows


HEADER = ["contender", "time (s)", "lines/s", "t / t_fbsfast", "peak extra MB", "max rel err", "runs"]


def print_case(res: CaseResult, quick: bool) -> None:
    print()
    print(f"== Case {res.case}: {res.title} ==")
    print(f"   output {res.output_bytes / MB:.1f} MB; ratios against {res.fbsfast_ref} "
          f"(t / t_fbsfast > 1: fbsfast is that many times faster); errors against {res.reference}")
    rows = table_rows(case_json(res))
    widths = [max(len(HEADER[i]), *(len(r[i]) for r in rows)) for i in range(len(HEADER))]
    line = "  ".join(h.ljust(widths[0]) if i == 0 else h.rjust(widths[i]) for i, h in enumerate(HEADER))
    print("   " + line)
    print("   " + "-" * len(line))
    for r in rows:
        print("   " + "  ".join(v.ljust(widths[0]) if i == 0 else v.rjust(widths[i]) for i, v in enumerate(r)))
    for c in res.contenders:
        if c.note:
            print(f"   * {c.name}: {c.note}")
    for c in res.contenders:
        if c.spread is not None and c.spread > NOISY_SPREAD:
            print(f"   ! noisy: {c.name}: second-best run {c.spread:.2f}x the best (times "
                  f"{', '.join(f'{t:.3f}' for t in c.measured.times)} s)")
    for t in res.targets:
        tag = "MET   " if t.met else "MISSED"
        print(f"   [{tag}] {t.describe()}" + ("  (quick mode: not representative)" if quick else ""))
    for n in res.notes:
        print(f"   note: {n}")


def case_json(res: CaseResult) -> dict[str, Any]:
    fb = res.get(res.fbsfast_ref).measured.best
    return {
        "title": res.title,
        "params": res.params,
        "output_bytes": res.output_bytes,
        "reference": res.reference,
        "ratios_against": res.fbsfast_ref,
        "contenders": [
            {"name": c.name, "kind": c.kind, "is_reference": c.name == res.reference, "note": c.note, "runs": c.runs,
             "times_s": c.measured.times, "best_s": c.measured.best, "lines_per_s": res.nf / c.measured.best,
             "t_over_fbsfast": c.measured.best / fb, "peak_extra_mb": c.measured.peak_mb,
             "max_rel_err": c.error, "spread": c.spread}
            for c in res.contenders
        ],
        "limit": res.limit,
        "targets": [{"text": t.text, "value": t.value, "threshold": t.threshold, "unit": t.unit, "met": t.met}
                    for t in res.targets],
        "notes": res.notes,
    }


def atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)        # mkstemp makes 0600; give the usual mode
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def load_results(path: Path) -> dict[str, Any]:
    """The previous results file (empty if missing or of another schema)."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if doc.get("schema") == 1:  # one run for every case: give each case that run's details
        info, settings = doc.get("machine", {}), doc.get("settings", {})
        run = {k: info.get(k) for k in ("date", "git_commit", "loadavg_at_start", "fbsfast", "fbsfast_threads")}
        run.update(repeat=settings.get("repeat"), quick=settings.get("quick"))
        doc = {**doc, "schema": 2, "cases": {k: {**c, "run": run} for k, c in doc.get("cases", {}).items()}}
    return doc if doc.get("schema") == 2 else {}


def results_json(info: dict[str, Any], settings: dict[str, Any], results: list[CaseResult],
                 previous: dict[str, Any], scaling: dict[str, Any] | None = None) -> str:
    """This run's cases merged into the previous file's: each case keeps the
    date, commit, load and settings of the run that measured it."""
    cases = dict(previous.get("cases", {}))
    run = {k: info.get(k) for k in ("date", "git_commit", "loadavg_at_start", "fbsfast", "fbsfast_threads")}
    run.update(repeat=settings["repeat"], quick=settings["quick"])
    for r in results:
        cases[r.case] = {**case_json(r), "run": run}
    doc = {"schema": 2, "machine": info, "settings": settings,
           "cases": {k: cases[k] for k in sorted(cases, key=int)}}
    if scaling is not None:
        doc["scaling"] = {**scaling, "run": run}
    elif "scaling" in previous:
        doc["scaling"] = previous["scaling"]
    return json.dumps(doc, indent=2, ensure_ascii=False) + "\n"


def markdown_block(doc: dict[str, Any]) -> str:
    """The markdown tables of every case in a results document."""
    info = doc["machine"]
    blas = next((b for b in info["blas"] if b.get("user_api") == "blas"), {})
    out = [
        f"_Generated by `benches/run.py` from `benches/results.json`: {info['cpu_model']}, "
        f"{info['usable_cpus']} usable CPUs, {info.get('mem_total_gb')} GB, numpy {info['numpy']} "
        f"({blas.get('internal_api')} {blas.get('version')}, {blas.get('architecture')}, "
        f"{blas.get('num_threads')} threads), fbsfast {info['fbsfast']}. Best of the interleaved runs "
        f"(column `runs`); peak extra memory by {info['memory_method']}._",
        "",
    ]
    scaling_done = "scaling" not in doc
    for key, case in doc["cases"].items():
        if not scaling_done and int(key) > 9:        # case 9 (scaling) in its place
            out += scaling_mod.markdown(doc["scaling"], f"benches/{SCALING_PNG}")
            scaling_done = True
        run = case.get("run", {})
        out += [f"### Case {key}: {case['title']}", ""]
        if run.get("quick"):
            out += ["**Quick mode (nf / 16): smoke test, figures not representative.**", ""]
        load = " ".join(run.get("loadavg_at_start") or [])
        out += [f"Measured {run.get('date')} at commit `{run.get('git_commit')}` with {run.get('fbsfast_threads')} "
                f"fbsfast threads (load average at start {load}). Output {case['output_bytes'] / MB:.1f} MB. "
                f"`t / t_fbsfast` is against {case['ratios_against']}; errors (max over lines of the relative "
                f"Frobenius error) against {case['reference']}.", "",
                "| " + " | ".join(HEADER) + " |",
                "|" + "|".join(["---"] + ["---:"] * (len(HEADER) - 1)) + "|"]
        out += ["| " + " | ".join(r) + " |" for r in table_rows(case)]
        out.append("")
        for c in case["contenders"]:
            if c["note"]:
                out.append(f"- {c['name']}: {c['note']}")
        for c in case["contenders"]:
            if c["spread"] is not None and c["spread"] > NOISY_SPREAD:
                out.append(f"- noisy: {c['name']}: second-best run {c['spread']:.2f}x the best")
        for t in case["targets"]:
            desc = (f"{t['text']}: {t['value']:.2f}x (target >= {t['threshold']:g}x)" if t["unit"] == "x" else
                    f"{t['text']}: {t['value']:.1f} s (target <= {t['threshold']:g} s)" if t["unit"] == "s" else
                    f"{t['text']}: {t['value']:.1f} MB (target <= {t['threshold']:.1f} MB)")
            out.append(f"- {'**met**' if t['met'] else '**MISSED**'}: {desc}")
        for n in case["notes"]:
            out.append(f"- {n}")
        out.append("")
    if not scaling_done:
        out += scaling_mod.markdown(doc["scaling"], f"benches/{SCALING_PNG}")
    return "\n".join(out).rstrip() + "\n"


def update_markdown(path: Path, block: str) -> None:
    """Replace the text between the bench markers (create the file if missing)."""
    fresh = f"{MD_BEGIN}\n{block}{MD_END}\n"
    if not path.exists():
        atomic_write(path, fresh)
        return
    text = path.read_text(encoding="utf-8")
    i, j = text.find(MD_BEGIN), text.find(MD_END)
    if i < 0 or j < 0 or j < i:
        print(f"[bench] {path}: no {MD_BEGIN} ... {MD_END} markers, appending them at the end")
        sep = "" if text.endswith("\n") or not text else "\n"
        atomic_write(path, text + sep + ("\n" if text else "") + fresh)
        return
    atomic_write(path, text[:i + len(MD_BEGIN)] + "\n" + block + text[j:])


# ======================================================================================
# Main
# ======================================================================================

def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true",
                   help=f"smoke test: nf / {QUICK_DIVISOR}, 2 runs, results-quick.json")
    p.add_argument("--cases", default=",".join(str(c) for c in CASES if c != 4),
                   help=f"comma-separated cases among 1-{max(CASES)} (default all; "
                   "4, the SVD floor, is added whenever 2 or 3 runs)")
    p.add_argument("--render", action="store_true",
                   help="only re-render --markdown from the results file, run nothing")
    p.add_argument("--repeat", type=int, default=None, help="runs per contender (default 5, 2 with --quick)")
    p.add_argument("--threads", type=int, default=None, help="threads for fbsfast (default: all cores)")
    p.add_argument("--markdown", type=Path, default=None,
                   help=f"regenerate the tables between {MD_BEGIN} and {MD_END} in this markdown file")
    a = p.parse_args(argv)
    try:
        a.case_list = sorted({int(x) for x in a.cases.split(",") if x.strip()})
    except ValueError:
        p.error(f"--cases must be comma-separated integers, got {a.cases!r}")
    if not a.case_list or any(c not in CASES for c in a.case_list):
        p.error(f"--cases must be among {min(CASES)}-{max(CASES)}, got {a.cases!r}")
    if 2 in a.case_list or 3 in a.case_list:
        a.case_list = sorted(set(a.case_list) | {4})
    if a.repeat is None:
        a.repeat = 2 if a.quick else 5
    if a.repeat < 1:
        p.error("--repeat must be >= 1")
    if a.threads is not None and a.threads < 1:
        p.error("--threads must be >= 1")
    return a


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.render:
        path = HERE / ("results-quick.json" if args.quick else "results.json")
        doc = load_results(path)
        if not doc or args.markdown is None:
            print(f"[bench] --render needs --markdown and a schema-2 {path}", file=sys.stderr)
            return 2
        update_markdown(args.markdown, markdown_block(doc))
        if "scaling" in doc and not doc["scaling"].get("quick"):
            scaling_mod.plot(doc["scaling"], HERE / SCALING_PNG)
        print(f"[bench] tables of {path} rendered in {args.markdown}")
        return 0
    bench = Bench(args.quick, args.repeat, args.threads)
    method = select_memory_method()
    info = machine_info(bench)
    settings = {"quick": args.quick, "nf_divisor": bench.div, "repeat": args.repeat, "threads": args.threads,
                "cases": args.case_list, "sizes": SIZES}
    out_path = HERE / ("results-quick.json" if args.quick else "results.json")
    previous = load_results(out_path)
    blas = ", ".join(f"{b['internal_api']} {b['version']} ({b['architecture']}, {b['num_threads']} threads)"
                     for b in info["blas"] if b.get("user_api") == "blas")
    print(f"[bench] {info['date']}  {info['cpu_model']}  {info['usable_cpus']} CPUs "
          f"({info['physical_cores']} physical cores)  load {' '.join(info.get('loadavg_at_start', []))}")
    print(f"[bench] numpy {info['numpy']} BLAS: {blas or 'none found'}; fbsfast {info['fbsfast']} "
          f"({info['fbsfast_threads']} threads); memory: {method}")
    load = float(info.get("loadavg_at_start", ["0"])[0])
    if load > 0.25 * (info["usable_cpus"] or 1):
        print(f"[bench] warning: load average {load:.2f} at start; other work skews the timings")
    if info["openblas_env_removed"]:
        print(f"[bench] removed from the environment: {info['openblas_env_removed']}")
    print(f"[bench] cases {args.case_list}, repeat {args.repeat}{', QUICK MODE (nf / 16)' if args.quick else ''}",
          flush=True)

    results: list[CaseResult] = []
    scaling: dict[str, Any] | None = None
    run = {1: bench.case1, 2: bench.case2, 3: bench.case3, 4: bench.case4, 5: bench.case5, 6: bench.case6,
           7: bench.case7, 8: bench.case8, 10: bench.case10, 11: bench.case11, 12: bench.case12}
    for case in args.case_list:
        t0 = time.perf_counter()
        if case == 9:
            scaling = scaling_mod.run(run_once, min(args.repeat, 3), args.threads, args.quick, release_memory,
                                      log=lambda s: print(s, flush=True))
            if not args.quick:
                scaling_mod.plot(scaling, HERE / SCALING_PNG)
                print(f"  [case 9] curves in {HERE / SCALING_PNG}")
            print(f"  [case 9] done in {time.perf_counter() - t0:.1f} s", flush=True)
            atomic_write(out_path, results_json(info, settings, results, previous, scaling))
            continue
        res = run[case]()
        release_memory()
        results.append(res)
        print(f"  [case {case}] done in {time.perf_counter() - t0:.1f} s (RSS now "
              f"{_status_kb('VmRSS') / 1024:.0f} MB, peak so far {_status_kb('VmPeak') / 1024:.0f} MB virtual)",
              flush=True)
        if res.case == "4":
            for r in results:
                if r.case in ("2", "3"):
                    attach_limit(r, res.limit)
        atomic_write(out_path, results_json(info, settings, results, previous, scaling))

    for res in sorted(results, key=lambda r: r.case):
        print_case(res, args.quick)
    try:
        with open("/proc/loadavg") as f:
            info["loadavg_at_end"] = f.read().split()[:3]
    except OSError:
        pass
    text = results_json(info, settings, results, previous, scaling)
    atomic_write(out_path, text)
    print(f"\n[bench] results written to {out_path}")
    if args.markdown is not None:
        update_markdown(args.markdown, markdown_block(json.loads(text)))
        print(f"[bench] tables regenerated in {args.markdown}")
    missed = [t for r in results for t in r.targets if not t.met]
    print(f"[bench] targets: {sum(len(r.targets) for r in results) - len(missed)} met, {len(missed)} missed"
          + (" (quick mode: not representative)" if args.quick else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
