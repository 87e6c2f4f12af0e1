"""Data-quality checks (:mod:`fbsfast.quality`) against independent formulas
and planted faults: passivity against ``Y_h = ω² H C Hᴴ`` of an exact
``M, C, K`` model (a reversed driving-point sensor and an active damper
planted), reciprocity pairs against numpy FRAC (a sign, a level and a
mislabelled channel planted), coherence screening against scipy's
coherence (a noisy channel planted), the interface completeness criterion
on the road-noise generator against a numpy prediction (a connection left
out of the interface planted), the rigid-body check of VPT sensors against
rigid motion built from positions (a sign flip and a misplaced sensor
planted); every figure drawn headless."""

from __future__ import annotations

import re

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
import scipy.signal

from fbsfast import FRF, TimeData, VPT, Channels, VirtualPoint, measure, quality, tpa
from fbsfast.datasets import road_noise
from fbsfast.models.examples import chain, receptance

FREQ = np.linspace(1.0, 60.0, 300)
LABELS = [f"n{i}:+X" for i in range(6)]


@pytest.fixture(scope="module")
def model():
    M, C, K = chain(6, stiffness=2e4, damping=3.0, seed=2)
    return M, C, K, receptance(M, C, K, FREQ)


def frf(H, quantity="receptance"):
    return FRF(FREQ, H, LABELS, LABELS, quantity)


# ------------------------------------------------------------------ passivity


def test_an_exact_damped_model_is_passive_with_the_closed_form_eigenvalues(model):
    M, C, K, H = model
    rep = quality.passivity(frf(H))
    assert rep.ok and rep.offending_lines.size == 0
    assert all(v == "passive" for v in rep.verdict.values())
    w = 2 * np.pi * FREQ[:, None, None]
    Yh = w**2 * H @ C @ H.conj().transpose(0, 2, 1)       # ω² Z⁻¹ C Z⁻ᴴ
    ref = np.linalg.eigvalsh(Yh)[:, 0]
    scale = np.linalg.norm(1j * w * H, ord=2, axis=(1, 2))
    assert np.max(np.abs(rep.min_eigenvalue - ref) / scale) < 1e-12
    # the same mobility from an accelerance and from a mobility
    for q, factor in (("mobility", 1j * w), ("accelerance", (1j * w) ** 2)):
        other = quality.passivity(frf(H * factor, q))
        assert np.max(np.abs(other.min_eigenvalue - rep.min_eigenvalue) / scale) < 1e-12
    assert "passive on all 300 lines" in rep.summary()


def test_a_reversed_driving_point_sensor_is_found(model):
    *_, H = model
    bad = H.copy()
    bad[:, 3, :] *= -1                                    # the sensor at n3 mounted reversed
    rep = quality.passivity(frf(bad))
    assert not rep.ok and rep.offending_lines.size == FREQ.size
    assert np.all(rep.driving_point[:, 3] < 0) and rep.dof_passive[:, [0, 1, 2, 4, 5]].all()
    assert rep.verdict["n3:+X"] == "non-passive"
    # one driving point alone
    one = quality.passivity(frf(bad), ["n3:+X"])
    assert not one.passive.any() and one.verdict == {"n3:+X": "non-passive"}
    assert quality.passivity(frf(bad), ["n1:+X", "n2:+X"]).ok


def test_an_active_damper_breaks_passivity_where_the_closed_form_says(model):
    """A negative dashpot between n1 and n2 (an active element): ``Y_h = ω²
    H C Hᴴ`` with an indefinite ``C``; the lines reported non-passive are
    those where its smallest eigenvalue is negative."""
    M, C, K, _ = model
    C2 = C.copy()
    C2[1:3, 1:3] -= 8.0 * np.array([[1.0, -1.0], [-1.0, 1.0]])
    H2 = receptance(M, C2, K, FREQ)
    rep = quality.passivity(frf(H2))
    w = 2 * np.pi * FREQ[:, None, None]
    lam = np.linalg.eigvalsh(w**2 * H2 @ C2 @ H2.conj().transpose(0, 2, 1))[:, 0]
    scale = np.linalg.norm(1j * w * H2, ord=2, axis=(1, 2))
    expected = lam / scale < -quality.PASSIVITY_RTOL
    assert expected.sum() > 10
    assert np.array_equal(~rep.passive, expected)
    assert set(rep.worst_dof[~rep.passive]) <= set(LABELS)
    assert "not passive" in rep.summary()


