"""Connector sweeps, analytic sensitivities and identification (Ch. 7.5):
sweeps equal coupling each variant, derivatives equal central finite
differences, the generated dataset's bushings are recovered."""

from __future__ import annotations

import numpy as np
import pytest

import fbsfast
from fbsfast import sensitivity as S
from fbsfast.datasets import road_noise
from fbsfast import identify
from conftest import rel_err

TRUE = {"stiffness.FRLI1": 1e6, "stiffness.FRLI2": 1e6, "stiffness.GUIL": 1e5}


@pytest.fixture(scope="module")
def ds():
    return road_noise("S")


def test_dataset_connections_are_what_the_tests_assume(ds):
    kinds = {c.name: type(c.connector).__name__ for c in ds.assembly().connections}
    assert kinds == {"FRLI1": "Spring", "FRLI2": "Spring", "GUIL": "Spring", "SARL": "Bushing"}


def test_sweep_equals_coupling_each_variant(ds):
    asm = ds.assembly()
    outs, ins = ds.compared_outputs, ds.compared_inputs
    variants = S.grid({"stiffness.FRLI1": [1e5, 1e6, 1e7], "loss_factor.GUIL": [0.0, 0.2],
                       "scale.SARL": [0.5, 2.0]})
    assert len(variants) == 12 and variants[1] == {"stiffness.FRLI1": 1e5, "loss_factor.GUIL": 0.0,
                                                   "scale.SARL": 2.0}
    for method in ("lu", "svd"):
        sw = asm.sweep(outs, ins, variants, method=method)
        assert sw.data.shape == (12, ds.freq.size, len(outs), len(ins))
        for i in (0, 5, 11):
            ref = S.apply(asm, variants[i]).couple(outs, ins).data
            assert rel_err(sw.data[i], ref) <= 1e-11
    # connector objects as variants, and a flexibility array for every pair
    m = ds.interface_dofs
    sw = asm.sweep(outs, ins, [{"FRLI2": fbsfast.Spring(3e5)}, {"GUIL": fbsfast.Rigid()}])
    ref = asm.replace(connectors={"FRLI2": fbsfast.Spring(3e5)}).couple(outs, ins).data
    assert rel_err(sw.data[0], ref) <= 1e-11
    ref = asm.replace(connectors={"GUIL": fbsfast.Rigid()}).couple(outs, ins).data
    assert rel_err(sw.data[1], ref) <= 1e-11
    G = np.full((2, m), 1e-6, complex)
    G[1] *= 3
    sw = asm.sweep(outs, ins, G)
    every = {c.name: fbsfast.Spring(1 / G[1, 0].real) for c in asm.connections}
    assert rel_err(sw.data[1], asm.replace(connectors=every).couple(outs, ins).data) <= 1e-11
    full = np.broadcast_to(np.eye(m) * 1e-6, (2, ds.freq.size, m, m)).astype(complex)
    assert rel_err(asm.sweep(outs, ins, full).data[0], asm.sweep(outs, ins, G[:1]).data[0]) <= 1e-12


def test_sweep_level_and_frf(ds):
    asm = ds.assembly()
    sw = asm.sweep(["B/mic:reri:S"], ds.compared_inputs, S.grid({"stiffness.GUIL": [1e4, 1e5, 1e6]}))
    f = sw.frf(1)
    assert f.outputs == ("B/mic:reri:S",) and f.data.shape == (ds.freq.size, 1, 2)
    L = sw.level_db((20, 200))
    sel = (ds.freq >= 20) & (ds.freq <= 200)
    ref = 20 * np.log10(np.sqrt(np.mean(np.abs(sw.data[:, sel]) ** 2, axis=1)))
    assert np.allclose(L, ref)


NAMES = ["stiffness.FRLI1", "stiffness.GUIL.X", "loss_factor.FRLI2", "scale.SARL", "damping.A"]


def test_sensitivities_equal_central_differences(ds):
    models = {"A": ds.models["A_modal"]}
    asm = S.apply(ds.assembly(), {"loss_factor.FRLI2": 0.05})  # a loss factor > 0 to difference around
    outs, ins = ds.compared_outputs, ds.compared_inputs
    sen = asm.sensitivity(outs, ins, NAMES, models=models)
    assert rel_err(sen.frf.data, asm.couple(outs, ins).data) <= 1e-12
    assert list(sen.values) == [1e6, 1e5, 0.05, 1.0, 0.025]
    for n, name in enumerate(NAMES):
        v = sen.values[n]
        h = 1e-5 * v
        up = S.apply(asm, {name: v + h}, models=models).couple(outs, ins).data
        dn = S.apply(asm, {name: v - h}, models=models).couple(outs, ins).data
        fd = (up - dn) / (2 * h)
        err = np.linalg.norm(fd - sen.derivatives[n]) / np.linalg.norm(fd)
        assert err <= 1e-6, (name, err)
    # log-derivatives and the dB level over a band
    lg = asm.sensitivity(outs, ins, NAMES[:2], log=True)
    assert rel_err(lg.derivatives[0], sen.derivatives[0] * 1e6) <= 1e-12
    band = (30.0, 250.0)
    dL = sen.d_band_level_db(band)
    for n in (0, 4):
        v, h = sen.values[n], 1e-5 * sen.values[n]
        lv = [S.apply(asm, {NAMES[n]: x}, models=models).sensitivity(outs, ins, [NAMES[n]], models=models)
              .band_level_db(band) for x in (v + h, v - h)]
        assert np.max(np.abs((lv[0] - lv[1]) / (2 * h) - dL[n])) <= 1e-6 * np.max(np.abs(dL[n])) + 1e-12


