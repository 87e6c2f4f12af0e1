"""Component TPA at the edges: data in any units (1e-310 … 1e300), λ = 0 on
a rank-deficient line, every documented keyword on every entry point, and
parameter values that are not numbers (issue 31, B1–B6).

The reference of a scaled problem is the same problem at unit scale: the
forces ``f = H⁺ u`` do not change when ``H`` and ``u`` are multiplied by
the same factor, and each regularisation choice (GCV, L-curve,
discrepancy) is a property of the shape of its curve, not of the units."""

from __future__ import annotations

import numpy as np
import pytest

from fbsfast import FRF, Operating, tpa
from fbsfast.app.cli import main
from test_jobs_tpa import example, write_data

OUTS = [f"o{i}:+Z" for i in range(6)]
INS = [f"b{i}:+Z" for i in range(3)]
FREQ = np.arange(1, 9) * 10.0
CHOICES = [("pinv", None), ("tsvd", "gcv"), ("tsvd", "lcurve"), ("tsvd", "discrepancy"),
           ("tikhonov", "gcv"), ("tikhonov", "lcurve"), ("tikhonov", "discrepancy")]


def setup():
    """The issue's reproducer: 8 lines, 6 indicators, 3 forces, 2 cases."""
    g = np.random.default_rng(0)

    def c(*s):
        return g.standard_normal(s) + 1j * g.standard_normal(s)

    return c(8, 6, 3), c(8, 3, 2)


def noisy(H, F, level=0.05):
    """Responses with noise (so the choice has something to choose)."""
    g = np.random.default_rng(1)
    u = H @ F
    return u + level * np.abs(u).mean() * (g.standard_normal(u.shape) + 1j * g.standard_normal(u.shape))


def solve(H, u, method, choice, **kw):
    if method == "pinv":
        return tpa.blocked_forces(FRF(FREQ, H, OUTS, INS), Operating(FREQ, u, OUTS), **kw)
    if choice == "discrepancy" and "noise" not in kw:
        kw.setdefault("relative_noise", 0.05)
    return tpa.blocked_forces(FRF(FREQ, H, OUTS, INS), Operating(FREQ, u, OUTS), method=method, choice=choice, **kw)


def unscaled(x, scale):
    """``x / scale`` part by part (numpy's complex division overflows on a subnormal divisor)."""
    return x.real / scale + 1j * (x.imag / scale)


def rel(a, b):
    return float(np.max(np.linalg.norm(a - b, axis=(1, 2)) / np.linalg.norm(b, axis=(1, 2))))


@pytest.mark.parametrize("scale", [1e-300, 1e-150, 1e150, 1e300, 2.0**-1060])
@pytest.mark.parametrize("method,choice", CHOICES)
def test_every_solver_and_choice_is_scale_invariant(scale, method, choice):
    """B1, B2, B5: the same forces, parameters and ranks as at unit scale,
    and a report in the data's units (the TSVD's GCV picked rank 1 on every
    line at 1e±300; the discrepancy λ was 1000 σ_max at 1e-300 and refused
    at 1e300; subnormal data gave inf)."""
    H, F = setup()
    Hs, us = H * scale, noisy(H, F) * scale
    # the reference: the same stored numbers at unit scale (subnormal data
    # hold fewer digits; their scale is a power of two, exactly undone)
    one = solve(unscaled(Hs, scale), unscaled(us, scale), method, choice)
    big = solve(Hs, us, method, choice)
    assert np.all(np.isfinite(big.values))
    # a discrepancy target τ r ‖u‖ is a number in the data's units: at
    # 2^-1060 a subnormal of 14 bits, which the choice meets to its digits
    tol = 1e-4 if choice == "discrepancy" and scale < 1e-307 else 1e-9
    assert rel(big.values, one.values) < tol
    assert np.array_equal(big.info.rank, one.info.rank)
    # the report in the data's units: residual × scale, λ and σ × scale, ‖f‖ unchanged
    rtol = max(tol, 1e-6)
    assert np.allclose(big.info.residual, one.info.residual * scale, rtol=rtol, atol=0)
    assert np.allclose(big.info.norm, one.info.norm, rtol=rtol)
    if method == "tikhonov":
        assert np.allclose(big.info.parameter, one.info.parameter * scale, rtol=rtol, atol=0)


