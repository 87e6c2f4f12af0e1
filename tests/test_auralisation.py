"""Time-domain synthesis and listening (issue 34, points 1 and 2).

- deterministic path signals equal an independent ``numpy.fft.irfft`` +
  ``scipy.signal.oaconvolve`` per path to 1e-12, the total is the sum of its
  paths, a streamed (file-backed, chunked) record gives the same signals;
- the FRF grid: refused with the reason when it does not fit the forces'
  fs, interpolated when asked; the impulse response's error is reported;
- random signals from a CSD come back through ``fbsfast.measure.spectra``
  within the estimator's own variance; a CSD that is not positive
  semi-definite is refused naming the line;
- levels: A-weighting and third-octave mid-band frequencies equal the IEC
  tables, a 1 kHz sine of 1 Pa RMS reads 94.0 dB, band levels from a
  spectrum and from the time signal agree, loudness equals mosqito's;
- WAV: the scaling in the file's metadata, clipping refused / scaled /
  clipped as asked, the paths' files on one scale.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.signal as ss

import fbsfast
from fbsfast import auralisation as au
from fbsfast import io
from fbsfast.measure import WelchOptions, spectra

FS = 1000.0
NFFT = 256
FORCES = ["f1:+X", "f2:+Y", "f3:+Z"]
TARGETS = ["mic:S", "seat:+Z"]


def _sdof(f: np.ndarray, fn: float, zeta: float) -> np.ndarray:
    w, wn = 2 * np.pi * f, 2 * np.pi * fn
    return 1.0 / (wn**2 - w**2 + 2j * zeta * wn * w)


def _frf(f: np.ndarray, zeta: float = 0.05, delay: float = 0.0) -> fbsfast.FRF:
    H = np.empty((f.size, len(TARGETS), len(FORCES)), complex)
    for t in range(len(TARGETS)):
        for q in range(len(FORCES)):
            H[:, t, q] = (1 + 0.3 * t - 0.2 * q) * _sdof(f, 60 + 35 * t + 25 * q, zeta) * np.exp(
                -2j * np.pi * f * delay)
    return fbsfast.FRF(f, H, TARGETS, FORCES)


def _forces(n: int, seed: int = 1) -> fbsfast.TimeData:
    x = np.random.default_rng(seed).standard_normal((len(FORCES), n))
    return fbsfast.TimeData(x, FORCES, FS, quantities="force")


def _reference(h: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Each path by scipy's overlap-add, cut to the record's length: (targets, forces, n)."""
    n = x.shape[1]
    return np.array([[ss.oaconvolve(x[q], h[:, t, q])[:n] for q in range(h.shape[2])] for t in range(h.shape[1])])


# ----------------------------------------------------------------------------- deterministic synthesis


@pytest.mark.parametrize("method", ["none", "window"])
def test_paths_equal_numpy_irfft_and_scipy_oaconvolve(method):
    f = np.fft.rfftfreq(NFFT, 1 / FS)
    frf = _frf(f)
    td = _forces(5000)
    r = au.synthesize(td, frf, impulse=au.ImpulseOptions(method=method, taper=0.2),
                      options=au.SynthesisOptions(chunk_samples=1234, threads=2))
    # the impulse responses built independently: irfft, then the half-cosine taper of the docstring
    h = np.fft.irfft(frf.data, NFFT, axis=0)
    if method == "window":
        T = round(0.2 * NFFT)
        w = np.ones(NFFT)
        w[NFFT - T:] = 0.5 * (1 + np.cos(np.pi * (np.arange(T) + 1) / (T + 1)))
        h = h * w[:, None, None]
    np.testing.assert_allclose(r.impulse.h, h, rtol=0, atol=1e-15 * np.abs(h).max())
    ref = _reference(h, np.asarray(td.data))
    assert r.paths.shape == (2, 3, 5000) and r.total.shape == (2, 5000)
    assert np.abs(r.paths - ref).max() <= 1e-12 * np.abs(ref).max()
    # the total is the sum of its paths, to the rounding of that sum
    np.testing.assert_allclose(r.total, r.paths.sum(axis=1), rtol=0,
                               atol=4 * np.finfo(float).eps * np.abs(r.paths).sum(axis=1).max())
    assert r.targets == tuple(TARGETS) and r.inputs == tuple(FORCES)
    assert r.quantities == ("pressure", "displacement")