def test_passivity_bad_input(model):
    *_, H = model
    with pytest.raises(ValueError, match="ratio"):
        quality.passivity(frf(H, "ratio"))
    with pytest.raises(ValueError, match="no DoF that is both"):
        quality.passivity(FRF(FREQ, H[:, :3, 3:], LABELS[:3], LABELS[3:]))
    with pytest.raises(ValueError, match="'n9:\\+X' is not both an output and an input"):
        quality.passivity(frf(H), ["n9:+X"])
    with pytest.raises(ValueError, match="0 Hz"):
        quality.passivity(FRF(np.r_[0.0, FREQ[1:]], H, LABELS, LABELS, "accelerance"))
    with pytest.raises(ValueError, match="must be an fbsfast.FRF"):
        quality.passivity(H)
    with pytest.raises(ValueError, match="dofs is empty"):            # was an IndexError
        quality.passivity(frf(H), [])
    bad = H.copy()
    bad[7, 2, 3] = np.nan                                              # was "Eigenvalues did not converge"
    with pytest.raises(ValueError, match=re.escape(f"frf is not finite at line 7 ({FREQ[7]:g} Hz), "
                                                   f"output {LABELS[2]}, input {LABELS[3]}: (nan+0j)")):
        quality.passivity(frf(bad))
    # an entry outside the DoFs checked is not read
    assert quality.passivity(frf(bad), [LABELS[0], LABELS[1]]).passive.all()


# ------------------------------------------------------------------ reciprocity


def numpy_frac(a, b):
    return np.abs(np.sum(a.conj() * b)) ** 2 / (np.sum(np.abs(a) ** 2) * np.sum(np.abs(b) ** 2))


def test_reciprocity_pairs_with_planted_faults(model):
    *_, H = model
    bad = H.copy()
    bad[:, 2, 4] *= -1                 # a reversed hammer direction in one measurement
    bad[:, 1, 5] *= 1.5                # a sensitivity error: +3.5 dB
    bad[:, 0, 3] = H[:, 0, 2]          # a mislabelled measurement
    rep = quality.reciprocity_check(frf(bad))
    assert len(rep.pairs) == 15
    v = dict(zip(rep.pairs, rep.verdict[0]))
    assert v[("n2:+X", "n4:+X")] == "opposite sign"
    assert v[("n1:+X", "n5:+X")] == "level mismatch"
    assert v[("n0:+X", "n3:+X")] == "not reciprocal"
    assert sum(x == "reciprocal" for x in v.values()) == 12
    for p, (a, b) in enumerate(rep.pairs):
        i, j = LABELS.index(a), LABELS.index(b)
        x, y = bad[:, i, j], bad[:, j, i]
        assert abs(rep.frac[0, p] - numpy_frac(x, y)) < 1e-12
        assert abs(rep.level_db[0, p] - 10 * np.log10(np.sum(np.abs(x) ** 2) / np.sum(np.abs(y) ** 2))) < 1e-10
    assert rep.correlation[0, rep.pairs.index(("n2:+X", "n4:+X"))] < -0.999
    assert abs(rep.level_db[0, rep.pairs.index(("n1:+X", "n5:+X"))] - 20 * np.log10(1.5)) < 1e-10
    assert {p for p, _ in rep.failed()} == {("n2:+X", "n4:+X"), ("n1:+X", "n5:+X"), ("n0:+X", "n3:+X")}
    banded = quality.reciprocity_check(frf(bad), bands=[1.0, 20.0, 60.1])
    assert banded.frac.shape == (2, 15) and banded.line_level_db.shape == (FREQ.size, 15)
    assert "12 of 15 pairs reciprocal" in rep.summary()
    # the exact model: every pair reciprocal, FRAC 1
    clean = quality.reciprocity_check(frf(H))
    assert np.all(clean.verdict == "reciprocal") and np.abs(clean.frac - 1).max() < 1e-12


