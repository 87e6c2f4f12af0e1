"""Frequency-dependent channel weights (fbsfast.weighting) and their use in
the VPT (``T_u(ω) = (RᵀW(ω)R)⁻¹RᵀW(ω)`` per line) and the blocked-force
inversion (``min ‖W^{1/2}(H f − u)‖``), against numpy references written
here: constant weights reproduce today's results, a weight that zeroes a
corrupted channel on some lines equals leaving the channel out there, the
weight makers give the expected arrays, bad input is named."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

import fbsfast
from conftest import crandn, rel_err
from fbsfast import FRF, Operating, tpa, vpt, weighting
from fbsfast.weighting import LineWeights


# --------------------------------------------------------------------------- fixtures
def _rotation(rng):
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _triax(points, prefix):
    labels, pos, dirs = [], [], []
    for s, p in enumerate(points):
        for d, e in zip("XYZ", np.eye(3)):
            labels.append(f"{prefix}{s}:+{d}")
            pos.append(p)
            dirs.append(e)
    return labels, np.array(pos, float), np.array(dirs, float)


@pytest.fixture
def setup(rng):
    """One VP with rotated axes: 4 triaxial sensors (12 channels) + one passed
    output, 9 impacts + one passed input; an FRF of 20 lines."""
    origin = np.array([0.3, -0.2, 0.1])
    axes = _rotation(rng)
    labels, pos, dirs = _triax(origin + 0.05 * rng.standard_normal((4, 3)), "S")
    labels.append("far:+Z")
    ch = vpt.Channels(tuple(labels), np.vstack([pos, [1.0, 1.0, 1.0]]), np.vstack([dirs, [0, 0, 1.0]]),
                      ("A",) * 12 + (None,))
    ipos = origin + 0.05 * rng.standard_normal((9, 3))
    idir = rng.standard_normal((9, 3))
    idir /= np.linalg.norm(idir, axis=1)[:, None]
    imp = vpt.Channels(tuple(f"I{i}:S" for i in range(9)) + ("drive:+X",), np.vstack([ipos, [2.0, 0, 0]]),
                       np.vstack([idir, [1.0, 0, 0]]), ("A",) * 9 + (None,))
    vp = vpt.VirtualPoint("VP", origin, axes, group="A")
    freq = np.linspace(5.0, 100.0, 20)
    Y = crandn(rng, (freq.size, 13, 10))
    return ch, imp, vp, FRF(freq, Y, ch.labels, imp.labels)


def _subset(ch: vpt.Channels, drop: int) -> vpt.Channels:
    keep = [i for i in range(len(ch)) if i != drop]
    return vpt.Channels(tuple(ch.labels[i] for i in keep), ch.positions[keep], ch.directions[keep],
                        tuple(ch.groups[i] for i in keep), ch.rotational[keep])


def _T_lines(R, w):
    """numpy: ``(Rᵀ W R)⁻¹ Rᵀ W`` on every line, written line by line."""
    return np.array([np.linalg.inv(R.T @ np.diag(wk) @ R) @ R.T @ np.diag(wk) for wk in w])


# --------------------------------------------------------------------------- makers
def test_coherence_weights_are_the_inverse_h1_variance():
    freq = np.array([10.0, 20.0, 30.0])
    g = np.array([[0.5, 0.9], [1.0, 0.0], [0.2, 0.99]])
    w = weighting.from_coherence(g, freq, ["a:+X", "b:+Y"])
    cap = weighting.MAX_COHERENCE
    gc = np.minimum(g, cap)
    assert np.allclose(w.values, gc / (1 - gc), rtol=1e-15)
    assert w.values[1, 0] == pytest.approx(cap / (1 - cap)) and w.values[1, 1] == 0.0
    # n_averages: 2 n_d γ²/(1 − γ²), the inverse relative variance of |Ĥ₁|; the floor drops a line
    w2 = weighting.from_coherence(g, freq, ["a:+X", "b:+Y"], n_averages=40, min_coherence=0.3)
    ref = 80 * gc / (1 - gc)
    ref[g < 0.3] = 0.0
    assert np.allclose(w2.values, ref, rtol=1e-15) and w2.values[2, 0] == 0.0
    assert np.array_equal(np.asarray(w2), w2.values) and w2.shape == (3, 2)
    with pytest.raises(ValueError, match=r"line 2 \(30 Hz\), channel 'b:\+Y'.*outside \[0, 1\]"):
        weighting.from_coherence([[0.5, 0.5], [0.5, 0.5], [0.5, 1.2]], freq, ["a:+X", "b:+Y"])
    with pytest.raises(ValueError, match=r"line 1 \(20 Hz\), channel 'a:\+X': NaN"):
        weighting.from_coherence([[0.5, 0.5], [np.nan, 0.5], [0.5, 0.5]], freq, ["a:+X", "b:+Y"])
    with pytest.raises(ValueError, match="max_coherence"):
        weighting.from_coherence(g, freq, ["a:+X", "b:+Y"], max_coherence=1.0)


def test_variance_weights_and_the_zero_variance_rule():
    freq = np.array([1.0, 2.0])
    s = np.array([[4.0, 0.5], [np.inf, 2.0]])
    w = weighting.from_variance(s, freq, ["a:S", "b:S"])
    assert np.array_equal(w.values, np.array([[0.25, 2.0], [0.0, 0.5]]))
    with pytest.raises(ValueError, match=r"line 1 \(2 Hz\), channel 'b:S'.*zero variance.*min_variance"):
        weighting.from_variance([[1.0, 1.0], [1.0, 0.0]], freq, ["a:S", "b:S"])
    capped = weighting.from_variance([[1.0, 1.0], [1.0, 0.0]], freq, ["a:S", "b:S"], min_variance=1e-4)
    assert capped.values[1, 1] == pytest.approx(1e4) and capped.values[0, 0] == 1.0
    with pytest.raises(ValueError, match=r"line 0 \(1 Hz\), channel 'a:S'.*negative"):
        weighting.from_variance([[-1.0, 1.0], [1.0, 1.0]], freq, ["a:S", "b:S"])


def test_callable_and_constant_weights():
    freq = np.linspace(10.0, 100.0, 7)
    labs = ["a:+X", "b:+Y", "c:+Z"]
    calls = []

    def per_label(f, label):
        calls.append(label)
        return f / 10.0 if label == "b:+Y" else 1.0

    w = weighting.from_callable(per_label, freq, labs)
    assert calls == labs                                           # once per channel, never per line
    assert np.array_equal(w.values[:, 1], freq / 10) and np.all(w.values[:, [0, 2]] == 1.0)
    whole = weighting.from_callable(lambda f: np.outer(1.0 / f, [1.0, 2.0, 3.0]), freq, labs)
    assert np.allclose(whole.values, np.outer(1.0 / freq, [1, 2, 3]), rtol=1e-15)
    assert np.array_equal(weighting.from_callable(lambda f: f, freq, labs).values, np.repeat(freq[:, None], 3, 1))
    with pytest.raises(ValueError, match=r"func\(f\) must return \(n_lines, n_channels\) = \(7, 3\)"):
        weighting.from_callable(lambda f: np.ones(4), freq, labs)
    with pytest.raises(ValueError, match=r"func\(f, 'a:\+X'\) must return \(7,\)"):
        weighting.from_callable(lambda f, lab: np.ones(3), freq, labs)
    with pytest.raises(ValueError, match=r"line 3 \(55 Hz\), channel 'a:\+X': -5 is negative"):
        weighting.from_callable(lambda f: 50.0 - f, freq, labs)
    c = weighting.constant({"b:+Y": 3.0}, freq, labs)
    assert c.is_constant() and np.array_equal(c.values[4], [1.0, 3.0, 1.0])
    assert weighting.constant(2.0, freq, labs).values.shape == (7, 3)
    with pytest.raises(ValueError, match="no channel 'd:\\+X'"):
        weighting.constant({"d:+X": 3.0}, freq, labs)


def test_line_weights_validate_and_select():
    freq = np.array([1.0, 2.0, 3.0])
    v = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    w = LineWeights(freq, ["a:-X", "b:S"], v)
    assert w.labels == ("a:+X", "b:S")                               # a weight has no sign
    v[0, 0] = 99.0
    assert w.values[0, 0] == 1.0                                     # a copy: the input stays the caller's
    assert not w.values.flags.writeable
    s = w.sel(["b:S", "a:+X"])
    assert s.labels == ("b:S", "a:+X") and np.array_equal(s.values, [[2.0, 1.0], [4.0, 3.0], [6.0, 5.0]])
    assert np.array_equal((w * 2).values, 2 * w.values) and np.array_equal((w * w).values, w.values ** 2)
    with pytest.raises(ValueError, match="unknown weighted channel 'c:S'"):
        w.sel(["c:S"])
    with pytest.raises(ValueError, match=r"line 1 \(2 Hz\), channel 'b:S': -4 is negative"):
        LineWeights(freq, ["a:+X", "b:S"], [[1, 2], [3, -4], [5, 6]])
    with pytest.raises(ValueError, match=r"line 2 \(3 Hz\), channel 'a:\+X': nan is not finite"):
        LineWeights(freq, ["a:+X", "b:S"], [[1, 2], [3, 4], [np.nan, 6]])
    with pytest.raises(ValueError, match=r"\(n_lines, n_channels\) = \(3, 2\), got \(3, 3\)"):
        LineWeights(freq, ["a:+X", "b:S"], np.ones((3, 3)))
    with pytest.raises(ValueError, match="strictly increasing"):
        LineWeights([1.0, 1.0, 2.0], ["a:+X", "b:S"], v)
    with pytest.raises(ValueError, match="duplicated"):
        LineWeights(freq, ["a:+X", "a:-X"], v)


# --------------------------------------------------------------------------- VPT
def test_constant_line_weights_are_todays_static_vpt_bitwise(setup, rng):
    ch, imp, vp, frf = setup
    wu = rng.uniform(0.5, 2.0, len(ch))
    wf = rng.uniform(0.5, 2.0, len(imp))
    static = vpt.VPT(ch, imp, vp, Wu=wu, Wf=wf)
    lines = vpt.VPT(ch, imp, vp, Wu=weighting.constant(wu, frf.freq, ch.labels),
                    Wf=np.tile(wf, (frf.n_lines, 1)))
    assert not lines.per_line
    a, b = static.transform(frf), lines.transform(frf)
    assert np.array_equal(a.data, b.data) and a.outputs == b.outputs and a.inputs == b.inputs
    assert np.array_equal(static.transform_inputs(frf).data, lines.transform_inputs(frf).data)
    ca, cb = static.consistency(frf)["VP"], lines.consistency(frf)["VP"]
    for name in ("sensor_overall", "sensor_specific", "impact_overall", "impact_specific"):
        assert np.array_equal(getattr(ca, name), getattr(cb, name))
    # uniform weights of ones are the unweighted transformation (to rounding)
    ones = vpt.VPT(ch, imp, vp, Wu=weighting.constant(1.0, frf.freq, ch.labels))
    assert rel_err(ones.transform(frf).data, vpt.VPT(ch, imp, vp).transform(frf).data) <= 1e-12


def test_per_line_vpt_is_the_per_line_weighted_fit(setup, rng):
    ch, imp, vp, frf = setup
    nl = frf.n_lines
    wu = rng.uniform(0.1, 3.0, (nl, len(ch)))
    wf = rng.uniform(0.1, 3.0, (nl, len(imp)))
    V = vpt.VPT(ch, imp, vp, Wu=LineWeights(frf.freq, ch.labels, wu), Wf=wf)
    assert V.per_line
    Tu = _T_lines(V.Ru["VP"], wu[:, :12])
    Tf = np.swapaxes(_T_lines(V.Rf["VP"], wf[:, :9]), 1, 2)          # T_f = W R (Rᵀ W R)⁻¹
    assert rel_err(V.Tu["VP"], Tu) <= 1e-12 and rel_err(V.Tf["VP"], Tf) <= 1e-12
    TU = np.zeros((nl, 7, 13))
    TU[:, :6, :12] = Tu
    TU[:, 6, 12] = 1
    TF = np.zeros((nl, 10, 7))
    TF[:, :9, :6] = Tf
    TF[:, 9, 6] = 1
    out = V.transform(frf, threads=2)
    assert out.outputs == tuple(V.output_labels) and out.inputs == tuple(V.input_labels)
    assert rel_err(out.data, TU @ frf.data @ TF) <= 1e-12
    assert rel_err(V.transform(frf.data), out.data) <= 1e-14        # an array in table order
    assert rel_err(V.transform_inputs(frf).data, frf.data @ TF) <= 1e-12
    # one side per line, the other static
    only_u = vpt.VPT(ch, imp, vp, Wu=wu)
    TF0 = np.zeros((10, 7))
    TF0[:9, :6] = only_u.Tf["VP"]
    TF0[9, 6] = 1
    assert rel_err(only_u.transform(frf).data, TU @ frf.data @ TF0) <= 1e-12
    only_f = vpt.VPT(ch, imp, vp, Wf=LineWeights(frf.freq, imp.labels, wf))
    TU0 = np.zeros((7, 13))
    TU0[:6, :12] = only_f.Tu["VP"]
    TU0[6, 12] = 1
    assert rel_err(only_f.transform(frf).data, TU0 @ frf.data @ TF) <= 1e-12
    # the consistency indicators are filtered with the per-line transformation
    c = V.consistency(frf)["VP"]
    Fu = V.Ru["VP"] @ Tu
    filt_u = Fu @ frf.data[:, :12, :]
    meas_u = frf.data[:, :12, :]
    ref_all = np.linalg.norm(filt_u, axis=(1, 2)) / np.linalg.norm(meas_u, axis=(1, 2))
    assert np.allclose(c.sensor_overall, ref_all, rtol=1e-12)
    ref_one = (np.sum(np.abs(filt_u + meas_u) ** 2, axis=(0, 2))
               / (2 * np.sum(np.abs(filt_u) ** 2 + np.abs(meas_u) ** 2, axis=(0, 2))))
    assert np.allclose(c.sensor_specific, ref_one, rtol=1e-12)
    filt_f = frf.data[:, :, :9] @ np.swapaxes(V.Rf["VP"] @ np.swapaxes(Tf, 1, 2), 1, 2)
    ref_f = np.linalg.norm(filt_f, axis=(1, 2)) / np.linalg.norm(frf.data[:, :, :9], axis=(1, 2))
    assert np.allclose(c.impact_overall, ref_f, rtol=1e-12)


def test_per_line_weights_with_several_virtual_points(rng):
    """Two VPs per side (table order interleaved) and passed channels: the
    per-VP stacks land on the right rows and columns."""
    nl = 12
    origins = [np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.5, 0.0])]
    labels, pos, dirs, groups = [], [], [], []
    for v, o in enumerate(origins):
        lab, p, d = _triax(o + 0.05 * rng.standard_normal((3, 3)), f"V{v}S")
        labels += lab
        pos.append(p)
        dirs.append(d)
        groups += [f"g{v}"] * len(lab)
    labels.append("free:+Y")
    pos.append([[3.0, 0, 0]])
    dirs.append([[0, 1.0, 0]])
    groups.append(None)
    order = rng.permutation(len(labels))                            # the VPs' channels interleaved
    ch = vpt.Channels(tuple(labels[i] for i in order), np.vstack(pos)[order], np.vstack(dirs)[order],
                      tuple(groups[i] for i in order))
    ipos = np.vstack([o + 0.05 * rng.standard_normal((8, 3)) for o in origins] + [[[5.0, 0, 0]]])
    idir = rng.standard_normal((17, 3))
    idir /= np.linalg.norm(idir, axis=1)[:, None]
    imp = vpt.Channels(tuple(f"I{i}:S" for i in range(17)), ipos, idir, ("g0",) * 8 + ("g1",) * 8 + (None,))
    points = [vpt.VirtualPoint(f"VP{v}", o, group=f"g{v}") for v, o in enumerate(origins)]
    wu = rng.uniform(0.1, 3.0, (nl, len(ch)))
    wf = rng.uniform(0.1, 3.0, (nl, len(imp)))
    V = vpt.VPT(ch, imp, points, Wu=wu, Wf=wf)
    Y = crandn(rng, (nl, len(ch), len(imp)))
    TU = np.zeros((nl, len(V.output_labels), len(ch)))
    TF = np.zeros((nl, len(imp), len(V.input_labels)))
    for v in range(2):
        cu = [i for i, g in enumerate(ch.groups) if g == f"g{v}"]
        cf = [i for i, g in enumerate(imp.groups) if g == f"g{v}"]
        TU[:, 6 * v:6 * v + 6, cu] = _T_lines(V.Ru[f"VP{v}"], wu[:, cu])
        TF[:, cf, 6 * v:6 * v + 6] = np.swapaxes(_T_lines(V.Rf[f"VP{v}"], wf[:, cf]), 1, 2)
    TU[:, 12, ch.labels.index("free:+Y")] = 1
    TF[:, 16, 12] = 1
    assert V.output_labels[12] == "free:+Y" and V.input_labels[12] == "I16:S"
    assert rel_err(V.transform(Y), TU @ Y @ TF) <= 1e-12


def test_rigid_data_stays_consistent_under_any_weights(setup, rng):
    ch, imp, vp, frf = setup
    V = vpt.VPT(ch, imp, vp, Wu=rng.uniform(0.1, 3.0, (16, 13)), Wf=rng.uniform(0.1, 3.0, (16, 10)))
    Q = crandn(rng, (16, 6, 6))
    Y = vpt.rigid_frf(V, Q)
    assert rel_err(V.transform(Y)[:, :6, :6], Q) <= 1e-11
    c = V.consistency(Y)["VP"]
    assert np.all(np.abs(c.sensor_overall - 1) <= 1e-10) and np.all(np.abs(c.impact_overall - 1) <= 1e-10)


def test_zero_weight_on_a_corrupted_channel_equals_leaving_it_out(setup, rng):
    ch, imp, vp, frf = setup
    nl = frf.n_lines
    bad_ch, bad_imp = 4, 7                                           # S1:+Y and I7:S
    Y = frf.data.copy()
    Y[:, bad_ch, :] += 50 * crandn(rng, (nl, 10))                   # a corrupted sensor channel ...
    Y[:, :, bad_imp] += 50 * crandn(rng, (nl, 13))                  # ... and a corrupted impact
    data = FRF(frf.freq, Y, frf.outputs, frf.inputs)
    lines = np.zeros(nl, bool)
    lines[[2, 3, 4, 11, 17]] = True                                 # where the corruption is known
    wu = np.ones((nl, len(ch)))
    wu[lines, bad_ch] = 0.0
    wf = np.ones((nl, len(imp)))
    wf[lines, bad_imp] = 0.0
    W = vpt.VPT(ch, imp, vp, Wu=LineWeights(frf.freq, ch.labels, wu), Wf=LineWeights(frf.freq, imp.labels, wf))
    ch_out, imp_out = _subset(ch, bad_ch), _subset(imp, bad_imp)
    keep_o = [lab for lab in frf.outputs if lab != ch.labels[bad_ch]]
    keep_i = [lab for lab in frf.inputs if lab != imp.labels[bad_imp]]
    without = vpt.VPT(ch_out, imp_out, vp).transform(data.sel(keep_o, keep_i)).data
    plain = vpt.VPT(ch, imp, vp).transform(data).data
    got = W.transform(data).data
    assert rel_err(got[lines], without[lines]) <= 1e-12            # the channel has no effect there
    assert rel_err(got[~lines], plain[~lines]) <= 1e-12            # elsewhere: the unweighted VPT
    assert rel_err(plain[lines], without[lines]) > 1e-2             # (and it had a large one)
    # VP forces at the interface (TPA through a VPT) follow the same rule
    fi = W.transform_inputs(data).data
    fo = vpt.VPT(ch, imp_out, vp).transform_inputs(data.sel(None, keep_i)).data
    assert rel_err(fi[lines], fo[lines]) <= 1e-12


def test_vpt_weight_errors_are_named(setup, rng):
    ch, imp, vp, frf = setup
    nl = frf.n_lines
    w = np.ones((nl, len(ch)))
    w[5, 3:12] = 0.0                                                 # line 5 keeps 3 channels of one sensor
    with pytest.raises(ValueError, match=r"virtual point 'VP': on line 5 \(30 Hz\) the weights leave 3 sensor "
                                         r"channels.*only 3 of its 6 IDMs"):
        vpt.VPT(ch, imp, vp, Wu=LineWeights(frf.freq, ch.labels, w))
    w[5] = 1.0
    w[7, 2] = -1.0
    with pytest.raises(ValueError, match=r"Wu: line 7, channel 'S0:\+Z'.*negative"):
        vpt.VPT(ch, imp, vp, Wu=w)
    with pytest.raises(ValueError, match=r"Wu: no weights for channel 'S3:\+Z'"):
        vpt.VPT(ch, imp, vp, Wu=LineWeights(frf.freq, ch.labels[:11], np.ones((nl, 11))))
    # the passed-through channel needs no weight
    ok = vpt.VPT(ch, imp, vp, Wu=LineWeights(frf.freq, ch.labels[:12], rng.uniform(0.5, 1, (nl, 12))))
    assert ok.per_line
    V = vpt.VPT(ch, imp, vp, Wu=rng.uniform(0.5, 1.0, (nl, len(ch))))
    with pytest.raises(ValueError, match="the FRF has 19 lines, its per-line weights 20"):
        V.transform(frf.data[:19])
    shifted = vpt.VPT(ch, imp, vp, Wu=LineWeights(frf.freq + 1.0, ch.labels, rng.uniform(0.5, 1, (nl, 13))))
    with pytest.raises(ValueError, match=r"Wu: the FRF's line 0 is 5 Hz, the weights' 6 Hz"):
        shifted.transform(frf)


# --------------------------------------------------------------------------- TPA
def _problem(seed=3, nl=16, m=12, n=4, c=3):
    rng = np.random.default_rng(seed)
    H = crandn(rng, (nl, m, n))
    f = crandn(rng, (nl, n, c))
    u = H @ f + 0.05 * crandn(rng, (nl, m, c))
    freq = np.linspace(10.0, 160.0, nl)
    outs = [f"R{i}:+Z" for i in range(m)]
    ins = [f"B{j}:+{'XYZ'[j % 3]}" for j in range(n)]
    return freq, H, u, outs, ins, rng


def _weighted_pinv(H, u, w):
    r = np.sqrt(w)[:, :, None]
    return np.linalg.pinv(r * H) @ (r * u)


def test_tpa_constant_weights_are_the_unweighted_forces_bitwise():
    freq, H, u, outs, ins, rng = _problem()
    frf, resp = FRF(freq, H, outs, ins), Operating(freq, u, outs)
    for kw in ({}, {"lam": 0.2}, {"method": "tikhonov"}, {"method": "tsvd", "choice": "lcurve"}):
        plain = tpa.blocked_forces(frf, resp, **kw)
        for w in (3.0, weighting.constant(0.5, freq, outs), np.outer(np.linspace(1, 4, freq.size), np.ones(12))):
            got = tpa.blocked_forces(frf, resp, weights=w, **kw)
            assert np.array_equal(got.values, plain.values), (kw, w)
            assert np.array_equal(got.info.residual, plain.info.residual)
            assert np.array_equal(got.info.parameter, plain.info.parameter)


def test_tpa_per_line_weights_are_the_weighted_least_squares():
    freq, H, u, outs, ins, rng = _problem()
    frf, resp = FRF(freq, H, outs, ins), Operating(freq, u, outs)
    w = rng.uniform(0.1, 4.0, (freq.size, 12))
    F = tpa.identify_forces(frf, resp, weights=LineWeights(freq, outs, w))
    assert rel_err(F.values, _weighted_pinv(H, u, w)) <= 1e-11
    # the report is the weighted residual, with each line's weights relative to their largest
    wn = w / w.max(axis=1, keepdims=True)
    res = np.linalg.norm(np.sqrt(wn)[:, :, None] * (H @ F.values - u), axis=(1, 2))
    assert np.allclose(F.info.residual, res, rtol=1e-9)
    # constant over the lines but not over the channels: the static weighted fit
    w0 = rng.uniform(0.1, 4.0, 12)
    G = tpa.identify_forces(frf, resp, weights=w0)
    assert rel_err(G.values, _weighted_pinv(H, u, np.tile(w0, (freq.size, 1)))) <= 1e-11
    # Tikhonov with a fixed λ on the (normalised) weighted problem
    lam = 0.3
    T = tpa.identify_forces(frf, resp, weights=w, lam=lam)
    Hw, uw = np.sqrt(wn)[:, :, None] * H, np.sqrt(wn)[:, :, None] * u
    Hh = Hw.conj().transpose(0, 2, 1)
    ref = np.linalg.solve(Hh @ Hw + lam**2 * np.eye(4), Hh @ uw)
    assert rel_err(T.values, ref) <= 1e-10
    # a CSD is weighted on both sides: S_ff = X (W^½ S W^½) Xᴴ with X = (W^½ H)⁺
    S = resp.to_csd()
    C = tpa.identify_forces(frf, S, weights=w)
    X = np.linalg.pinv(Hw)
    R = np.sqrt(wn)
    Sw = R[:, :, None] * S.data * R[:, None, :]
    assert rel_err(C.values, X @ Sw @ X.conj().transpose(0, 2, 1)) <= 1e-10
    assert np.array_equal(C.values, C.values.conj().transpose(0, 2, 1))


def test_tpa_zero_weight_on_a_corrupted_indicator_equals_leaving_it_out():
    freq, H, u, outs, ins, rng = _problem()
    bad = 5
    u = u.copy()
    u[:, bad] += 30 * crandn(rng, (freq.size, u.shape[2]))         # a corrupted indicator
    lines = np.zeros(freq.size, bool)
    lines[[1, 6, 7, 12]] = True
    w = np.ones((freq.size, 12))
    w[lines, bad] = 0.0
    frf, resp = FRF(freq, H, outs, ins), Operating(freq, u, outs)
    keep = [x for x in outs if x != outs[bad]]
    for kw in ({}, {"lam": 0.4}):
        got = tpa.blocked_forces(frf, resp, weights=LineWeights(freq, outs, w), **kw)
        without = tpa.blocked_forces(frf, resp, indicators=keep, **kw)
        plain = tpa.blocked_forces(frf, resp, **kw)
        assert rel_err(got.values[lines], without.values[lines]) <= 1e-12
        assert rel_err(got.values[~lines], plain.values[~lines]) <= 1e-12
        assert rel_err(plain.values[lines], without.values[lines]) > 1e-2
        assert np.allclose(got.info.residual[lines], without.info.residual[lines], rtol=1e-10)


def test_tpa_through_a_per_line_vpt():
    """Blocked forces at virtual points with per-line impact weights:
    ``Y_C[ind, b] T_f(ω)`` inverted line by line."""
    freq, H, u, outs, ins, rng = _problem(n=6)
    ins = ["P0:+X", "P0:+Y", "P0:+Z", "P1:+X", "P1:+Y", "P1:+Z"]
    pos = {"P0": (0.0, 0.0, 0.0), "P1": (1.0, 0.2, 0.0)}
    table = []
    for lab in ins:
        d = np.eye(3)["XYZ".index(lab[-1])]
        row = {"Name": lab, "Grouping": lab[:2]}
        row.update({f"Position_{i + 1}": pos[lab[:2]][i] for i in range(3)})
        row.update({f"Direction_{i + 1}": d[i] for i in range(3)})
        table.append(row)
    # one VP over both points: the rotation about the line through them is not seen (no RX)
    points = [fbsfast.VirtualPoint("VP", (0.5, 0.1, 0.0), dofs=("X", "Y", "Z", "RZ"))]
    for r in table:
        r["Grouping"] = "VP"
    wf = rng.uniform(0.2, 2.0, (freq.size, 6))
    V = fbsfast.VPT(table, table, points, Wf=LineWeights(freq, ins, wf))
    F = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, u, outs), vpt=V)
    Tf = V.Tf["VP"]
    assert Tf.shape == (freq.size, 6, 4)
    assert rel_err(F.values, np.linalg.pinv(H @ Tf) @ u) <= 1e-10


def test_tpa_weight_errors_are_named():
    freq, H, u, outs, ins, rng = _problem()
    frf, resp = FRF(freq, H, outs, ins), Operating(freq, u, outs)
    with pytest.raises(ValueError, match=r"weights must be \(n_lines, n_channels\) = \(16, 12\), got \(16, 11\)"):
        tpa.identify_forces(frf, resp, weights=np.ones((16, 11)))
    w = np.ones((16, 12))
    w[3, 4] = np.nan
    with pytest.raises(ValueError, match=r"weights: line 3 \(40 Hz\), channel 'R4:\+Z'.*not finite"):
        tpa.identify_forces(frf, resp, weights=w)
    w = np.ones((16, 12))
    w[9] = 0.0
    with pytest.raises(ValueError, match=r"line 9 \(100 Hz\): every indicator has weight 0"):
        tpa.identify_forces(frf, resp, weights=w)
    w[9, :3] = 1.0
    with pytest.raises(ValueError, match=r"line 9 \(100 Hz\): 3 indicators with weight > 0 for 4 forces"):
        tpa.identify_forces(frf, resp, weights=w)
    assert tpa.identify_forces(frf, resp, weights=w, lam=0.1).values.shape == (16, 4, 3)   # regularised: fine
    with pytest.raises(ValueError, match="the weights' 16 lines .* not the data's"):
        tpa.identify_forces(frf, resp, weights=LineWeights(freq * 2, outs, np.ones((16, 12))))
    with pytest.raises(ValueError, match=r"no weights for channel 'R0:\+Z'"):
        tpa.identify_forces(frf, resp, weights=LineWeights(freq, outs[1:], np.ones((16, 11))))


def test_weighted_discrepancy_target_is_the_weighted_noise():
    freq, H, u, outs, ins, rng = _problem(m=14, n=4)
    sigma = 0.05 * np.sqrt(2)                                     # the noise of _problem's responses
    w = rng.uniform(0.2, 1.0, (freq.size, 14))
    F = tpa.identify_forces(FRF(freq, H, outs, ins), Operating(freq, u, outs), weights=w, method="tikhonov",
                            choice="discrepancy", noise=sigma)
    wn = w / w.max(axis=1, keepdims=True)
    target = sigma * np.sqrt(u.shape[2] * wn.sum(axis=1))
    res = np.linalg.norm(np.sqrt(wn)[:, :, None] * (H @ F.values - u), axis=(1, 2))
    assert np.allclose(res, F.info.residual, rtol=1e-8)
    reach = F.info.criterion <= 1e-8 * target
    assert reach.any() and np.allclose(res[reach], target[reach], rtol=1e-6)


def test_inputs_are_not_modified():
    freq, H, u, outs, ins, rng = _problem()
    w = rng.uniform(0.1, 2.0, (freq.size, 12))
    keep = (H.copy(), u.copy(), w.copy())
    tpa.identify_forces(FRF(freq, H, outs, ins), Operating(freq, u, outs).to_csd(), weights=w)
    assert np.array_equal(H, keep[0]) and np.array_equal(u, keep[1]) and np.array_equal(w, keep[2])


# --------------------------------------------------------------------------- issue 31 C1
def test_complex_weights_and_coherence_are_refused_naming_the_argument():
    """Issue 31 C1: a complex array was cast to its real part (weights 0 for
    ``1j``) with only a ComplexWarning; every maker refuses it by name."""
    f, lab = [1.0, 2.0, 3.0], ["a:+X", "b:+X"]
    cases = [
        ("values", lambda: LineWeights(f, lab, np.ones((3, 2)) * 1j)),
        ("coherence", lambda: weighting.from_coherence(np.full((3, 2), 0.5 + 0.1j), f, lab)),
        ("variance", lambda: weighting.from_variance(np.ones((3, 2)) * (1 + 1j), f, lab)),
        ("value", lambda: weighting.constant(np.array([1.0, 2j]), f, lab)),
        ("value['a:+X']", lambda: weighting.constant({"a:+X": 1j}, f, lab)),
        ("func(f)", lambda: weighting.from_callable(lambda x: x * 1j, f, lab)),
        ("weights", lambda: weighting.for_channels(np.ones((3, 2)) * 1j, lab, n_lines=3)),
        ("freq", lambda: LineWeights(np.array(f) * 1j, lab, np.ones((3, 2)))),
        ("the factor", lambda: LineWeights(f, lab, np.ones((3, 2))) * 2j),
        ("min_coherence", lambda: weighting.from_coherence(np.full((3, 2), 0.5), f, lab, min_coherence=0.1j)),
    ]
    for name, call in cases:
        with warnings.catch_warnings():
            warnings.simplefilter("error")          # no ComplexWarning on the way either
            with pytest.raises(ValueError, match=re.escape(name)):
                call()
    # a complex array whose imaginary parts are all 0 is its real part
    w = LineWeights(f, lab, np.ones((3, 2)) + 0j)
    assert w.values.dtype == float and np.all(w.values == 1.0)


def test_a_variance_whose_inverse_overflows_is_an_exact_channel():
    """Issue 31 C1: ``from_variance(1e-320)`` said "weights … inf is not
    finite"; such a variance claims an exact channel like 0: refused naming
    the variance (line, channel), or capped by ``min_variance``."""
    f, lab = [1.0, 2.0, 3.0], ["a:+X", "b:+X"]
    v = np.ones((3, 2))
    v[1, 1] = 1e-320
    with pytest.raises(ValueError, match=r"variance: line 1 \(2 Hz\), channel 'b:\+X'.*min_variance"):
        weighting.from_variance(v, f, lab)
    w = weighting.from_variance(v, f, lab, min_variance=1e-300)
    assert w.values[1, 1] == 1.0 / 1e-300 and np.all(np.isfinite(w.values))
    with pytest.raises(ValueError, match="min_variance"):
        weighting.from_variance(v, f, lab, min_variance=1e-320)
    # the smallest variance with a finite weight is accepted as it is
    v[1, 1] = weighting.MIN_VARIANCE
    assert np.isfinite(weighting.from_variance(v, f, lab).values).all()
    with pytest.raises(ValueError, match="n_averages"):
        weighting.from_coherence(np.full((3, 2), 0.5), f, lab, n_averages=10**400)