def test_fft_length_and_threads_do_not_change_the_signals():
    f = np.fft.rfftfreq(NFFT, 1 / FS)
    frf, td = _frf(f), _forces(3000)
    a = au.synthesize(td, frf, options=au.SynthesisOptions(threads=1))
    b = au.synthesize(td, frf, options=au.SynthesisOptions(fft_len=300, chunk_samples=77, threads=2))
    assert np.abs(a.paths - b.paths).max() <= 1e-13 * np.abs(a.paths).max()
    c = au.synthesize(td, frf, options=au.SynthesisOptions(threads=2))
    assert np.array_equal(a.paths, c.paths) and np.array_equal(a.total, c.total)
    # a result reused: written in place, the same signals
    out = (np.full((2, 3, 3000), np.nan), np.full((2, 3000), np.nan))
    d = au.Synthesiser(frf, FORCES, FS, options=au.SynthesisOptions(threads=1)).run(td, out=out)
    assert d.paths is out[0] and d.total is out[1]
    assert np.array_equal(d.paths, a.paths) and np.array_equal(d.total, a.total)
    with pytest.raises(ValueError, match=r"out: total must be a writable, C-contiguous float64 array of shape"):
        au.Synthesiser(frf, FORCES, FS).run(td, out=(out[0], out[1][:, :10]))


@pytest.mark.parametrize("fft_len", [None, 1 << 15])
def test_float32_synthesis_is_within_its_stated_bound_of_float64_and_of_numpy(fft_len):
    f = np.fft.rfftfreq(NFFT, 1 / FS)
    frf, td = _frf(f), _forces(40000)
    none = au.ImpulseOptions(method="none")
    a = au.synthesize(td, frf, impulse=none, options=au.SynthesisOptions(fft_len=fft_len))
    b = au.synthesize(td, frf, impulse=none, options=au.SynthesisOptions(
        fft_len=fft_len, chunk_samples=12345, threads=2, dtype=np.float32))
    assert b.paths.dtype == np.float32 and b.total.dtype == np.float32
    assert b.paths.shape == a.paths.shape and b.total.shape == a.total.shape
    # an independent float64 reference: numpy's irfft and scipy's overlap-add per path
    ref = _reference(np.fft.irfft(frf.data, NFFT, axis=0), np.asarray(td.data))
    peak = np.abs(ref).max(axis=2)
    for other in (a.paths, ref):
        err = np.abs(b.paths.astype(np.float64) - other).max(axis=2)
        assert (err <= au.FLOAT32_RTOL * peak).all(), (err / peak).max()
    # computed in single precision (not float64 rounded at the end): its error is float32's
    assert (np.abs(b.paths - a.paths).max(axis=2) > 1e-9 * peak).all()
    # the total is the float32 sum of its paths, to that sum's rounding
    s = b.paths.astype(np.float64).sum(axis=1)
    np.testing.assert_allclose(b.total, s, rtol=0, atol=4 * np.finfo(np.float32).eps * np.abs(b.paths).sum(axis=1).max())
    # the thread count does not change the float32 signals
    c = au.synthesize(td, frf, impulse=none, options=au.SynthesisOptions(
        fft_len=fft_len, chunk_samples=12345, threads=1, dtype="float32"))
    assert np.array_equal(b.paths, c.paths) and np.array_equal(b.total, c.total)


def test_float32_out_stream_and_bad_dtype():
    f = np.fft.rfftfreq(NFFT, 1 / FS)
    frf, td = _frf(f), _forces(3000)
    opts = au.SynthesisOptions(dtype=np.float32, chunk_samples=700)
    syn = au.Synthesiser(frf, FORCES, FS, options=opts)
    assert syn.dtype == np.float32
    fresh = syn.run(td)
    out = (np.full((2, 3, 3000), np.nan, np.float32), np.full((2, 3000), np.nan, np.float32))
    d = syn.run(td, out=out)
    assert d.paths is out[0] and d.total is out[1]
    assert np.array_equal(d.paths, fresh.paths) and np.array_equal(d.total, fresh.total)
    chunks = list(syn.stream(td))
    assert all(p.dtype == np.float32 and t.dtype == np.float32 for _, t, p in chunks)
    assert np.array_equal(np.concatenate([p for _, _, p in chunks], axis=2), fresh.paths)
    # a float64 out for a float32 synthesiser, and the reverse, are refused naming the dtype
    with pytest.raises(ValueError, match=r"out: paths must be a writable, C-contiguous float32 array"):
        syn.run(td, out=(np.zeros((2, 3, 3000)), out[1]))
    with pytest.raises(ValueError, match=r"out: paths must be a writable, C-contiguous float64 array"):
        au.Synthesiser(frf, FORCES, FS).run(td, out=out)
    for bad in (np.float16, np.int32, np.complex64, "double precision", object):
        with pytest.raises(ValueError, match=r"dtype must be np.float64 or np.float32"):
            au.SynthesisOptions(dtype=bad)
    assert au.SynthesisOptions().dtype == np.float64
    # the core refuses outputs of the other precision too
    conv = fbsfast._core.Convolver(np.ones((1, 4)), np.zeros(1, np.int64), np.zeros(1, np.int64), 1, 1, opts)
    assert conv.dtype == "float32"
    with pytest.raises(ValueError, match=r"paths must be a writable 2-D float32 array"):
        conv.process(np.ones((1, 10)), np.zeros((1, 10)))


