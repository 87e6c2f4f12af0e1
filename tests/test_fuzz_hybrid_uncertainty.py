"""Bounded fuzzing (hypothesis) of the hybrid (SEMM, SEREP, the consistency
check), uncertainty (FRFUncertainty and its makers, propagate,
propagate_forces, propagate_blocked_forces, monte_carlo) and weighting
(LineWeights, from_variance, from_coherence, constant) entry points — issue
31 C4, in the manner of ``tests/test_fuzz.py``.

Inputs: scales 1e-300 … 1e300 (float32/complex64 within their own range),
strided, reversed, unaligned and field views, float32/complex64/real
dtypes, per-line parameter arrays (weights, gains, variances, coherences).
The property: a finite result equal to a numpy reference computed at unit
scale (the input divided by its scale) and rescaled, within a tolerance
from the conditioning; or a clear ``ValueError`` that names the argument —
never NaN/inf, a raw ``TypeError`` or ``OverflowError`` from finite input.
Each test is bounded (``max_examples``, ``deadline=None``, derandomised):
the file runs in well under a minute on two cores."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from test_fuzz import laid_out

import fbsfast
from fbsfast import hybrid, weighting
from fbsfast import uncertainty as U

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FEW = settings(SETTINGS, max_examples=15)

WIDE = ["<c16", ">c16", "<f8"]                       # float64's range: every scale
NARROW = ["<c8", "<f4"]                              # float32's range: scales within it
SCALES = [1.0, 1e-300, 1e-200, 1e-150, 1e-40, 1e40, 1e150, 1e200, 1e300]
NARROW_SCALES = [1.0, 1e-30, 1e-10, 1e10, 1e30]
LAYOUTS = ["c", "f", "transpose", "negative", "sliced", "field", "offset"]
CLEAR = (ValueError, MemoryError, np.linalg.LinAlgError)


@st.composite
def kinds_of_input(draw, scales=SCALES):
    """(dtype, layout, scale): a scale the dtype can hold."""
    dtype = draw(st.sampled_from(WIDE + NARROW))
    scale = draw(st.sampled_from(scales if dtype in WIDE else NARROW_SCALES))
    return dtype, draw(st.sampled_from(LAYOUTS)), scale


def typed(values: np.ndarray, dtype: str, layout: str, scale: float) -> np.ndarray:
    """``values · scale`` stored as ``dtype`` in ``layout`` (a 3-D stack)."""
    dt = np.dtype(dtype)
    v = values * scale
    if dt.kind == "f":
        v = v.real
    return laid_out(v.astype(dt), layout)


def unit(x: np.ndarray, scale: float) -> np.ndarray:
    """The values actually given, at unit scale (complex128): the reference's input."""
    return np.asarray(x, dtype=np.complex128) / scale


def rel(a: np.ndarray, ref: np.ndarray) -> float:
    top = np.max(np.abs(ref)) if ref.size else 0.0
    return float(np.max(np.abs(a - ref)) / top) if top > 0 else float(np.max(np.abs(a), initial=0.0))


def clear(e: Exception, *names: str) -> None:
    """A clear error: a message, naming one of ``names`` where they are given."""
    msg = str(e)
    event(f"refused: {type(e).__name__}")
    assert msg, type(e)
    if names:
        assert any(n in msg for n in names), msg