@pytest.mark.parametrize("scale", [1e-300, 1e300])
@pytest.mark.parametrize("method,choice", [("tsvd", "gcv"), ("tikhonov", "gcv"), ("tikhonov", "lcurve"),
                                           ("tikhonov", "discrepancy"), ("tsvd", "discrepancy")])
def test_a_band_choice_is_scale_invariant(scale, method, choice):
    """The band choice sums its lines' curves: in each line's own units,
    not in the data's (where ρ² at 1e300 is beyond the range)."""
    H, F = setup()
    u = noisy(H, F)
    one = solve(H, u, method, choice, bands=4)
    big = solve(H * scale, u * scale, method, choice, bands=4)
    assert rel(big.values, one.values) < 1e-9
    assert np.array_equal(big.info.rank, one.info.rank)


def test_a_band_mixing_scales_weighs_each_line_in_the_data_units():
    """Two lines of one band at 1 and 1e200 (the units of one band's data
    never differ so much, but the sum must not care): the band's GCV is the
    sum of its lines' in the data's units, dominated by the large line, so
    the choice is that line's own."""
    H, F = setup()
    u = noisy(H, F)
    s = np.ones(8)[:, None, None]
    s[1::2] = 1e200
    mixed = solve(H * s, u * s, "tikhonov", "gcv", bands=2)
    alone = solve(H * s, u * s, "tikhonov", "gcv", bands=1)   # each line its own band, on the same grid
    big = np.arange(1, 8, 2)
    assert np.allclose(mixed.info.parameter[big], alone.info.parameter[big], rtol=1e-12)
    assert not np.allclose(mixed.info.parameter[big - 1], alone.info.parameter[big - 1], rtol=1e-3)


def test_csd_is_scale_invariant():
    H, F = setup()
    u = noisy(H, F)
    S = u @ u.conj().transpose(0, 2, 1) / 2
    for method, choice in CHOICES:
        kw = {} if method == "pinv" else {"method": method, "choice": choice}
        if choice == "discrepancy":
            kw["relative_noise"] = 0.05
        one = tpa.blocked_forces(FRF(FREQ, H, OUTS, INS), Operating(FREQ, S, OUTS, kind="csd"), **kw)
        for scale in (1e-150, 1e150):   # S holds squares: its entries at 1e∓300
            big = tpa.blocked_forces(FRF(FREQ, H * scale, OUTS, INS),
                                     Operating(FREQ, S * scale**2, OUTS, kind="csd"), **kw)
            assert rel(big.values, one.values) < 1e-9, (method, choice, scale)
            assert np.array_equal(big.info.rank, one.info.rank)


def test_forces_beyond_the_range_are_refused_not_inf():
    """FRFs at 1e-200 and responses at 1e200: forces near 1e400 — a clear
    error naming the forces and the line, never inf."""
    H, F = setup()
    for method, choice in CHOICES:
        with pytest.raises(ValueError, match="forces overflowed.*line 0"):
            solve(H * 1e-200, H @ F * 1e200, method, choice)


@pytest.mark.parametrize("scale", [1e-300, 1.0, 1e300])
def test_the_discrepancy_meets_its_target_at_every_scale(scale):
    """B2: the residual at τ·relative_noise·‖u‖ (above the noise of 5 %),
    finite, in the data's units."""
    H, F = setup()
    u = noisy(H, F) * scale
    out = solve(H * scale, u, "tikhonov", "discrepancy", relative_noise=0.2)
    target = 0.2 * np.array([np.linalg.norm(x / scale) for x in u]) * scale
    assert np.all(np.isfinite(out.info.residual))
    assert np.allclose(out.info.residual, target, rtol=1e-6)
    assert np.all(out.info.parameter < out.info.sigma_max)


def test_a_discrepancy_target_beyond_the_range_names_its_inputs():
    H, F = setup()
    with pytest.raises(ValueError, match=r"discrepancy target tau \* relative_noise"):
        solve(H * 1e300, H @ F * 1e300, "tikhonov", "discrepancy", relative_noise=0.01, tau=1e100)


