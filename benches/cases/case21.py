"""Case 21: time-domain path synthesis (issue 34): 48 paths x 2 targets,
60 s at 48 kHz, from 4,096-line FRFs (4097 lines on ``rfftfreq(8192,
1/48000)``): the time signal of every path and of the total at both targets.

Contenders, interleaved:

* numpy/scipy — the expression pyFBS's ``auralization`` and users write:
  per path ``h = np.fft.irfft(H[:, t, j], 8192)``, ``scipy.signal.oaconvolve(
  f_j, h)[:n]`` into a preallocated ``(2, 48, n)`` array, the total
  ``paths.sum(axis=1)`` (the reference of the error column);
* ``fbsfast.auralisation.synthesize`` (``ImpulseOptions(method="none")``:
  the same impulse responses), all threads and one — overlap-add in Rust,
  each force's hop transformed once for both targets;
* the same, the plan built before the timing and writing into outputs
  allocated and touched before it (``Synthesiser.run(out=)``): the call
  without the page faults of a fresh 2.2 GB result, all threads and one;
* the FFT floor: the same plan's FFTs alone (one forward FFT per force and
  one inverse per path per hop, on zeros: ``Synthesiser.fft_floor``), all
  threads and one;
* float32: numpy/scipy on complex64 FRFs and float32 forces (numpy 2's
  ``irfft`` and ``scipy.signal.oaconvolve`` compute in float32, into a
  float32 result: numpy's best case), and fbsfast with
  ``SynthesisOptions(dtype=np.float32)`` (f32 FFTs, float32 outputs) fresh
  and with ``out=``, all threads and one, with its float32 FFT floor.

Targets (on the fresh-result rows, and again on the reused rows, for
float64 and again for float32 against the float32 numpy row and floor):
fbsfast >= 10x numpy on the machine's cores; one core faster than real
time by >= 50x (60 s of signal in <= 1.2 s); within 2x of the FFT floor;
peak memory <= the outputs + 64 MB. ``--quick``: 60 s / 16.
"""

from __future__ import annotations

import numpy as np
import scipy.signal as ss

import fbsfast
from fbsfast import auralisation as au
from harness import (
    MB,
    MEMORY_SLACK_MB,
    Bench,
    CaseResult,
    Contender,
    ErrorCheck,
    Target,
    Work,
    attach_roofline,
    attach_threads,
    interleave,
    release_memory,
)

FS = 48000.0
N_FFT = 8192                  # 4097 lines: the 4,096-line FRFs and their DC line
SECONDS = 60.0
FORCES, TARGETS = 48, 2
MODES = 12                    # modes per path of the generated FRFs
TARGET_NUMPY, TARGET_RT, TARGET_FLOOR = 10.0, 50.0, 2.0
NP = "numpy irfft + scipy oaconvolve per path"
FB, FB1 = "fbsfast synthesize", "fbsfast synthesize, threads=1"
FBR, FBR1 = "fbsfast synthesize, out= reused", "fbsfast synthesize, out= reused, threads=1"
FL, FL1 = "FFT floor (the plan's FFTs alone)", "FFT floor, threads=1"
NP32 = "numpy/scipy in float32 (complex64 irfft, float32 oaconvolve)"
FB32, FB32_1 = "fbsfast synthesize float32", "fbsfast synthesize float32, threads=1"
FBR32, FBR32_1 = "fbsfast float32, out= reused", "fbsfast float32, out= reused, threads=1"
FL32, FL32_1 = "FFT floor float32", "FFT floor float32, threads=1"
FORCE_LABELS = [f"b{j // 3}:{('+X', '+Y', '+Z')[j % 3]}" for j in range(FORCES)]
TARGET_LABELS = ["mic:driver:S", "mic:rear:S"]