def test_a_file_backed_record_streams_and_gives_the_same_signals(tmp_path):
    f = np.fft.rfftfreq(NFFT, 1 / FS)
    frf, td = _frf(f), _forces(20000)
    whole = au.synthesize(td, frf)
    p = tmp_path / "forces.h5"
    io.write_timedata_hdf5(p, td)
    with io.open_timedata_hdf5(p) as fb:
        assert fb.is_file_backed
        s = au.Synthesiser(frf, fb.channels, fb.fs, options=au.SynthesisOptions(chunk_samples=3001))
        got = list(s.stream(fb))
        streamed = s.run(fb)
    assert len(got) == 7 and got[0][0] == 0 and got[-1][0] == 18006
    tot = np.concatenate([g[1] for g in got], axis=1)
    paths = np.concatenate([g[2] for g in got], axis=2)
    for x in (tot, streamed.total):
        assert np.abs(x - whole.total).max() <= 1e-13 * np.abs(whole.total).max()
    assert np.abs(paths - whole.paths).max() <= 1e-13 * np.abs(whole.paths).max()


def test_a_record_whose_signals_exceed_memory_is_streamed_not_refused(monkeypatch):
    """The whole-record call refuses outputs larger than the memory left and says to stream; the stream
    of the same record runs (memory: one chunk)."""
    f = np.fft.rfftfreq(NFFT, 1 / FS)
    frf, td = _frf(f), _forces(1_100_000)   # outputs of 70 MB: above the size check_fits checks
    monkeypatch.setattr("fbsfast.data._arrays.available_memory", lambda: 1_000_000)
    with pytest.raises(ValueError, match=r"the path signals .* more than the memory available.*Synthesiser.stream"):
        au.synthesize(td, frf)
    s = au.Synthesiser(frf, FORCES, FS, options=au.SynthesisOptions(chunk_samples=65536))
    peak = 0.0
    for a, tot, paths in s.stream(td):
        peak = max(peak, np.abs(tot).max())
        assert tot.shape[1] <= 65536 and paths.shape[:2] == (2, 3)
    assert a + tot.shape[1] == 1_100_000 and peak > 0


def test_path_signals_as_timedata():
    f = np.fft.rfftfreq(NFFT, 1 / FS)
    r = au.synthesize(_forces(1000), _frf(f), targets=["seat:+Z"])
    tot = r.total_timedata()
    assert tot.channels == ("seat:+Z",) and tot.quantities == ("displacement",)
    p = r.path_timedata("seat:+Z")
    assert p.channels == tuple(FORCES)
    np.testing.assert_array_equal(np.asarray(p.data), r.paths[0])
    with pytest.raises(ValueError, match="target"):
        r.path_timedata(3)


def test_sampling_rate_off_the_frf_grid_is_refused_with_the_reason():
    f = np.fft.rfftfreq(NFFT, 1 / FS)
    frf = _frf(f)
    fast = fbsfast.TimeData(np.zeros((3, 100)), FORCES, 2 * FS, quantities="force")
    with pytest.raises(ValueError, match=r"end at 500 Hz but the forces' fs = 2000 Hz.*grid='interpolate'"):
        au.synthesize(fast, frf)
    odd = fbsfast.TimeData(np.zeros((3, 100)), FORCES, 1100.0, quantities="force")
    with pytest.raises(ValueError, match=r"spacing 3.90625 Hz does not divide fs"):
        au.synthesize(odd, frf)
    with pytest.raises(ValueError, match=r"starts at 3.90625 Hz"):
        au.synthesize(_forces(100), _frf(f[1:]))
    with pytest.raises(ValueError, match=r"force channels \['g:\+X'\] are not inputs"):
        au.synthesize(fbsfast.TimeData(np.zeros((1, 10)), ["g:+X"], FS, quantities="force"), frf)
    with pytest.raises(ValueError, match="sampled at 2000 Hz but the synthesiser was built for 1000 Hz"):
        au.Synthesiser(frf, FORCES, FS).run(fast)