def test_identify_recovers_the_bushings_noiseless(ds, tmp_path):
    start = {k: v * f for (k, v), f in zip(TRUE.items(), (10.0, 0.1, 10.0))}
    r = identify(ds.assembly(), ds.exact, start)
    for k, v in TRUE.items():
        assert abs(r.values[k] / v - 1) < 0.01, (k, r.values[k])
        lo, hi = r.ci95[k]
        assert lo <= r.values[k] <= hi
    assert r.rms_db[1] < 1e-3 < r.rms_db[0] and r.success and r.searched == 1024
    assert r.history[-1] <= r.history[0]
    before, after = r.target_function(modulus="db")  # eq. 5.10's FRF term, Ch. 5.1.3
    assert float(after) < 1e-6 < float(before)
    fig_path = tmp_path / "ident.png"
    r.plot(fig_path)
    assert fig_path.stat().st_size > 10_000
    # with the modal damping of the suspension as well, from the given start only on a band
    start2 = {**{k: v * 3 for k, v in TRUE.items()}, "damping.A": 0.04}
    r = identify(ds.assembly(), ds.exact, start2, models={"A": ds.models["A_modal"]}, band=(5.0, 400.0))
    assert abs(r.values["damping.A"] / 0.025 - 1) < 0.01
    for k, v in TRUE.items():
        assert abs(r.values[k] / v - 1) < 0.01


@pytest.mark.parametrize("seed", [0, 1, 3])
def test_identify_with_noise_within_stated_tolerance(seed):
    """2 % measurement noise on both components' FRFs (and their reciprocity):
    the fit reaches the misfit's global minimum (the one found from the true
    values), and the bushings come back within 10 % (measured: the stiff
    links within 2 %, the soft guiding link within 6 %; the rest is the
    noise's bias, not the optimiser)."""
    ds = road_noise("S", noise=0.02, seed=seed)
    start = {k: v * f for (k, v), f in zip(TRUE.items(), (0.1, 10.0, 10.0))}
    r = identify(ds.assembly(), ds.exact, start)
    for k, v in TRUE.items():
        assert abs(r.values[k] / v - 1) < 0.10, (k, r.values[k])
    from_truth = identify(ds.assembly(), ds.exact, TRUE, multi_start=0)
    assert r.cost <= from_truth.cost * (1 + 1e-3)  # the same basin (a wrong one costs 2.5x here)


def test_identify_from_given_start_only_can_stall(ds):
    """Without the global search the misfit's local minima show (why it is on)."""
    start = {k: v * f for (k, v), f in zip(TRUE.items(), (10.0, 0.1, 10.0))}
    r = identify(ds.assembly(), ds.exact, start, multi_start=0)
    assert r.searched == 0 and len(r.starts) == 1
    assert max(abs(r.values[k] / v - 1) for k, v in TRUE.items()) > 0.05


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"start": {"stiffness.FRLX1": 1e6}}, "matches no connection.*stiffness.FRLI1"),
        ({"start": {"stiffness.SARL": 1e6}}, "is a Bushing.*scale.SARL"),
        ({"start": {"damping.B": 0.02}}, "give the component's ModalModel"),
        ({"start": {"stiffness.GUIL": 1e5}, "bounds": {"stiffness.GUIL": (1e6, 1e7)}}, "outside its bounds"),
        ({"start": {"stiffness.GUIL": 1e5}, "bounds": {"stiffness.FRLI1": (1e5, 1e7)}}, "not a parameter"),
        ({"start": {"stiffness.GUIL": -1.0}}, "must be > 0"),
        ({"start": {"stiffness.GUIL": 1e5, "stiffness.GUIL.X": 1e5}}, "set the same pair"),
        ({"start": {}}, "names no parameter"),
    ],
)
def test_identify_bad_input(ds, kwargs, match):
    with pytest.raises(ValueError, match=match):
        identify(ds.assembly(), ds.exact, **kwargs)