def crandn(rng, *shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def cond(a: np.ndarray) -> float:
    """The largest 2-norm condition number of a stack's non-zero lines (1 for none)."""
    s = np.linalg.svd(a, compute_uv=False)
    top = s[..., 0]
    low = s[..., -1]
    ok = top > 0
    return float(np.max(top[ok] / np.where(low[ok] > 0, low[ok], top[ok] * 1e-300), initial=1.0))


# ------------------------------------------------------------------ hybrid
def np_semm(Y, ov, ob, ib, kind, sw):
    """SEMM in numpy (eqs. 21, 31) with the rows of the compatibility equations weighted by ``sw``."""
    D = Y[:, ob][:, :, ib] - ov
    g = np.ones(ov.shape[:2]) if sw is None else sw
    if kind == "basic":
        Ar = np.linalg.pinv(g[:, :, None] * Y[:, ob][:, :, ib])
        return Y - Y[:, :, ib] @ (Ar @ (g[:, :, None] * D)) @ (Ar @ (g[:, :, None] * Y[:, ob, :]))
    X = np.linalg.pinv(g[:, :, None] * Y[:, ob, :]) @ (g[:, :, None] * D)
    return Y - Y @ X @ (np.linalg.pinv(Y[:, :, ib]) @ Y)


@st.composite
def semm_cases(draw):
    nf, no, ni = draw(st.integers(1, 3)), draw(st.integers(1, 6)), draw(st.integers(1, 6))
    nbo, nbi = draw(st.integers(1, no)), draw(st.integers(1, ni))
    seed = draw(st.integers(0, 2**16))
    weights = draw(st.sampled_from([None, "per-line", "per-channel", "line-weights", "zeros"]))
    w_scale = draw(st.sampled_from([1.0, 1e-300, 1e300]))
    # the ends of the range, where the squares of a factorisation leave float64, drawn more often
    scales = SCALES + [1e-300, 1e-295, 1e295, 1e300] * 2
    return nf, no, ni, nbo, nbi, seed, weights, w_scale, draw(kinds_of_input(scales)), \
        draw(st.sampled_from(["fully-extend", "basic"])), draw(st.sampled_from([True, True, True, False]))


@settings(SETTINGS, max_examples=150)
@given(semm_cases())
def test_semm_fuzz(case):
    nf, no, ni, nbo, nbi, seed, wkind, w_scale, (dtype, layout, s), kind, graded = case
    rng = np.random.default_rng(seed)
    Y0 = crandn(rng, nf, no, ni)
    if graded:   # an FRF's dynamic range: rows, columns and lines over decades
        Y0 *= (10.0 ** rng.uniform(-6, 0, (1, no, 1)) * 10.0 ** rng.uniform(-6, 0, (1, 1, ni))
               * 10.0 ** rng.uniform(-3, 0, (nf, 1, 1)))
    ov0 = Y0[:, :nbo, :nbi] * (1 + 0.1 * crandn(rng, nf, nbo, nbi))
    Y, ov = typed(Y0, dtype, layout, s), typed(ov0, dtype, layout, s)
    freq = np.arange(1, nf + 1) * 10.0
    outs, ins = [f"o{i}:+Z" for i in range(no)], [f"i{i}:+Z" for i in range(ni)]
    w = None
    if wkind is not None:
        w = rng.uniform(0.1, 1.0, (nf, nbo)) * w_scale
        if wkind == "zeros":
            w[rng.random((nf, nbo)) < 0.3] = 0.0
        elif wkind == "per-channel":
            w = w[0]
        w = w[::-1][::-1] if w.ndim == 2 else w
    given_w = weighting.LineWeights(freq, outs[:nbo], w) if wkind == "line-weights" else w
    try:
        num = fbsfast.FRF(freq, Y, outs, ins, layout="pyfbs")
        meas = fbsfast.FRF(freq, ov, outs[:nbo], ins[:nbi], layout="pyfbs")
        got = hybrid.semm(num, meas, kind=kind, weights=given_w).data
    except CLEAR as e:
        clear(e, "overlay", "numerical", "weights")      # an argument, not "the SEMM correction overflowed"
        return
    assert np.all(np.isfinite(got)), "a non-finite hybrid model from finite input"
    Yr, ovr = unit(Y, s), unit(ov, s)
    sw = None
    if w is not None:
        wl = np.broadcast_to(w, (nf, nbo))
        top = wl.max(axis=1, keepdims=True)
        sw = np.sqrt(wl / np.where(top > 0, top, 1.0))
    ob, ib = np.arange(nbo), np.arange(nbi)
    g = np.ones((nf, nbo)) if sw is None else sw
    ops = [g[:, :, None] * (Yr[:, ob][:, :, ib] if kind == "basic" else Yr[:, ob, :])]
    if kind != "basic":
        ops.append(Yr[:, :, ib])
    k = max(cond(a) for a in ops)
    if k > 1e6:
        event("ill-conditioned: finite only")
        return                               # near-singular operators: the pseudo-inverses' cut-offs decide
    event("compared with numpy")
    ref = np_semm(Yr, ovr, ob, ib, kind, sw)
    assert rel(got / s, ref) < 1e-14 * max(k, 10.0) ** 2, (rel(got / s, ref), k)


@st.composite
def serep_cases(draw):
    n, m = draw(st.integers(2, 8)), draw(st.integers(1, 4))
    k = draw(st.integers(1, n))
    return (n, m, k, draw(st.integers(1, 3)), draw(st.integers(0, 2**16)), draw(kinds_of_input()),
            draw(st.sampled_from(SCALES)), draw(st.booleans()))


@SETTINGS
@given(serep_cases())
def test_serep_fuzz(case):
    n, m, k, ns, seed, (dtype, layout, s_phi), s_x, labelled = case
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(n, k, replace=False))
    phi0 = crandn(rng, 1, n, m)
    x0 = crandn(rng, 1, k, ns)
    phi = typed(phi0, dtype, layout, s_phi)[0]
    x = typed(x0, dtype if dtype in WIDE else "<c16", layout, s_x)[0]
    labels = [f"{j}:+Z" for j in range(n)]
    try:
        if labelled:
            got = hybrid.serep(phi, [labels[j] for j in idx], x, dofs_full=labels)
        else:
            got = hybrid.serep(phi, list(idx), x)
    except CLEAR as e:
        clear(e)
        return
    assert np.all(np.isfinite(got))
    pr, xr = unit(phi, s_phi), unit(x, s_x)
    kc = cond(pr[idx][None])
    if kc > 1e7:
        event("ill-conditioned: finite only")
        return
    event("compared with numpy")
    ref = pr @ np.linalg.pinv(pr[idx]) @ xr
    assert rel(got / s_x, ref) < 1e-13 * max(kc, 10.0) ** 2, (rel(got / s_x, ref), kc)