def test_interpolated_grid_follows_the_exact_synthesis():
    """An FRF on a shifted, 4x finer grid without DC, interpolated onto rfftfreq(N, 1/fs): its signals follow
    the ones from the FRF on the exact grid to the interpolation's error."""
    f = np.fft.rfftfreq(NFFT, 1 / FS)
    exact = au.synthesize(_forces(4000), _frf(f, zeta=0.1))
    fine = np.arange(0.3, 520.0, FS / NFFT / 4)
    r = au.synthesize(_forces(4000), _frf(fine, zeta=0.1), impulse=au.ImpulseOptions(grid="interpolate"))
    assert r.impulse.interpolated and r.impulse.n_fft == 4 * NFFT
    err = np.abs(r.total - exact.total).max() / np.abs(exact.total).max()
    assert err < 0.02, err


def test_impulse_response_error_is_reported():
    f = np.fft.rfftfreq(NFFT, 1 / FS)
    H = _frf(f, zeta=0.005).data  # light damping: the response outlasts 64 samples
    ir = au.impulse_responses(f, H, FS, au.ImpulseOptions(length=64, taper=0.25))
    h_n = np.fft.irfft(H, NFFT, axis=0)
    w = np.ones(64)
    w[48:] = 0.5 * (1 + np.cos(np.pi * (np.arange(16) + 1) / 17))
    kept = h_n.copy()
    kept[:64] -= h_n[:64] * w[:, None, None]
    want = np.sum(kept**2, axis=0) / np.sum(h_n**2, axis=0)
    np.testing.assert_allclose(ir.tail_energy, want, rtol=1e-12)
    assert ir.tail_energy.min() > 0.1 and ir.spectral_error.min() > 0.1
    long = au.impulse_responses(f, _frf(f, zeta=0.2).data, FS)
    assert long.tail_energy.max() < 1e-3 * ir.tail_energy.min() and long.spectral_error.max() < 0.02
    assert "tail energy" in long.summary()


def test_minimum_phase_is_causal_and_keeps_the_magnitude():
    """A delayed (hence non-minimum-phase, here acausal-looking after wrapping) FRF: the minimum-phase
    response keeps |H| and moves the energy to the start; an SDOF receptance is minimum phase already."""
    f = np.fft.rfftfreq(NFFT, 1 / FS)
    # a discrete minimum-phase system (poles inside the unit circle, no zeros): its own impulse response
    z = np.exp(-2j * np.pi * f / FS)
    poles = 0.9 * np.exp(2j * np.pi * np.array([0.06, 0.13, 0.2]))
    sdof = np.stack([1 / ((1 - p * z) * (1 - np.conj(p) * z)) for p in poles], axis=1)[:, None, :] * [[1.0], [0.5]]
    mp = au.impulse_responses(f, sdof, FS, au.ImpulseOptions(method="minimum_phase", taper=0.0))
    h = np.fft.irfft(sdof, NFFT, axis=0)
    assert np.abs(mp.h - h).max() < 1e-6 * np.abs(h).max()  # the cepstrum folded onto N: ~ 0.9^(N/2) / (N/2)
    acausal = sdof * np.exp(2j * np.pi * f * 0.02)[:, None, None]  # 20 ms early: wraps to the period's end
    win = au.impulse_responses(f, acausal, FS)
    mpa = au.impulse_responses(f, acausal, FS, au.ImpulseOptions(method="minimum_phase"))
    assert win.acausal_energy.min() > 0.1  # the wrapped part is reported
    assert mpa.spectral_error.max() < 1e-6
    np.testing.assert_allclose(np.abs(np.fft.rfft(mpa.h, NFFT, axis=0)), np.abs(acausal), rtol=0,
                               atol=1e-6 * np.abs(acausal).max())