def test_validation_on_other_lines_is_an_error(ds):
    v = ds.exact
    shifted = fbsfast.FRF(v.freq + 0.3 * (v.freq[1] - v.freq[0]), v.data, v.outputs, v.inputs)
    with pytest.raises(ValueError, match=r"validation line 0 .* is not a line of the assembly"):
        identify(ds.assembly(), shifted, {"stiffness.GUIL": 1e5})
    # a subset of the lines is fine
    sub = v.lines(slice(10, 200))
    r = identify(ds.assembly(), sub, {"stiffness.GUIL": 2e5}, multi_start=0)
    assert abs(r.values["stiffness.GUIL"] / 1e5 - 1) < 0.01
    with pytest.raises(ValueError, match="unknown output"):
        identify(ds.assembly(), fbsfast.FRF(v.freq, v.data[:, :1], ["B/nothing:+Z"], v.inputs),
                 {"stiffness.GUIL": 1e5})


def test_sweep_bad_input(ds):
    asm = ds.assembly()
    outs, ins = ds.compared_outputs, ds.compared_inputs
    with pytest.raises(ValueError, match="variant 1: parameter 'stiffness.NOPE' matches no connection"):
        asm.sweep(outs, ins, [{"stiffness.GUIL": 1e5}, {"stiffness.NOPE": 1.0}])
    with pytest.raises(ValueError, match="interface_flexibility has shape"):
        asm.sweep(outs, ins, np.zeros((3, 5)))
    G = np.full((2, ds.interface_dofs), 1e-6, complex)
    G[1, 3] = np.nan
    with pytest.raises(ValueError, match=r"not finite at index \(1, 3\)"):
        asm.sweep(outs, ins, G)
    with pytest.raises(ValueError, match="no connection 'GUILL'"):
        asm.sweep(outs, ins, [{"GUILL": fbsfast.Spring(1.0)}])


def test_apply_sets_values_and_sweeps_reject_damping(ds):
    asm = ds.assembly()
    outs, ins = ds.compared_outputs, ds.compared_inputs
    twice = S.apply(S.apply(asm, {"scale.SARL": 2.0}), {"scale.SARL": 3.0})
    once = S.apply(asm, {"scale.SARL": 3.0})
    assert rel_err(twice.couple(outs, ins).data, once.couple(outs, ins).data) <= 1e-13
    assert twice.sensitivity(outs, ins, ["scale.SARL"]).values[0] == 3.0
    with pytest.raises(ValueError, match="variant 0: a sweep varies connectors only"):
        asm.sweep(outs, ins, [{"damping.A": 0.03}])


def test_sweep_with_a_full_matrix_connector_when_lines_equal_pairs(ds):
    """A frequency-independent full-matrix variant is not read as one value
    per pair and line, even when the line count equals the pair count."""
    sub = ds.assembly()
    lines = slice(0, ds.interface_dofs)  # 12 lines for 12 pairs
    asm = sub.replace(substructures={n: s.frf.lines(lines) for n, s in sub._subs.items()},
                      connectors={c.name: c.connector.restrict(lines) for c in sub.connections})
    K = np.array([[1e6, 2e5, 0], [2e5, 1e6, 1e5], [0, 1e5, 5e5]], complex)
    outs, ins = ds.compared_outputs, ds.compared_inputs
    sw = asm.sweep(outs, ins, [{"FRLI1": fbsfast.Spring(K)}, {"FRLI1": fbsfast.Spring(2 * K)}])
    ref = asm.replace(connectors={"FRLI1": fbsfast.Spring(2 * K)}).couple(outs, ins).data
    assert rel_err(sw.data[1], ref) <= 1e-11
    with pytest.raises(ValueError, match="ambiguous"):
        asm.sweep(outs, ins, np.zeros((2, 12, 12)))