def _frf(seed: int = 21) -> fbsfast.FRF:
    """Vibro-acoustic FRFs p/F: a sum of damped modes per path (8–4000 Hz), band-limited below fs/2."""
    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(N_FFT, 1 / FS)
    w = 2 * np.pi * f
    H = np.zeros((f.size, TARGETS, FORCES), complex)
    for t in range(TARGETS):
        for j in range(FORCES):
            fn = np.exp(rng.uniform(np.log(8.0), np.log(4000.0), MODES))
            zeta = rng.uniform(0.01, 0.05, MODES)
            amp = rng.standard_normal(MODES)
            wn = 2 * np.pi * fn
            H[:, t, j] = (amp[None, :] * (1j * w)[:, None] / (wn**2 - w[:, None] ** 2
                                                                + 2j * zeta * wn * w[:, None])).sum(axis=1)
    H[-1] = H[-1].real
    return fbsfast.FRF(f, H, TARGET_LABELS, FORCE_LABELS, "mobility")


def _numpy(H: np.ndarray, x: np.ndarray):
    """The numpy expression in the precision of ``H`` and ``x`` (complex64 and float32: float32 throughout)."""
    def run():
        n = x.shape[1]
        paths = np.empty((TARGETS, FORCES, n), x.dtype)
        for t in range(TARGETS):
            for j in range(FORCES):
                h = np.fft.irfft(H[:, t, j], N_FFT)
                paths[t, j] = ss.oaconvolve(x[j], h)[:n]
        return paths, paths.sum(axis=1)
    return run


def _paths(result) -> np.ndarray:
    p = result[0] if isinstance(result, tuple) else result.paths
    return p.reshape(TARGETS * FORCES, -1)


class _Check(ErrorCheck):
    """The paths against numpy's; the fbsfast rows' totals against the sum of their paths."""

    def __init__(self, reference: str):
        super().__init__(reference)
        self.sum_err: dict[str, float] = {}

    def __call__(self, c: Contender, result) -> None:
        if result is None:  # the floor rows compute nothing
            self.errors[c.name] = None
            return
        super().__call__(c, result)
        if not isinstance(result, tuple):
            d = np.abs(result.total - result.paths.sum(axis=1)).max()
            self.sum_err[c.name] = float(d / np.abs(result.total).max())