def test_bad_input_is_refused_clearly():
    f = np.fft.rfftfreq(NFFT, 1 / FS)
    frf = _frf(f)
    # a NaN sample: the core refuses it, naming the input and the sample (counted over the stream)
    s = au.Synthesiser(frf, FORCES, FS)
    x = np.random.default_rng(0).standard_normal((3, 2000))
    s._conv.process(x[:, :700], np.empty((6, 700)), np.empty((2, 700)))
    x[1, 1500] = np.nan
    with pytest.raises(fbsfast.NonFiniteError, match="input 1 is not finite at sample 2200"):
        s._conv.process(x, np.empty((6, 2000)), np.empty((2, 2000)))
    assert s._conv.samples_done == 0  # the stream starts again from rest
    with pytest.raises(ValueError, match=r"paths: has shape \(6, 10\), expected \(6, 2000\)"):
        s._conv.process(x, np.empty((6, 10)))
    with pytest.raises(ValueError, match="method must be one of"):
        au.ImpulseOptions(method="hilbert")
    with pytest.raises(ValueError, match="taper must be a fraction"):
        au.ImpulseOptions(taper=2)
    with pytest.raises(ValueError, match="fft_len must be None or an integer >= 2"):
        au.SynthesisOptions(fft_len=0)
    with pytest.raises(ValueError, match="fft_len"):
        au.synthesize(_forces(100), frf, options=au.SynthesisOptions(fft_len=100))
    with pytest.raises(ValueError, match="options must be an fbsfast.auralisation.SynthesisOptions"):
        fbsfast._core.Convolver(np.ones((1, 4)), np.zeros(1, np.int64), np.zeros(1, np.int64), 1, 1, object())
    # a unit trap: time data made without quantities reads as acceleration, not force (was synthesised)
    f_td = _forces(100)
    accel = fbsfast.TimeData(np.asarray(f_td.data), f_td.channels, f_td.fs)
    with pytest.raises(ValueError, match=f"channel '{re.escape(FORCES[0])}' holds acceleration, not force: the "
                                         "FRF is a receptance"):
        au.synthesize(accel, frf)
    # forces finite in float64 but beyond float32: said so, not 'not finite' alone
    big = fbsfast.TimeData(np.asarray(f_td.data) * 1e40, f_td.channels, f_td.fs, quantities="force")
    with pytest.raises(ValueError, match="beyond the range of float32; synthesise in float64"):
        au.synthesize(big, frf, options=au.SynthesisOptions(dtype=np.float32))
    assert np.isfinite(au.synthesize(big, frf).total).all()
    # a NaN in the FRF is named by line and entry (was 'filters of path 0 is not finite at sample 0')
    bad = frf.data.copy()
    bad[5, 1, 2] = np.nan
    with pytest.raises(ValueError, match=re.escape(f"the FRF of the synthesis is not finite at line 5 ({f[5]:g} Hz), "
                                                   f"output {frf.outputs[1]}, input {frf.inputs[2]}")):
        au.synthesize(f_td, fbsfast.FRF(f, bad, frf.outputs, frf.inputs, frf.quantity))


# ----------------------------------------------------------------------------- random signals from a CSD


def _csd(f: np.ndarray) -> np.ndarray:
    """A smooth 3 x 3 CSD: three broad resonances mixed, partially coherent."""
    A = np.stack([_sdof(f, 120, 0.3), _sdof(f, 260, 0.25), _sdof(f, 330, 0.3)], axis=1) * 1e5
    M = np.array([[1.0, 0.5, 0.0], [0.3j, 1.0, 0.4], [0.2, -0.6, 1.0]])
    G = A[:, None, :] * M[None, :, :]          # channels x sources per line
    return np.einsum("kis,kjs->kij", G, G.conj()) + 0.05 * np.eye(3)


def test_random_signals_reproduce_the_csd_within_the_estimators_variance():
    """E|Ĝ_il − S_il|² = S_ii S_ll / n_d (Bendat & Piersol 9.32, 9.52): the mean over lines of the
    normalised squared error is 1 within its sampling error (about ±0.06 per pair, ±0.03 pooled)."""
    fs, n = 1024.0, 1024
    f = np.fft.rfftfreq(n, 1 / fs)
    S = _csd(f)
    chans = ["a:+X", "b:+X", "c:+X"]
    td = au.random_signals(fbsfast.Operating.csd(f, S, chans, quantity="acceleration"), fs, 300 * n, seed=3)
    assert td.channels == tuple(chans) and td.quantities == ("acceleration",) * 3
    est = spectra(td, references=chans, responses=chans,
                  options=WelchOptions(nperseg=n, window="hann", full_csd=True, detrend=None))
    G = est.G_yy_full
    nd = est.effective_averages
    lines = slice(4, -4)                      # DC and Nyquist are 0 by construction, their neighbours half
    auto = np.real(np.einsum("kii->ki", S))[lines]
    ratios = []
    for i in range(3):
        for j in range(i, 3):
            r = np.abs(G[lines, i, j] - S[lines, i, j]) ** 2 / (auto[:, i] * auto[:, j] / nd)
            assert 0.75 < r.mean() < 1.25, (i, j, r.mean())
            ratios.append(r.mean())
    assert 0.88 < np.mean(ratios) < 1.12, ratios
    # and the autospectra within the chi-square 95 % interval on about 95 % of the lines
    from scipy.stats import chi2

    lo, hi = chi2.ppf([0.025, 0.975], 2 * nd) / (2 * nd)
    g = np.real(np.einsum("kii->ki", G))[lines] / auto
    cover = np.mean((g > lo) & (g < hi))
    assert 0.92 < cover < 0.98, cover
    # the variance at lag 0 is kept exactly by the window (sum of squares = 1): the record's mean square
    # equals the integral of the PSD to the sampling error
    ms = np.mean(np.asarray(td.data) ** 2, axis=1)
    want = np.sum(auto, axis=0) * fs / n
    np.testing.assert_allclose(ms, want, rtol=0.05)