def test_link_damper_and_mass_parameters_equal_central_differences(ds):
    """``damper.C`` and ``mass.C`` (the ``iω∂C`` and ``−ω²∂M`` terms of
    eq. 20 of seed 001) beside stiffness and loss factor."""
    asm = S.apply(ds.assembly(), {"damper.FRLI1": 40.0, "mass.GUIL": 0.3, "damper.GUIL.X": 12.0})
    conn = {c.name: c.connector for c in asm.connections}
    assert isinstance(conn["FRLI1"], fbsfast.Spring)
    # the Spring's stiffness per line is k(1 + iη) + iωc − ω²m
    w = 2 * np.pi * asm.freq
    K = conn["GUIL"].stiffness(asm.freq, ["a:+X", "a:+Y", "a:+Z"])
    k = np.asarray(conn["GUIL"].k)[0]
    assert np.allclose(K[:, 0], k + 1j * w * 12.0 - w**2 * 0.3)
    assert np.allclose(K[:, 1], k - w**2 * 0.3)
    outs, ins = ds.compared_outputs, ds.compared_inputs
    names = ["damper.FRLI1", "mass.GUIL", "damper.GUIL.X", "stiffness.FRLI1"]
    sen = asm.sensitivity(outs, ins, names)
    assert list(sen.values) == [40.0, 0.3, 12.0, 1e6]
    for n, name in enumerate(names):
        v = sen.values[n]
        h = 1e-5 * v
        up = S.apply(asm, {name: v + h}).couple(outs, ins).data
        dn = S.apply(asm, {name: v - h}).couple(outs, ins).data
        fd = (up - dn) / (2 * h)
        assert np.linalg.norm(fd) > 0
        assert np.linalg.norm(fd - sen.derivatives[n]) / np.linalg.norm(fd) <= 1e-6, name
    # a sweep over the damper equals coupling each variant
    sw = asm.sweep(outs, ins, S.grid({"damper.FRLI1": [0.0, 100.0]}))
    ref = S.apply(asm, {"damper.FRLI1": 100.0}).couple(outs, ins).data
    assert rel_err(sw.data[1], ref) <= 1e-11
    with pytest.raises(ValueError, match="must be >= 0"):
        S.apply(asm, {"mass.GUIL": -1.0})


def test_identify_recovers_a_link_damper(ds):
    """``identify`` with a ``damper.C`` parameter beside a stiffness: the
    validation test is the assembly with the true damper; start 3x off."""
    asm0 = S.apply(ds.assembly(), {"damper.FRLI1": 1.0})
    truth = S.apply(asm0, {"damper.FRLI1": 300.0})
    outs, ins = ds.compared_outputs, ds.compared_inputs
    validation = truth.couple(outs, ins)
    fit = identify(asm0, validation, {"damper.FRLI1": 900.0, "stiffness.GUIL": 3e5}, band=(5.0, 400.0),
                   multi_start=0)
    assert abs(fit.values["damper.FRLI1"] / 300.0 - 1) < 1e-3, fit.values
    assert abs(fit.values["stiffness.GUIL"] / 1e5 - 1) < 1e-3, fit.values


def test_sweep_repr_summarises():
    import numpy as np
    from fbsfast.coupling.sensitivity import Sweep

    sw = Sweep(np.linspace(1, 500, 4096), np.zeros((3, 4096, 2, 1), complex), ("a:+X", "b:+X"), ("c:+X",), [{}] * 3)
    assert repr(sw) == "Sweep(3 variants, 4096 lines 1–500 Hz, 2 outputs × 1 inputs, receptance)"


@pytest.mark.parametrize("s", [1e-300, 1e-200, 1e200, 1e300])
def test_levels_and_level_derivatives_hold_at_any_scale(s):
    # issue 31: the band levels squared |Y| (inf/NaN at 1e300, -inf dB at 1e-300)
    rng = np.random.default_rng(3)
    freq = np.linspace(10.0, 100.0, 40)
    c = lambda *sh: rng.standard_normal(sh) + 1j * rng.standard_normal(sh)  # noqa: E731
    Y, dY = c(40, 2, 3), c(2, 40, 2, 3)
    outs, ins = ["o0:+X", "o1:+X"], ["i0:+X", "i1:+X", "i2:+X"]
    ref = S.Sensitivity(fbsfast.FRF(freq, Y, outs, ins), ["a", "b"], np.ones(2), dY)
    sc = S.Sensitivity(fbsfast.FRF(freq, Y * s, outs, ins), ["a", "b"], np.ones(2), dY * s)
    db = 20 * np.log10(s)
    assert np.allclose(sc.band_level_db((20, 80)) - db, ref.band_level_db((20, 80)), rtol=0, atol=1e-10)
    d0 = ref.d_band_level_db((20, 80))
    assert np.all(np.isfinite(sc.d_band_level_db((20, 80))))
    assert np.max(np.abs(sc.d_band_level_db((20, 80)) - d0)) <= 1e-12 * np.max(np.abs(d0))
    # the derivative at another scale than Y: ∂Y/∂θ of a parameter in other units
    mixed = S.Sensitivity(fbsfast.FRF(freq, Y * s, outs, ins), ["a", "b"], np.ones(2), dY)
    assert np.max(np.abs(mixed.d_band_level_db() * s - ref.d_band_level_db())) <= 1e-12 * np.max(
        np.abs(ref.d_band_level_db()))
    sw0 = S.Sweep(freq, Y[None], tuple(outs), tuple(ins), [{}])
    sw = S.Sweep(freq, Y[None] * s, tuple(outs), tuple(ins), [{}])
    assert np.allclose(sw.level_db() - db, sw0.level_db(), rtol=0, atol=1e-10)