@FEW
@given(st.integers(0, 2**16), st.sampled_from(SCALES), st.integers(3, 5))
def test_consistency_fuzz(seed, s, nbo):
    """The leave-one-channel-out criteria: the same numbers at any scale, as numpy's."""
    rng = np.random.default_rng(seed)
    nf, no, ni, nbi = 4, 7, 6, 2
    Y0 = crandn(rng, nf, no, ni)
    ov0 = Y0[:, :nbo, :nbi] * (1 + 0.05 * crandn(rng, nf, nbo, nbi))
    ov0[:, 0] *= -1.0
    freq = np.arange(1, nf + 1) * 10.0
    outs, ins = [f"o{i}:+Z" for i in range(no)], [f"i{i}:+Z" for i in range(ni)]
    try:
        r = hybrid.consistency(fbsfast.FRF(freq, Y0 * s, outs, ins, layout="pyfbs"),
                               fbsfast.FRF(freq, ov0 * s, outs[:nbo], ins[:nbi], layout="pyfbs"))
    except CLEAR as e:
        clear(e)
        return
    assert np.all(np.isfinite(r.coherence)) and np.all(np.isfinite(r.frac))
    Yr, ovr = (Y0 * s) / s, (ov0 * s) / s
    pred = np.empty_like(ovr)
    for j in range(nbo):   # fully extended, E = Y[:, b_i] of full rank: E⁺ Y[:, b_i] = I
        keep = [c for c in range(nbo) if c != j]
        D = Yr[:, keep][:, :, :nbi] - ovr[:, keep]
        pred[:, j] = Yr[:, j, :nbi] - (Yr[:, j:j + 1, :] @ np.linalg.pinv(Yr[:, keep, :]) @ D)[:, 0]
    coh = (np.abs(ovr + pred) ** 2 / (2 * (np.abs(ovr) ** 2 + np.abs(pred) ** 2))).mean(axis=(0, 2))
    assert rel(r.predicted.data / s, pred) < 1e-8 and rel(r.coherence, coh) < 1e-8