def test_forces_from_an_operating_csd_through_the_paths_give_the_response_csd():
    """Operating CSD of the forces -> random force signals -> path signals: the targets' Welch CSD is
    Y S_ff Y^H (the spectral form of component TPA, DESIGN.md) within the estimator's variance."""
    fs, n = 1024.0, 1024
    f = np.fft.rfftfreq(n, 1 / fs)
    S_ff = _csd(f)
    z = np.exp(-2j * np.pi * f / fs)
    Y = np.empty((f.size, 2, 3), complex)
    for t in range(2):
        for q in range(3):   # discrete two-pole paths (radius 0.95): the response dies out well within n
            p = 0.95 * np.exp(2j * np.pi * (0.05 + 0.04 * t + 0.07 * q))
            Y[:, t, q] = (1 + 0.5 * q) / ((1 - p * z) * (1 - np.conj(p) * z))
    frf = fbsfast.FRF(f, Y, ["t1:+X", "t2:+X"], FORCES, "accelerance")
    forces = au.random_signals(fbsfast.Operating.csd(f, S_ff, FORCES, quantity="force"), fs, 200 * n, seed=11)
    r = au.synthesize(forces, frf, impulse=au.ImpulseOptions(method="none"))
    est = spectra(r.total_timedata(), references=["t1:+X"], responses=["t1:+X", "t2:+X"],
                  options=WelchOptions(nperseg=n, window="hann", full_csd=True, detrend=None))
    S_tt = np.einsum("ktq,kqr,ksr->kts", Y, S_ff, Y.conj())
    lines = slice(8, -8)
    nd = est.effective_averages
    auto = np.real(np.einsum("kii->ki", S_tt))[lines]
    for i in range(2):
        for j in range(i, 2):
            e = np.abs(est.G_yy_full[lines, i, j] - S_tt[lines, i, j]) ** 2 / (auto[:, i] * auto[:, j] / nd)
            assert 0.7 < e.mean() < 1.3, (i, j, e.mean())


def test_csd_not_positive_semi_definite_is_refused_naming_the_line():
    fs, n = 1024.0, 64
    f = np.fft.rfftfreq(n, 1 / fs)
    S = _csd(f)
    S[7] = np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]])   # eigenvalue -1
    op = fbsfast.Operating.csd(f, S, ["a:+X", "b:+X", "c:+X"], quantity="pressure")
    with pytest.raises(ValueError, match=r"not positive semi-definite at line 7 \(112 Hz\): eigenvalue -1"):
        au.random_signals(op, fs, 1000)
    with pytest.raises(ValueError, match=r"lines end at 512 Hz but the forces' fs|the CSD's 33 lines"):
        au.random_signals(op, 2 * fs, 1000)


# ----------------------------------------------------------------------------- levels

#: IEC 61672-1:2013 Table 3: A-weighting at the nominal frequencies (dB, the design goals)
A_TABLE = {10: -70.4, 12.5: -63.4, 16: -56.7, 20: -50.5, 25: -44.7, 31.5: -39.4, 40: -34.6, 50: -30.2, 63: -26.2,
           80: -22.5, 100: -19.1, 125: -16.1, 160: -13.4, 200: -10.9, 250: -8.6, 315: -6.6, 400: -4.8, 500: -3.2,
           630: -1.9, 800: -0.8, 1000: 0.0, 1250: 0.6, 1600: 1.0, 2000: 1.2, 2500: 1.3, 3150: 1.2, 4000: 1.0,
           5000: 0.5, 6300: -0.1, 8000: -1.1, 10000: -2.5, 12500: -4.3, 16000: -6.6, 20000: -9.3}
#: IEC 61260-1:2014 Annex E: exact base-10 mid-band frequencies of the third octaves (5 significant digits)
MID_TABLE = {25: 25.119, 31.5: 31.623, 40: 39.811, 50: 50.119, 63: 63.096, 80: 79.433, 100: 100.00, 125: 125.89,
             160: 158.49, 200: 199.53, 250: 251.19, 315: 316.23, 400: 398.11, 500: 501.19, 630: 630.96,
             800: 794.33, 1000: 1000.0, 1250: 1258.9, 1600: 1584.9, 2000: 1995.3, 2500: 2511.9, 3150: 3162.3,
             4000: 3981.1, 5000: 5011.9, 6300: 6309.6, 8000: 7943.3, 10000: 10000., 12500: 12589., 16000: 15849.,
             20000: 19953.}