@pytest.mark.parametrize("csd", [False, True])
def test_lambda_zero_is_the_minimum_norm_solution(csd):
    """B3: λ = 0 on a rank-deficient line is numpy's ``pinv`` (the
    numerically zero singular value left out), not 1e31 forces."""
    H, F = setup()
    H[:, :, 2] = H[:, :, 0]
    u = H @ F
    ref = np.linalg.pinv(H) @ u
    data = Operating(FREQ, u @ u.conj().transpose(0, 2, 1), OUTS, kind="csd") if csd else Operating(FREQ, u, OUTS)
    out = tpa.blocked_forces(FRF(FREQ, H, OUTS, INS), data, lam=0.0)
    want = ref @ ref.conj().transpose(0, 2, 1) if csd else ref
    assert rel(out.values, want) < 1e-10
    # and a tiny λ is as good (the solution is continuous at λ = 0)
    tiny = tpa.blocked_forces(FRF(FREQ, H, OUTS, INS), data, lam=1e-9)
    assert rel(tiny.values, want) < 1e-6


# ---------------------------------------------------------------------- every keyword, every entry point

#: a valid value of each keyword, with the ones it needs
KEYWORD_CASES = {
    "method": {"method": "tsvd"},
    "choice": {"method": "tikhonov", "choice": "lcurve"},
    "lam": {"lam": 0.1},
    "rank": {"rank": 2},
    "rcond": {"rcond": 1e-10},
    "tau": {"method": "tikhonov", "choice": "discrepancy", "noise": 0.01, "tau": 1.5},
    "bands": {"method": "tikhonov", "bands": 4},
    "noise": {"method": "tikhonov", "choice": "discrepancy", "noise": 0.01},
    "relative_noise": {"method": "tikhonov", "choice": "discrepancy", "relative_noise": 0.01},
    "grid_min": {"method": "tikhonov", "grid_min": 1e-8},
    "grid_points": {"method": "tikhonov", "grid_points": 50},
}


def test_the_keyword_cases_cover_every_keyword():
    assert set(KEYWORD_CASES) == set(tpa.KEYWORDS)


def entry_points(H, u):
    """Every function that documents the keywords of :data:`tpa.KEYWORDS`."""
    frf, op = FRF(FREQ, H, OUTS, INS), Operating(FREQ, u, OUTS)
    square = FRF(FREQ, H[:, :3], INS, INS)
    free = Operating(FREQ, u[:, :3], INS)
    return {
        "identify_forces": lambda **kw: tpa.identify_forces(frf, op, **kw),
        "blocked_forces": lambda **kw: tpa.blocked_forces(frf, op, **kw),
        "interface_forces": lambda **kw: tpa.interface_forces(frf, op, **kw),
        "pseudo_forces": lambda **kw: tpa.pseudo_forces(frf, op, INS, **kw),
        "free_velocity": lambda **kw: tpa.free_velocity(square, free, INS, **kw),
    }


@pytest.mark.parametrize("keyword", tpa.KEYWORDS)
def test_every_keyword_works_on_every_entry_point(keyword):
    """B4: ``grid_points=`` and ``grid_min=`` were documented but a
    TypeError on ``identify_forces`` (and every function on it)."""
    H, F = setup()
    kw = KEYWORD_CASES[keyword]
    reg = tpa.regularisation(**kw)
    assert getattr(reg, keyword) == kw[keyword]
    for name, call in entry_points(H, noisy(H, F)).items():
        out = call(**kw)
        assert np.all(np.isfinite(out.values)), name
        # the keyword took effect: the same as the options object that holds it
        same = call(options=reg)
        assert np.array_equal(out.values, same.values), (name, keyword)


def test_the_grid_keywords_change_the_search():
    H, F = setup()
    u = noisy(H, F)
    coarse = solve(H, u, "tikhonov", "gcv", grid_points=3, grid_min=0.5)
    fine = solve(H, u, "tikhonov", "gcv")
    assert np.all(coarse.info.parameter >= 0.5 * coarse.info.sigma_max * (1 - 1e-12))
    assert not np.allclose(coarse.info.parameter, fine.info.parameter)