def test_reciprocity_bad_input(model):
    *_, H = model
    with pytest.raises(ValueError, match="'n9:\\+X' is not both"):
        quality.reciprocity_check(frf(H), [("n0:+X", "n9:+X")])
    with pytest.raises(ValueError, match="driving point"):
        quality.reciprocity_check(frf(H), [("n0:+X", "n0:+X")])
    with pytest.raises(ValueError, match="no line in the band"):
        quality.reciprocity_check(frf(H), bands=[100.0, 200.0])
    with pytest.raises(ValueError, match="no reciprocal pair"):
        quality.reciprocity_check(FRF(FREQ, H[:, :1, :1], LABELS[:1], LABELS[:1]))
    bad = H.copy()
    bad[4, 1, 0] = np.inf                       # was a silent "level mismatch" verdict on that pair
    with pytest.raises(ValueError, match=re.escape(f"frf is not finite at line 4 ({FREQ[4]:g} Hz), output "
                                                   f"{LABELS[1]}, input {LABELS[0]}: (inf+0j)")):
        quality.reciprocity_check(frf(bad))


# ------------------------------------------------------------------ coherence screening


@pytest.fixture(scope="module")
def measured():
    """One force, three accelerometers through short filters; the third has
    noise 10 dB above its signal."""
    g = np.random.default_rng(3)
    fs, n = 512.0, 512 * 64
    x = g.standard_normal(n)
    y = np.stack([np.convolve(x, g.standard_normal(6) * 0.5 ** np.arange(6))[:n] for _ in range(3)])
    y[0] += 0.01 * g.standard_normal(n)
    y[1] += 0.01 * g.standard_normal(n)
    y[2] += 3.0 * y[2].std() * g.standard_normal(n)
    td = TimeData(np.vstack([x, y]), ["hammer:+Z", "a1:+Z", "a2:+Z", "a3:+Z"], fs,
                  quantities=["force", "acceleration", "acceleration", "acceleration"])
    return measure.frf(td, ["hammer:+Z"], nperseg=512), np.vstack([x, y]), fs


def test_coherence_screen_finds_the_noisy_channel(measured):
    m, raw, fs = measured
    rep = quality.coherence_screen(m, threshold=0.9)
    assert rep.failed() == ["a3:+Z"]
    assert list(rep.response_verdict) == ["ok", "ok", "low coherence"]
    # against scipy's coherence of the same record (one reference: ordinary = multiple)
    for i in range(3):
        _, c = scipy.signal.coherence(raw[0], raw[i + 1], fs, nperseg=512)
        assert abs(rep.fraction_multiple[i] - np.mean(c < 0.9)) < 1e-12
        assert np.array_equal(rep.low[:, i, 0], c < 0.9)
    assert rep.low_lines("a3:+Z").size == int(rep.low_multiple[:, 2].sum())
    band = quality.coherence_screen(m, threshold=0.9, band=(50.0, 100.0))
    assert band.lines.size == np.count_nonzero((m.frequencies >= 50) & (m.frequencies <= 100))
    with pytest.raises(ValueError, match="threshold"):
        quality.coherence_screen(m, threshold=1.5)
    with pytest.raises(ValueError, match="no line"):
        quality.coherence_screen(m, band=(1000.0, 2000.0))
    with pytest.raises(ValueError, match="MeasuredFRF"):
        quality.coherence_screen(m.frf)


# ------------------------------------------------------------------ interface completeness


@pytest.fixture(scope="module")
def ds():
    return road_noise("S", seed=3)


@pytest.fixture(scope="module")
def run(ds):
    return ds.operating(n_cases=5, seed=1)