def test_a_weighting_equals_the_iec_61672_table():
    b = au.third_octaves(10, 20000)
    assert b.nominal == tuple(float(k) for k in A_TABLE)
    # the table is the design goal at the exact base-10 frequencies, to 0.1 dB
    got = np.round(au.a_weighting(b.mid), 1)
    np.testing.assert_array_equal(got, list(A_TABLE.values()))
    assert abs(au.a_weighting(1000.0)) < 1e-12
    assert au.a_weighting(0.0) == -np.inf
    np.testing.assert_allclose([au._levels.F1, au._levels.F2, au._levels.F3, au._levels.F4],
                               [20.598997, 107.65265, 737.86223, 12194.217], rtol=1e-7)


def test_third_octave_mid_band_frequencies_equal_the_iec_61260_table():
    b = au.third_octaves(25, 20000)
    assert b.nominal == tuple(float(k) for k in MID_TABLE)
    np.testing.assert_allclose(b.mid, list(MID_TABLE.values()), rtol=5e-5)
    np.testing.assert_allclose(b.upper / b.lower, 10**0.1, rtol=1e-14)
    np.testing.assert_allclose(b.upper[:-1], b.lower[1:], rtol=1e-14)   # contiguous


def test_a_1khz_sine_of_1_pa_rms_reads_94_db():
    fs = 48000.0
    t = np.arange(48000) / fs
    p = np.sqrt(2) * np.sin(2 * np.pi * 1000 * t)
    lv = au.signal_levels(p, fs)
    assert round(float(lv.overall[()]), 1) == 94.0 and round(float(lv.overall_a[()]), 1) == 94.0
    k = lv.third_octaves.nominal.index(1000.0)
    assert round(float(lv.bands[k]), 2) == round(20 * np.log10(1 / 20e-6), 2)
    others = np.delete(lv.bands, k)
    assert np.all(others < -100)                         # the sine lies on a line: no leakage
    assert abs(au.level(np.mean(p**2)) - 93.979) < 1e-3


def test_band_levels_from_a_spectrum_and_from_the_time_signal_agree():
    fs, n = 8192.0, 8192 * 8
    f = np.fft.rfftfreq(n, 1 / fs)
    S_true = 1e-3 / (1 + (f / 500.0) ** 2)  # Pa²/Hz
    rng = np.random.default_rng(5)
    X = np.sqrt(S_true * fs * n / 2) * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)) / np.sqrt(2)
    X[0] = X[-1] = 0
    x = np.fft.irfft(X, n)
    fr, S = au.spectrum_of(x, fs)
    np.testing.assert_allclose(np.sum(S) * fs / n, np.mean(x**2), rtol=1e-12)   # Parseval
    b = au.third_octaves(25, 3150)
    from_time = au.signal_levels(x, fs, bands=b)
    np.testing.assert_allclose(from_time.bands, au.band_levels(fr, S, b), rtol=0, atol=1e-12)
    # the periodogram's bands follow the spectrum's bands to the sampling error of the band's lines
    want = au.band_levels(f, S_true, b)
    n_lines = (b.upper - b.lower) / (fs / n)
    assert np.all(np.abs(from_time.bands - want) < 10 * np.log10(1 + 4 / np.sqrt(n_lines)))
    # bands add up to the power they cover; A weighting by line
    cover = au.band_levels(f, S_true, au.ThirdOctaves(np.array([0]), np.array([1.0]), b.lower[:1], b.upper[-1:],
                                                      (0.0,)))
    np.testing.assert_allclose(10 * np.log10(np.sum(10 ** (au.band_levels(f, S_true, b) / 10))), cover[0],
                               rtol=1e-12)
    w = 10 ** (au.a_weighting(f) / 10)
    np.testing.assert_allclose(au.overall_level(f, S_true, weighting="A"),
                               10 * np.log10(np.sum(S_true * w) * fs / n / 20e-6**2), rtol=1e-12)
    with pytest.raises(ValueError, match=r"line 3 \(0.375 Hz\)"):
        S_bad = S_true.copy()
        S_bad[3] = -1
        au.band_levels(f, S_bad)
    with pytest.raises(ValueError, match="weighting must be"):
        au.overall_level(f, S_true, weighting="C")


def test_loudness_equals_mosqito():
    mosqito = pytest.importorskip("mosqito", reason="mosqito (the optional loudness extra) is not installed")
    from mosqito.sq_metrics import loudness_zwst

    fs = 48000.0
    t = np.arange(int(fs)) / fs
    p = 20e-6 * 10 ** (40 / 20) * np.sqrt(2) * np.sin(2 * np.pi * 1000 * t)   # 40 dB at 1 kHz: 1 sone
    N, spec, bark = au.loudness(fbsfast.TimeData(p, "mic:S", fs, quantities="pressure"))
    N_m, spec_m, bark_m = loudness_zwst(p, fs, field_type="free")
    assert N == N_m and np.array_equal(spec, spec_m) and np.array_equal(bark, bark_m)
    assert abs(N - 1.0) < 0.05, N
    assert mosqito is not None