# ------------------------------------------------------------------ uncertainty
def _assembly(rng, nf, na, nb, s, dtype, layout):
    A0, B0 = crandn(rng, nf, na, na), crandn(rng, nf, nb, nb)
    A0[:, -1, -1] += 3.0                                   # keep Cc = A[c,c] + B[c,c] away from 0
    A, B = typed(A0, dtype, layout, s), typed(B0, dtype, layout, s)
    la, lb = [f"{k}:+X" for k in range(na)], [f"{k}:+X" for k in range(nb)]
    freq = np.arange(1, nf + 1) * 10.0
    asm = (fbsfast.Assembly().add("A", A, outputs=la, inputs=la, freq=freq, quantity="receptance")
           .add("B", B, outputs=lb, inputs=lb, freq=freq, quantity="receptance"))
    return asm.connect("A", [la[-1]], "B", [lb[0]]), unit(A, s), unit(B, s)


def _model(kind, rng, H, s, level, per_line):
    """An error model of kind ``kind`` for the FRF ``H`` (given at scale ``s``) and the
    unit-scale independent variance and squared gains of the reference."""
    nf, no, ni = H.shape
    Hu = np.asarray(H, complex) / s
    if kind == "relative":
        return U.FRFUncertainty.relative(H, level), (level * np.abs(Hu)) ** 2, None, None
    if kind == "std":
        sd = level * np.abs(Hu) * rng.uniform(0.5, 1.5, H.shape)
        return U.FRFUncertainty.from_std(sd * s), sd**2, None, None
    if kind == "variance":
        v = (level * np.abs(Hu) * rng.uniform(0.5, 1.5, H.shape)) ** 2
        with np.errstate(under="ignore", over="ignore"):
            given = v * s * s            # the square of the scale leaves float64 beyond 1e±154: what is given
            ref = given / s / s
        return U.FRFUncertainty(given), ref, None, None
    if kind == "coherence":
        g = rng.uniform(0.5, 1.0, (nf, no, 1) if per_line else (1, 1, ni))
        return U.FRFUncertainty.from_coherence(H, g, 20), (1 - g) / (20 * g) * np.abs(Hu) ** 2, None, None
    og = rng.uniform(0.0, 2 * level, (nf, no) if per_line else (no,))
    ig = rng.uniform(0.0, 2 * level, (ni,))
    u = U.FRFUncertainty.relative(H, level, output_gain=og, input_gain=ig)
    return u, (level * np.abs(Hu)) ** 2, np.broadcast_to(og**2, (nf, no)), np.broadcast_to(ig**2, (nf, ni))