def test_icc_of_the_complete_interface_is_one(ds, run):
    F = tpa.blocked_forces(ds.assembly(), run.responses_exact, run.interface, indicators=run.indicators)
    rep = quality.interface_completeness(F, ds.assembly(), run.responses_exact, run.validation)
    assert rep.complete.all() and rep.icc.min() > 1 - 1e-10
    assert np.abs(rep.error_db).max() < 1e-6 and all(v == "ok" for v in rep.channel_verdict)
    with pytest.raises(ValueError, match="is an indicator of the inversion"):
        quality.interface_completeness(F, ds.assembly(), run.responses_exact, run.indicators[:2])


def test_icc_finds_a_connection_left_out_of_the_interface(ds, run):
    """The first connection's three DoFs left out: the ICC against a numpy
    prediction ``Y[v, b'] Y[ind, b']⁺ u_ind``, and below the limit where
    the missing connection carries load."""
    part = run.interface[3:]
    F = tpa.blocked_forces(ds.assembly(), run.responses_exact, part, indicators=run.indicators)
    rep = quality.interface_completeness(F, ds.assembly(), run.responses_exact, run.validation)
    asm = ds.assembly()
    f = np.linalg.pinv(asm.couple(run.indicators, part).data) @ run.responses_exact.sel(run.indicators).data
    pred = asm.couple(run.validation, part).data @ f
    meas = run.responses_exact.sel(run.validation).data
    a, b = pred.reshape(pred.shape[0], -1), meas.reshape(meas.shape[0], -1)
    icc = np.abs(np.sum(a.conj() * b, 1)) ** 2 / (np.sum(np.abs(a) ** 2, 1) * np.sum(np.abs(b) ** 2, 1))
    assert np.max(np.abs(rep.icc - icc)) < 1e-8
    assert rep.incomplete_lines.size > 50
    assert rep.icc.min() < 0.5
    assert "complete on" in rep.summary()
    fig = rep.plot(close=True)
    assert fig.axes[0].get_ylabel() == "ICC"


# ------------------------------------------------------------------ rigid-body check of VPT sensors