@pytest.mark.parametrize("keyword", tpa.KEYWORDS)
def test_every_keyword_runs_in_a_job(tmp_path, keyword):
    """A ``[tpa]`` table with ``grid_points = 50`` died with a TypeError
    traceback; each keyword of the table is a keyword of the API."""
    write_data(tmp_path, n_lines=12)
    kw = {**KEYWORD_CASES[keyword]}
    text = example(tmp_path).read_text()
    text = text.replace('method = "tikhonov"', "").replace('choice = "gcv"', "")
    toml = "\n".join(f"{k} = {v!r}".replace("'", '"') for k, v in kw.items())
    job = example(tmp_path, text.replace("[tpa]\n", f"[tpa]\n{toml}\n", 1))
    assert main(["couple", str(job), "--out", str(tmp_path / "run"), "--quiet"]) == 0


# ---------------------------------------------------------------------- parameter values that are not numbers


@pytest.mark.parametrize("kw,name", [
    ({"method": "tikhonov", "choice": "discrepancy", "relative_noise": [0.1]}, "relative_noise"),
    ({"method": "tikhonov", "choice": "discrepancy", "relative_noise": "a"}, "relative_noise"),
    ({"method": "tikhonov", "choice": "discrepancy", "relative_noise": 1 + 1j}, "relative_noise"),
    ({"method": "tikhonov", "choice": "discrepancy", "noise": "a"}, "noise"),
    ({"method": "tikhonov", "choice": "discrepancy", "noise": [[0.1], [0.1, 0.2]]}, "noise"),
    ({"rank": 10**20}, "rank"),
    ({"rank": 10**400}, "rank"),
    ({"rank": 2.5}, "rank"),
    ({"lam": np.array(1 + 1j)}, "lam"),
    ({"lam": 1j}, "lam"),
    ({"lam": np.array([])}, "lam"),
    ({"lam": True}, "lam"),
    ({"lam": np.array([[0.1, 0.2]])}, "lam"),
])
def test_parameter_values_that_are_not_numbers_name_their_argument(kw, name):
    """B6: raw TypeErrors from float()/isfinite/len() before."""
    H, F = setup()
    with pytest.raises(ValueError, match=name):
        solve(H, H @ F, kw.get("method", "tikhonov" if "lam" in kw else "tsvd"), kw.get("choice"),
              **{k: v for k, v in kw.items() if k not in ("method", "choice")})


def test_a_zero_dimensional_array_is_a_number():
    H, F = setup()
    a = solve(H, H @ F, "tikhonov", None, lam=np.array(0.1))
    b = solve(H, H @ F, "tikhonov", None, lam=0.1)
    assert np.array_equal(a.values, b.values)
    assert tpa.regularisation(lam=np.array(0.1)).lam == 0.1
    r = tpa.regularisation(method="tikhonov", choice="discrepancy", relative_noise=np.array(0.1))
    assert r.relative_noise == 0.1 and hash(r) == hash(tpa.regularisation(method="tikhonov", choice="discrepancy",
                                                                           relative_noise=0.1))


def test_line_norms_hold_over_the_whole_range_and_every_layout():
    """The discrepancy target's ``‖u‖`` per line: numpy's norm at unit scale,
    exactly 2^k times it at 2^k (k up to ±1000, where the plain squares under-
    or overflow), contiguous or not, and 0 for an all-zero line."""
    from fbsfast.data._scaled import line_norms

    g = np.random.default_rng(3)
    u = g.standard_normal((5, 4, 3)) + 1j * g.standard_normal((5, 4, 3))
    ref = np.linalg.norm(u.reshape(5, -1), axis=1)
    np.testing.assert_allclose(line_norms(u), ref, rtol=1e-14)
    np.testing.assert_allclose(line_norms(u[:, ::2, :]), np.linalg.norm(u[:, ::2, :].reshape(5, -1), axis=1),
                               rtol=1e-14)
    for k in (-1000, -600, 600, 1000):
        scaled = np.ldexp(u.real, k) + 1j * np.ldexp(u.imag, k)
        np.testing.assert_allclose(np.ldexp(line_norms(scaled), -k), ref, rtol=1e-14)
    z = u.copy()
    z[2] = 0
    assert line_norms(z)[2] == 0