def np_first_order(A, B, models, outs, ins):
    """numpy's first-order variance of Y_C = Y − Y Bᵀ Z B Y and of λ = Z B Y[:, ins] (full matrices)."""
    nf, na, nb = A.shape[0], A.shape[1], B.shape[1]
    N = na + nb
    Y = np.zeros((nf, N, N), complex)
    Y[:, :na, :na], Y[:, na:, na:] = A, B
    Bm = np.zeros((1, N))
    Bm[0, na - 1], Bm[0, na] = 1.0, -1.0
    Z = np.linalg.inv(Bm @ Y @ Bm.T)
    L = np.eye(N) - Y @ Bm.T @ Z @ Bm
    R = np.eye(N) - Bm.T @ Z @ Bm @ Y
    ZB = Z @ Bm
    out = {"Yc": np.zeros((nf, len(outs), len(ins))), "lam": np.zeros((nf, 1, len(ins)))}
    for (v, g_o, g_i), sl in zip(models, (slice(0, na), slice(na, N))):
        V = np.zeros((nf, N, N))
        V[:, sl, sl] = v
        for key, Lx in (("Yc", L[:, outs]), ("lam", ZB)):
            out[key] += np.abs(Lx) ** 2 @ V @ np.abs(R[:, :, ins]) ** 2
            Hs = Y[:, sl, sl]
            if g_o is not None:      # δY[j, l] = Y[j, l] ε_j over the substructure's row
                HR = Hs @ R[:, sl][:, :, ins]
                out[key] += np.einsum("noj,nj,nji->noi", np.abs(Lx[:, :, sl]) ** 2, g_o, np.abs(HR) ** 2)
            if g_i is not None:
                LH = Lx[:, :, sl] @ Hs
                out[key] += np.einsum("nol,nl,nli->noi", np.abs(LH) ** 2, g_i, np.abs(R[:, sl][:, :, ins]) ** 2)
    return out


MODELS = ["relative", "std", "variance", "coherence", "gains"]


@SETTINGS
@given(st.integers(0, 2**16), kinds_of_input(), st.sampled_from(MODELS), st.sampled_from(MODELS),
       st.sampled_from([1e-3, 0.02, np.float32(0.05)]), st.booleans(), st.integers(2, 4), st.integers(2, 4))
def test_propagate_fuzz(seed, inp, kind_a, kind_b, level, per_line, na, nb):
    dtype, layout, s = inp
    rng = np.random.default_rng(seed)
    nf = 3
    asm, Au, Bu = _assembly(rng, nf, na, nb, s, dtype, layout)
    outs, ins = ["A/0:+X", f"B/{nb - 1}:+X"], ["B/1:+X", "A/0:+X"]
    try:
        ua, va, oa, ia = _model(kind_a, rng, asm.substructure("A").data, s, float(level), per_line)
        ub, vb, ob_, ib_ = _model(kind_b, rng, asm.substructure("B").data, s, float(level), per_line)
        unc = {"A": ua, "B": ub}
        got = U.propagate(asm, outs, ins, unc).std
        lam_sd = U.propagate_forces(asm, ins, unc)[1]
    except CLEAR as e:
        # only a variance beyond float64 may be refused: the std or variance argument is named
        clear(e, "std", "variance", "level", "frf", "uncertainty")
        assert abs(np.log10(s)) > 140, str(e)
        return
    assert np.all(np.isfinite(got)) and np.all(np.isfinite(lam_sd))
    Cc = Au[:, -1, -1] + Bu[:, 0, 0]
    if np.min(np.abs(Cc)) < 1e-6 * np.max(np.abs(Cc)):
        event("near-singular interface: finite only")
        return
    event("compared with numpy")
    ref = np_first_order(Au, Bu, [(va, oa, ia), (vb, ob_, ib_)], [0, na + nb - 1], [na + 1, 0])
    assert rel(got / s, np.sqrt(ref["Yc"])) < 1e-9, rel(got / s, np.sqrt(ref["Yc"]))
    assert rel(lam_sd, np.sqrt(ref["lam"])) < 1e-9, rel(lam_sd, np.sqrt(ref["lam"]))


@SETTINGS
@given(st.integers(0, 2**16), kinds_of_input(), st.sampled_from(SCALES), st.sampled_from(["relative", "variance"]),
       st.sampled_from([None, "scalar", "per-line", "per-channel"]), st.integers(1, 3), st.integers(0, 3))