def rotation(g):
    q, r = np.linalg.qr(g.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.fixture
def rig():
    """A VP with rotated axes and four triaxial sensors 5 cm around it; the
    rigid motion (translation ``t``, rotation ``θ``, global frame) of 24
    lines × 5 inputs; each channel reads ``eᵀ(t + θ × (p − o))`` at its true
    position and direction."""
    g = np.random.default_rng(8)
    origin = np.array([0.2, -0.1, 0.3])
    pts = origin + 0.05 * g.standard_normal((4, 3))
    labels, pos, dirs = [], [], []
    for s, p in enumerate(pts):
        for d, e in zip("XYZ", rotation(g)):         # each sensor in its own orientation
            labels.append(f"S{s}:+{d}")
            pos.append(p)
            dirs.append(e)
    pos, dirs = np.array(pos), np.array(dirs)
    t = g.standard_normal((24, 3, 5)) + 1j * g.standard_normal((24, 3, 5))
    th = 20 * (g.standard_normal((24, 3, 5)) + 1j * g.standard_normal((24, 3, 5)))

    def read(p, e):
        return np.einsum("c,kcj->kj", e, t + np.cross(th, (p - origin)[None, :, None], axis=1))

    ch = Channels(tuple(labels), pos, dirs, ("A",) * 12)
    V = VPT(ch, ch, VirtualPoint("VP", origin, axes=rotation(g), group="A"))
    Y = np.stack([read(p, e) for p, e in zip(pos, dirs)], axis=1)
    return V, Y, read, pos, dirs, labels


def test_rigid_data_passes(rig):
    V, Y, *_ = rig
    rep = quality.rigid_body_check(V, Y)
    assert all(v == "ok" for v in rep.verdict) and rep.overall.max() < 1e-12
    assert rep.points == ("VP",) * 12


def test_a_sign_flip_and_a_misplaced_sensor_are_found(rig):
    V, Y, read, pos, dirs, labels = rig
    bad = Y.copy()
    bad[:, 4] *= -1                                            # S1:+Y mounted reversed
    bad[:, 7] = read(pos[7] + np.array([0.0, 0.02, -0.01]), dirs[7])  # S2:+Y 2.2 cm from where the table says
    rep = quality.rigid_body_check(V, FRF(np.arange(1.0, 25.0), bad, labels, [f"I{j}:S" for j in range(5)],
                                          "ratio"))
    verdict = dict(rep.faulty())
    assert verdict == {"S1:+Y": "sign flip", "S2:+Y": "misplaced or misoriented"}, rep.summary()
    assert rep.correlation[4] < -0.999 and rep.flipped_residual[4] < 1e-10
    good = [i for i in range(12) if i not in (4, 7)]
    assert rep.overall[good].max() < 1e-10          # judged against the good channels only
    assert rep.residual.shape == (24, 12)


def test_rigid_body_check_on_the_fe_block():
    """The FE rod of ``test_vpt`` with its three stiff arms (flexible, 10–1500
    Hz), the VP's nine channels: clean, within 1e-5 of a rigid body; one
    sensor reversed, found alone; one position off by 1.5 cm in the table:
    found, with the one channel this little redundancy (three triaxial
    sensors nearly in one plane) cannot tell it from."""
    from test_vpt import FREQ as F_FE, OFF_A, TRANS, block_tables, build

    A, _, _, tip = build("a", 0.0, 0.5, 10, OFF_A, 0.01, 0)
    ch, labels = block_tables("a")
    inputs = labels + [f"{tip}:{d}" for d in TRANS]
    Y = A.frf(F_FE, labels, inputs)
    V = VPT(ch, ch, VirtualPoint("VP", [0.5, 0.0, 0.0]))
    clean = quality.rigid_body_check(V, Y)
    assert all(v == "ok" for v in clean.verdict) and clean.overall.max() < 1e-5
    flipped = Y.data.copy()
    flipped[:, 4] *= -1
    rep = quality.rigid_body_check(V, FRF(F_FE, flipped, labels, inputs))
    assert rep.faulty() == [("aP1:+Y", "sign flip")]
    pos = ch.positions.copy()
    pos[7] += [0.0, 0.0, 0.015]
    moved = Channels(ch.labels, pos, ch.directions, ch.groups)
    rep = quality.rigid_body_check(VPT(moved, moved, VirtualPoint("VP", [0.5, 0.0, 0.0])), Y)
    suspects = dict(rep.faulty())
    assert suspects.get("aP2:+Y") == "misplaced or misoriented" and len(suspects) == 2, rep.summary()


def test_rigid_body_check_bad_input(rig):
    V, Y, *_ = rig
    with pytest.raises(ValueError, match=r"\(n_lines, 12 channels, n_inputs\)"):
        quality.rigid_body_check(V, Y[:, :5])
    with pytest.raises(ValueError, match="not an output of frf"):
        quality.rigid_body_check(V, FRF(np.arange(1.0, 25.0), Y[:, :11], [f"S{i}:+X" for i in range(11)],
                                        [f"I{j}:S" for j in range(5)], "ratio"))
    with pytest.raises(ValueError, match="must be an fbsfast.VPT"):
        quality.rigid_body_check(None, Y)
    # seven channels on three sensors: enough for the VPT, not to leave S2:+X out and still fix the motion
    seven = Channels(V.channels.labels[:7], V.channels.positions[:7], V.channels.directions[:7], ("A",) * 7)
    with pytest.raises(ValueError, match="without channel 'S2:\\+X' the other channels do not determine its 6"):
        quality.rigid_body_check(VPT(seven, seven, V.points[0]), Y[:, :7])


# ------------------------------------------------------------------ figures


def test_every_report_draws_headless(model, measured, rig, tmp_path):
    *_, H = model
    V, Y, *_ = rig
    reports = {
        "passivity": quality.passivity(frf(H)),
        "reciprocity": quality.reciprocity_check(frf(H)),
        "coherence": quality.coherence_screen(measured[0]),
        "rigid": quality.rigid_body_check(V, Y),
    }
    for name, rep in reports.items():
        fig = rep.plot(path=tmp_path / f"{name}.png", close=True)
        assert (tmp_path / f"{name}.png").stat().st_size > 0
        assert fig.axes[0].get_ylabel() or fig.axes[0].get_xlabel()