def run(bench: Bench) -> CaseResult:
    seconds = SECONDS / bench.div
    n = int(round(seconds * FS))
    frf = _frf()
    x = np.random.default_rng(7).standard_normal((FORCES, n))
    td = fbsfast.TimeData(x, FORCE_LABELS, FS, quantities="force")
    none = au.ImpulseOptions(method="none")
    th = bench.threads
    opts, opts1 = au.SynthesisOptions(threads=th), au.SynthesisOptions(threads=1)
    plan = au.Synthesiser(frf, FORCE_LABELS, FS, impulse=none, options=opts)
    plan1 = au.Synthesiser(frf, FORCE_LABELS, FS, impulse=none, options=opts1)
    out = (np.ones((TARGETS, FORCES, n)), np.ones((TARGETS, n)))   # touched: its pages are in memory
    f32 = np.float32
    o32, o32_1 = au.SynthesisOptions(threads=th, dtype=f32), au.SynthesisOptions(threads=1, dtype=f32)
    p32 = au.Synthesiser(frf, FORCE_LABELS, FS, impulse=none, options=o32)
    p32_1 = au.Synthesiser(frf, FORCE_LABELS, FS, impulse=none, options=o32_1)
    out32 = (np.ones((TARGETS, FORCES, n), f32), np.ones((TARGETS, n), f32))
    cs = [
        Contender(NP, _numpy(frf.data, x), "numpy",
                  "np.fft.irfft(H, 8192) and scipy.signal.oaconvolve(f, h)[:n] per path (96), total = sum",
                  to_lines=_paths),
        Contender(FB, lambda: au.synthesize(td, frf, impulse=none, options=opts), "fbsfast",
                  f"overlap-add in Rust, FFT length {plan.fft_len}, the impulse responses designed in the call",
                  to_lines=_paths),
        Contender(FB1, lambda: au.synthesize(td, frf, impulse=none, options=opts1), "fbsfast", "one core",
                  to_lines=_paths),
        Contender(FBR, lambda: plan.run(td, out=out), "fbsfast",
                  "the same plan built before the timing, writing into outputs allocated and touched before the "
                  "timing (out=): the call without a fresh 2.2 GB result (its page faults)", to_lines=_paths),
        Contender(FBR1, lambda: plan1.run(td, out=out), "fbsfast", "one core", to_lines=_paths),
        Contender(FL, lambda: plan.fft_floor(n), "fbsfast",
                  f"{FORCES} forward + {FORCES * TARGETS} inverse real FFTs of {plan.fft_len} per hop of "
                  f"{plan.fft_len - N_FFT + 1} samples, nothing else"),
        Contender(FL1, lambda: plan1.fft_floor(n), "fbsfast", "one core"),
        Contender(NP32, _numpy(frf.data.astype(np.complex64), x.astype(f32)), "numpy",
                  "the same expression on complex64 FRFs and float32 forces: float32 FFTs, a float32 result",
                  to_lines=_paths),
        Contender(FB32, lambda: au.synthesize(td, frf, impulse=none, options=o32), "fbsfast",
                  "SynthesisOptions(dtype=np.float32): f32 FFTs and products, float32 outputs", to_lines=_paths),
        Contender(FB32_1, lambda: au.synthesize(td, frf, impulse=none, options=o32_1), "fbsfast", "one core",
                  to_lines=_paths),
        Contender(FBR32, lambda: p32.run(td, out=out32), "fbsfast", "float32 into outputs touched before",
                  to_lines=_paths),
        Contender(FBR32_1, lambda: p32_1.run(td, out=out32), "fbsfast", "one core", to_lines=_paths),
        Contender(FL32, lambda: p32.fft_floor(n), "fbsfast", "the float32 plan's FFTs alone"),
        Contender(FL32_1, lambda: p32_1.fft_floor(n), "fbsfast", "one core"),
    ]
    check = _Check(NP)
    interleave("21", cs, bench.repeat, check)
    out_bytes = TARGETS * (FORCES + 1) * n * 8
    res = CaseResult("21", f"time-domain path synthesis: {FORCES} paths x {TARGETS} targets, {seconds:g} s at "
                     f"{FS / 1000:g} kHz from {N_FFT // 2}-line FRFs (the total and every path)", n,
                     {"forces": FORCES, "targets": TARGETS, "seconds": seconds, "fs": FS, "n_fft": N_FFT,
                      "fft_len": plan.fft_len}, out_bytes, cs, NP, FB)
    best = {c.name: c.measured.best for c in cs}
    cores = bench.cores()
    res.targets.append(Target(f"{FB} vs {NP} ({cores} cores)", best[NP] / best[FB], TARGET_NUMPY, "x"))
    res.targets.append(Target(f"{FB1}: seconds of signal per second (real-time factor, one core)",
                              seconds / best[FB1], TARGET_RT, "x"))
    res.targets.append(Target(f"{FBR1}: real-time factor, one core, no fresh result", seconds / best[FBR1],
                              TARGET_RT, "x"))
    res.targets.append(Target(f"{FB} over the FFT floor", best[FB] / best[FL], TARGET_FLOOR, "x_max"))
    res.targets.append(Target(f"{FBR} over the FFT floor (no fresh result)", best[FBR] / best[FL], TARGET_FLOOR,
                              "x_max"))
    res.targets.append(Target(f"{FBR} vs {NP} ({cores} cores; numpy with its fresh result)", best[NP] / best[FBR],
                              TARGET_NUMPY, "x"))
    out_mb = out_bytes / MB
    res.targets.append(Target(f"peak memory of {FB} (output {out_mb:.0f} MB + {MEMORY_SLACK_MB:g} MB)",
                              res.get(FB).measured.peak_mb, out_mb + MEMORY_SLACK_MB, "MB"))
    # float32: the same targets against numpy's float32 row and the float32 floor
    res.targets.append(Target(f"{FB32} vs {NP32} ({cores} cores)", best[NP32] / best[FB32], TARGET_NUMPY, "x"))
    res.targets.append(Target(f"{FB32} vs {NP} ({cores} cores; numpy in float64)", best[NP] / best[FB32],
                              TARGET_NUMPY, "x"))
    res.targets.append(Target(f"{FB32_1}: real-time factor, one core", seconds / best[FB32_1], TARGET_RT, "x"))
    res.targets.append(Target(f"{FBR32_1}: real-time factor, one core, no fresh result", seconds / best[FBR32_1],
                              TARGET_RT, "x"))
    res.targets.append(Target(f"{FB32} over the float32 FFT floor", best[FB32] / best[FL32], TARGET_FLOOR,
                              "x_max"))
    res.targets.append(Target(f"{FBR32} over the float32 FFT floor (no fresh result)", best[FBR32] / best[FL32],
                              TARGET_FLOOR, "x_max"))
    res.targets.append(Target(f"peak memory of {FB32} (output {out_mb / 2:.0f} MB + {MEMORY_SLACK_MB:g} MB)",
                              res.get(FB32).measured.peak_mb, out_mb / 2 + MEMORY_SLACK_MB, "MB"))
    fresh = best[FB] - best[FBR]
    res.notes.append(f"the fresh {out_bytes / 1e9:.1f} GB result costs {fresh:.2f} s of {FB}'s {best[FB]:.2f} s "
                     f"({fresh / (out_bytes / 1e9):.2f} s per GB): its first touch (page faults; numpy asks for "
                     "transparent huge pages, defrag=madvise compacts on fault on this VM); numpy's row pays the "
                     "same for its result.")
    res.notes.append(f"real-time factors: {FB} {seconds / best[FB]:.0f}x, {FB1} {seconds / best[FB1]:.0f}x, "
                     f"{FBR} {seconds / best[FBR]:.0f}x, {FBR1} {seconds / best[FBR1]:.0f}x, "
                     f"{NP} {seconds / best[NP]:.1f}x; over the FFT floor: all threads {best[FB] / best[FL]:.2f}x, "
                     f"one thread {best[FB1] / best[FL1]:.2f}x; one core against numpy (single-threaded "
                     f"pocketfft): {best[NP] / best[FB1]:.1f}x.")
    res.notes.append(f"float32: real-time factors {FB32} {seconds / best[FB32]:.0f}x, {FB32_1} "
                     f"{seconds / best[FB32_1]:.0f}x, {FBR32_1} {seconds / best[FBR32_1]:.0f}x, {NP32} "
                     f"{seconds / best[NP32]:.1f}x; over the float32 floor: one thread "
                     f"{best[FB32_1] / best[FL32_1]:.2f}x; the float32 rows' error against the float64 numpy "
                     "paths is float32's rounding (the "
                     f"bound fbsfast.auralisation.FLOAT32_RTOL = {au.FLOAT32_RTOL:g} of a path's peak).")
    res.notes.append("the totals are the sums of their paths: " + "; ".join(
        f"{k} max |total - sum| / max |total| = {v:.1e}" for k, v in check.sum_err.items()))
    hops = -(-n // (plan.fft_len - N_FFT + 1))
    fft_flops = hops * (FORCES + FORCES * TARGETS) * 2.5 * plan.fft_len * np.log2(plan.fft_len)
    attach_roofline(res, bench, Work(8.0 * n * FORCES + out_bytes, fft_flops,
                                     "read the forces, write the paths and totals; the plan's real FFTs at "
                                     "2.5 N log2 N flops each (the compute term is against zgemm's rate, so it "
                                     "understates an FFT's cost: the FFT floor row is the measured one)"))
    attach_threads(res, FB, FB1, bench)
    release_memory()
    return res