def test_blocked_forces_fuzz(seed, inp, s_f, frf_kind, rv_kind, n, extra):
    dtype, layout, s = inp
    rng = np.random.default_rng(seed)
    nf, m, cases = 3, n + extra, 2
    H0 = crandn(rng, nf, m, n)
    H = typed(H0, dtype, layout, s)
    Hu = np.asarray(H, complex) / s
    f0 = crandn(rng, nf, n, cases)
    u0 = Hu @ f0 + 0.01 * crandn(rng, nf, m, cases)
    freq = np.arange(1, nf + 1) * 10.0
    outs, ins = [f"r{k}:+Z" for k in range(m)], [f"b{k}:+Z" for k in range(n)]
    su = s * s_f
    assume(1e-300 <= su <= 1e300)                  # the responses' own scale must be a float64
    vu0 = {None: None, "scalar": np.array(1e-4), "per-line": rng.uniform(1e-5, 1e-4, (nf, 1, 1)),
           "per-channel": rng.uniform(1e-5, 1e-4, (nf, m, cases))}[rv_kind]
    # a variance is the square of the error: given only where float64 holds it
    vu = None if vu0 is None or not 1e-290 < su * su < 1e290 else vu0 * su * su
    vH0 = (0.01 * np.abs(Hu)) ** 2
    with np.errstate(under="ignore", over="ignore"):
        vH_given = vH0 * s * s                      # beyond 1e±154 the square of the scale leaves float64
        if frf_kind == "variance":
            vH0 = vH_given / s / s                  # the reference reads what was given
    try:
        frf = fbsfast.FRF(freq, H, outs, ins, layout="pyfbs")
        resp = fbsfast.Operating(freq, u0 * su, outs)
        fu = U.FRFUncertainty.relative(frf, 0.01) if frf_kind == "relative" else vH_given
        res = U.propagate_blocked_forces(frf, resp, frf_uncertainty=fu, response_variance=vu)
    except CLEAR as e:
        clear(e)
        assert frf_kind == "variance" and abs(np.log10(s)) > 140 or abs(np.log10(su)) > 290, str(e)
        return
    assert np.all(np.isfinite(res.std)) and np.all(np.isfinite(res.forces.values))
    if cond(Hu) > 1e6:
        event("ill-conditioned: finite only")
        return
    event("compared with numpy")
    X = np.linalg.pinv(Hu)
    fr = X @ u0
    r = u0 - Hu @ fr
    G = X @ np.conj(np.swapaxes(X, 1, 2))
    # var f = |X|² (var u + var H |f|²) + |G|² (var Hᵀ |r|²), G = X Xᴴ (the pinv residual term)
    var = np.abs(X) ** 2 @ (vH0 @ np.abs(fr) ** 2) + np.abs(G) ** 2 @ (np.swapaxes(vH0, 1, 2) @ np.abs(r) ** 2)
    if vu is not None:
        var = var + np.abs(X) ** 2 @ np.broadcast_to(vu0, u0.shape)
    assert rel(res.forces.values / s_f, fr) < 1e-8
    assert rel(res.std / s_f, np.sqrt(var)) < 1e-8, rel(res.std / s_f, np.sqrt(var))


@FEW
@given(st.integers(0, 2**16), st.sampled_from(SCALES))
def test_monte_carlo_fuzz(seed, s):
    rng = np.random.default_rng(seed)
    asm, _, _ = _assembly(rng, 2, 3, 3, s, "<c16", "c")
    unc = {n: U.FRFUncertainty.relative(asm.substructure(n), 1e-3) for n in "AB"}
    outs, ins = ["A/0:+X"], ["B/2:+X"]
    # every scale of SCALES (1e-300 … 1e300): the core accumulates in units of each line's scale
    mc = U.monte_carlo(asm, outs, ins, unc, n=400, seed=1)
    assert all(np.all(np.isfinite(a)) for a in (mc.mean, mc.std, mc.magnitude_std, mc.percentiles))
    assert rel(mc.mean, mc.frf.data) < 1e-2
    event("compared with propagate")
    lin = U.propagate(asm, outs, ins, unc).std
    # σ̂ of n = 400 circular samples: a relative standard error of 2.5 %
    assert np.all(np.abs(mc.std / lin - 1) < 0.25), mc.std / lin