# ----------------------------------------------------------------------------- WAV


def test_wav_scaling_in_the_metadata_and_the_clip_policy(tmp_path):
    fs = 8000
    x = np.vstack([np.sin(np.arange(800) / 7.0), 0.25 * np.cos(np.arange(800) / 5.0)])
    td = fbsfast.TimeData(x, ["m1:S", "m2:S"], fs, quantities="pressure")
    for bits in (16, 24):
        p = tmp_path / f"b{bits}.wav"
        w = io.write_wav(p, td, bits=bits, full_scale=2.0)
        meta = io.read_wav_scaling(p)
        assert meta["full_scale"] == [2.0, 2.0] and meta["bits"] == bits and meta["units"] == ["Pa", "Pa"]
        assert meta["channels"] == ["m1:S", "m2:S"] and meta["sample_format"] == "pcm"
        back = io.read_wav(p, ["m1:S", "m2:S"], full_scale=meta["full_scale"])  # stdlib wave skips LIST
        assert np.abs(np.asarray(back.data) - x).max() <= 2.0 / 2 ** (bits - 1)
        assert not w.scaled and w.clipped.sum() == 0
    pf = tmp_path / "f.wav"
    io.write_wav(pf, td, sample_format="float", bits=32, full_scale=1.5)
    from scipy.io import wavfile

    rate, data = wavfile.read(pf)
    assert rate == fs and data.dtype == np.float32
    np.testing.assert_allclose(data.T * 1.5, x, atol=1e-6)
    assert io.read_wav_scaling(pf)["rule"] == "value = sample * full_scale"
    # clipping: refused, scaled or clipped as asked
    with pytest.raises(ValueError, match=r"channel 'm1:S', sample \d+: .* beyond the full scale ±0.5.*clip='scale'"):
        io.write_wav(tmp_path / "c.wav", td, full_scale=0.5)
    w = io.write_wav(tmp_path / "s.wav", td, full_scale=0.5, clip="scale")
    assert w.scaled and np.all(w.full_scale > 0.99) and w.full_scale[0] == w.full_scale[1]
    assert io.read_wav_scaling(tmp_path / "s.wav")["full_scale"] == list(w.full_scale)
    w = io.write_wav(tmp_path / "k.wav", td, full_scale=0.5, clip="clip")
    assert w.clipped[0] == int(np.sum(np.rint(x[0] / 0.5 * 32768) >= 32768) + np.sum(np.rint(x[0] / 0.5 * 32768)
                                                                                       < -32768))
    assert w.clipped[1] == 0 and io.read_wav_scaling(tmp_path / "k.wav")["clipped"] == list(w.clipped)
    with pytest.raises(ValueError, match="clip must be one of"):
        io.write_wav(tmp_path / "z.wav", td, clip="wrap")


def test_wavs_of_the_total_and_every_path_share_one_scale(tmp_path):
    fs = 8000.0
    f = np.fft.rfftfreq(NFFT, 1 / fs)
    frf = _frf(f)
    td = fbsfast.TimeData(np.random.default_rng(2).standard_normal((3, 4000)), FORCES, fs, quantities="force")
    r = au.synthesize(td, frf)
    out = au.write_wavs(r, tmp_path, "mic:S", bits=24)
    assert sorted(out) == ["path_f1__X", "path_f2__Y", "path_f3__Z", "total"]
    scales = {io.read_wav_scaling(p)["full_scale"][0] for p, _ in out.values()}
    assert len(scales) == 1
    fsc = scales.pop()
    paths = [np.asarray(io.read_wav(out[f"path_{c.replace(':', '_').replace('+', '_')}"][0], ["x:S"],
                                    full_scale=fsc).data)[0] for c in FORCES]
    total = np.asarray(io.read_wav(out["total"][0], ["x:S"], full_scale=fsc).data)[0]
    assert np.abs(total - r.total[0]).max() <= fsc / 2**23
    assert np.abs(sum(paths) - total).max() <= 4 * fsc / 2**23   # the paths' files add up to the total's
    # a full scale too small: refused, or raised once for every file
    with pytest.raises(ValueError, match="beyond the full scale"):
        au.write_wavs(r, tmp_path / "small", "mic:S", full_scale=fsc / 4)
    scaled = au.write_wavs(r, tmp_path / "raised", "mic:S", full_scale=fsc / 4, clip="scale")
    raised = {float(w.full_scale[0]) for _, w in scaled.values()}
    assert len(raised) == 1 and raised.pop() == pytest.approx(fsc, rel=1e-12)
    assert not any(w.scaled for _, w in scaled.values())