@SETTINGS
@given(st.integers(0, 2**16), st.sampled_from(["<f8", ">f8", "<f4", "<c16", "complex", "<i4", "str"]),
       st.sampled_from(LAYOUTS), st.sampled_from(SCALES + [5e-324, 1e-320, 1e308]),
       st.sampled_from(["values", "variance", "coherence", "constant"]))
def test_weighting_fuzz(seed, dtype, layout, s, maker):
    rng = np.random.default_rng(seed)
    nf, nc = 3, 4
    freq, labels = np.arange(1, nf + 1) * 10.0, [f"c{k}:+Z" for k in range(nc)]
    base = rng.uniform(0.05, 0.95, (1, nf, nc))
    if dtype == "str":
        x = np.full((nf, nc), "a")
    elif dtype == "complex":
        x = laid_out((base * (1 + 0.5j)).astype("<c16"), layout)[0]
    else:
        scale = 1.0 if maker == "coherence" else s
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):   # i4 of 1e300: the cast is the test's
            x = laid_out((base * scale).astype(dtype), layout)[0]
    names = {"values": ("values", "weights"), "variance": ("variance",), "coherence": ("coherence",),
             "constant": ("value", "weights")}[maker]
    try:
        if maker == "values":
            w = weighting.LineWeights(freq, labels, x)
        elif maker == "variance":
            w = weighting.from_variance(x, freq, labels)
        elif maker == "coherence":
            w = weighting.from_coherence(x, freq, labels, n_averages=8)
        else:
            w = weighting.constant(x[0], freq, labels)
    except CLEAR as e:
        clear(e, *names)
        # refused only for what is not a finite real weight: complex, text, an infinite weight
        xv = np.asarray(x)
        if xv.dtype.kind in "fiu" and maker != "variance":
            assert not np.all(np.isfinite(xv.astype(float))) or np.any(xv.astype(float) < 0), str(e)
        if maker == "variance" and xv.dtype.kind in "fiu":
            assert np.min(xv.astype(float)) < weighting.MIN_VARIANCE, str(e)
        return
    xv = np.asarray(x.real if np.iscomplexobj(x) else x, dtype=float)
    assert np.all(np.isfinite(w.values)) and w.values.dtype == float
    ref = {"values": xv, "variance": 1.0 / np.maximum(xv, weighting.MIN_VARIANCE),
           "coherence": 16 * np.minimum(xv, weighting.MAX_COHERENCE) / (1 - np.minimum(xv, weighting.MAX_COHERENCE)),
           "constant": np.broadcast_to(xv[0], (nf, nc))}[maker]
    event("compared with numpy")
    assert np.allclose(w.values, ref, rtol=1e-12, atol=0)


def test_the_fuzzed_entry_points_refuse_complex_parameters_by_name():
    """The parameter arrays the fuzz tests draw, given complex: a ValueError naming them."""
    rng = np.random.default_rng(0)
    asm, _, _ = _assembly(rng, 2, 3, 3, 1.0, "<c16", "c")
    A = asm.substructure("A")
    for name, call in [
        ("output_gain", lambda: U.FRFUncertainty.relative(A, 0.01, output_gain=np.full(3, 0.01j))),
        ("coherence", lambda: U.FRFUncertainty.from_coherence(A, np.full(A.data.shape, 0.5 + 0.1j), 4)),
        ("weights", lambda: hybrid.semm(A, A.sel(["0:+X"], ["0:+X"]), weights=np.ones((2, 1)) * 1j)),
        ("level", lambda: U.FRFUncertainty.relative(A, 0.01j)),
    ]:
        with pytest.raises(ValueError, match=re.escape(name)):
            call()
