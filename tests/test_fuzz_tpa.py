"""Bounded fuzzing of the TPA entry points (hypothesis), in the style of
``tests/test_fuzz.py``: FRFs and responses each at any magnitude (1e-300 …
1e300, subnormal), in float32/complex64/complex128, in strided and
non-contiguous layouts, spectra or CSD; every method × choice, with
parameters per line (``lam``, ``rank``, ``noise``) and per band.

Each case gives either a clear ``ValueError`` (with a message) or finite
forces equal to numpy's reference — never NaN/inf from finite input. The
reference is the problem at unit scale (the stored numbers divided by their
scales) solved in numpy and rescaled: ``pinv`` for the default, the
truncated SVD or Tikhonov's filter ``σ/(σ² + λ²)`` (singular values below
16 ε σ_max numerically zero, as the core holds them) at the parameter the
identification reports; and the parameter itself must be the one chosen at
unit scale (the choice is a property of the curve, not of the units)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from test_fuzz import laid_out

from fbsfast import FRF, Operating, tpa

SETTINGS = settings(max_examples=2000, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

#: magnitudes of the FRFs and (independently) of the responses: powers of two (even: a
#: CSD's amplitudes are at the square root) from about 1e-300 to 1e300, 2^-1060 subnormal,
#: and two decimal ones
SCALES = [1.0, 2.0**-996, 2.0**-564, 2.0**-132, 2.0**132, 2.0**530, 2.0**996, 2.0**-1060, 1e-300, 1e300]
DTYPES = ["<c16", ">c16", "<c8", "<f4", "<f8"]
LAYOUTS = ["c", "f", "transpose", "negative", "sliced", "broadcast"]
METHODS = [("pinv", None), ("tsvd", "fixed"), ("tsvd", "gcv"), ("tsvd", "lcurve"), ("tsvd", "discrepancy"),
           ("tikhonov", "fixed"), ("tikhonov", "gcv"), ("tikhonov", "lcurve"), ("tikhonov", "discrepancy")]
ZERO_RATIO = 16 * np.finfo(float).eps

CLEAR = (ValueError, MemoryError, np.linalg.LinAlgError)


def unscaled(x: np.ndarray, scale: float) -> np.ndarray:
    """``x / scale`` part by part (numpy's complex division overflows on a subnormal divisor)."""
    x = np.asarray(x, dtype=np.complex128)
    return x.real / scale + 1j * (x.imag / scale)


def typed(v: np.ndarray, dtype: str, layout: str) -> np.ndarray:
    dt = np.dtype(dtype)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        t = (v.real if dt.kind == "f" else v).astype(dt)
    return laid_out(t, layout if layout != "broadcast" or t.shape[0] > 1 else "c")


@st.composite
def problems(draw):
    nf = draw(st.integers(1, 4))
    n = draw(st.integers(1, 4))
    m = draw(st.integers(n, 6))          # tall or square (the regularised methods take wide too, below)
    if draw(st.booleans()) and n > 1:
        m = draw(st.integers(1, n))
    c = draw(st.integers(1, 3))
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    H = rng.standard_normal((nf, m, n)) + 1j * rng.standard_normal((nf, m, n))
    F = rng.standard_normal((nf, n, c)) + 1j * rng.standard_normal((nf, n, c))
    u = H @ F + 0.05 * (rng.standard_normal((nf, m, c)) + 1j * rng.standard_normal((nf, m, c)))
    return {
        "H": H, "u": u, "rng": rng,
        "sh": draw(st.sampled_from(SCALES)), "su": draw(st.sampled_from(SCALES)),
        "dtype": draw(st.sampled_from(DTYPES)), "layout_h": draw(st.sampled_from(LAYOUTS)),
        "layout_u": draw(st.sampled_from(LAYOUTS)), "csd": draw(st.booleans()),
        "method": draw(st.sampled_from(METHODS)), "per_line": draw(st.booleans()),
        "bands": draw(st.sampled_from([None, 1, 2])), "noise": draw(st.sampled_from(["relative", "line", "channel"])),
        "entry": draw(st.sampled_from(["blocked", "interface", "identify"])),
    }


def amplitude(p: dict) -> float:
    """The scale of the responses' amplitudes (a CSD's scale is their square)."""
    return float(np.sqrt(p["su"])) if p["csd"] else p["su"]


def keywords(p: dict, nf: int, m: int, n: int) -> dict:
    """The regularisation keywords of a case, the parameters in the data's units."""
    method, choice = p["method"]
    rng = p["rng"]
    if method == "pinv":
        return {}
    kw: dict = {"method": method, "choice": choice}
    if choice == "fixed":
        kw.pop("choice")
        if method == "tsvd":
            r = rng.integers(1, min(m, n) + 1, nf)
            kw["rank"] = [int(x) for x in r] if p["per_line"] else int(r[0])
        else:
            lam = rng.uniform(0.01, 1.0, nf) * p["sh"]
            kw["lam"] = list(lam) if p["per_line"] else float(lam[0])
        return kw
    if p["bands"] is not None:
        kw["bands"] = p["bands"]
    if choice == "discrepancy":
        level = 0.05 * amplitude(p)   # the noise's standard deviation, in the data's units
        if p["noise"] == "relative":
            kw["relative_noise"] = 0.2
        elif p["noise"] == "line":
            kw["noise"] = list(level * rng.uniform(1.0, 2.0, nf))
        else:
            kw["noise"] = (level * rng.uniform(1.0, 2.0, (nf, m))).tolist()
    return kw


def identify(p: dict, H: np.ndarray, u: np.ndarray, kw: dict) -> tpa.Forces:
    nf, m, n = H.shape
    freq = np.arange(1, nf + 1) * 10.0
    outs, ins = [f"o{i}:+Z" for i in range(m)], [f"b{j}:+Z" for j in range(n)]
    frf = FRF(freq, H, outs, ins, layout="pyfbs")
    op = Operating(freq, u, outs, kind="csd") if p["csd"] else Operating(freq, u, outs)
    if p["entry"] == "blocked":
        return tpa.blocked_forces(frf, op, **kw)
    if p["entry"] == "interface":
        return tpa.interface_forces(frf, op, **kw)
    return tpa.identify_forces(frf, op, **kw)


def filtered(H: np.ndarray, method: str, info, k: int, sh: float) -> np.ndarray:
    """The regularised pseudo-inverse of line ``k`` at unit scale, at the reported parameter."""
    U, s, Vh = np.linalg.svd(H[k], full_matrices=False)
    usable = s > ZERO_RATIO * s[0] if s.size and s[0] > 0 else np.zeros(s.shape, bool)
    if method == "tikhonov":
        lam = info.parameter[k] / sh
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.where(usable, s / (s**2 + lam**2), 0.0)
    elif method == "tsvd":
        d = np.where(np.arange(s.size) < info.rank[k], 1.0 / np.where(s > 0, s, 1.0), 0.0)
    else:
        return np.linalg.pinv(H[k])
    return (Vh.conj().T * d) @ U.conj().T


def times(x: np.ndarray, *factors: tuple[float, int]) -> np.ndarray:
    """``x · Π vᵏ`` over ``factors`` ``(v, k)`` without an intermediate over- or underflow."""
    m, e = 1.0, 0
    for v, k in factors:
        mv, ev = np.frexp(v)
        m, e = m * mv**k, e + k * int(ev)
    return np.ldexp(x.real * m, e) + 1j * np.ldexp(x.imag * m, e)


def check(result: np.ndarray, ref: np.ndarray, rtol: float) -> None:
    r = np.asarray(result)
    assert np.all(np.isfinite(r)), "non-finite forces from finite input"
    scale = np.max(np.abs(ref)) if ref.size else 0.0
    if scale == 0 or not np.isfinite(scale):
        return
    err = np.max(np.abs(r - ref)) / scale
    assert err <= rtol, err


@SETTINGS
@given(problems())
def test_tpa_fuzz(p):
    method, choice = p["method"]
    sh, su = p["sh"], p["su"]
    H0, u0 = p["H"] * sh, p["u"] * su
    if p["csd"]:
        # the CSD of the responses at the scale drawn (the responses' own at its square root)
        u0 = (p["u"] @ p["u"].conj().transpose(0, 2, 1) / p["u"].shape[2]) * su
    H, u = typed(H0, p["dtype"], p["layout_h"]), typed(u0, p["dtype"], p["layout_u"])
    if p["csd"] and np.dtype(p["dtype"]).kind == "f":
        u = typed(u0, "<c16" if p["dtype"] == "<f8" else "<c8", p["layout_u"])  # a CSD is complex
    nf, m, n = H.shape
    kw = keywords(p, nf, m, n)
    finite = np.all(np.isfinite(np.asarray(H, complex))) and np.all(np.isfinite(np.asarray(u, complex)))
    if not finite:   # float32 of data beyond 3e38: refused, naming the data
        with pytest.raises(ValueError, match="not finite|under-determined"):
            identify(p, H, u, kw)
        event("refused: input not finite")
        return
    try:
        out = identify(p, H, u, kw)
    except CLEAR as e:
        assert str(e)
        event(f"refused: {str(e)[:40]}")
        if "forces overflowed" in str(e) or "beyond the floating-point range" in str(e):
            return   # the answer (or the discrepancy target) is beyond f64: refused with its line
        if method == "pinv" and m < n:
            return   # under-determined without regularisation: refused
        if "under-determined" in str(e) or "rank must be at most" in str(e):
            return
        raise
    f = out.values
    assert np.all(np.isfinite(f)), "non-finite forces from finite input"
    info = out.info
    if method != "pinv":
        assert np.all(np.isfinite(info.residual)) and np.all(np.isfinite(info.parameter))
    # the reference at unit scale, rescaled
    Hr, ur = unscaled(H, sh), unscaled(u, su)
    ref = np.empty(f.shape, complex)
    for k in range(nf):
        X = filtered(Hr, method, info, k, sh)
        ref[k] = X @ ur[k] @ X.conj().T if p["csd"] else X @ ur[k]
    power = 2 if p["csd"] else 1   # the forces scale as u/H, their CSD as S/H²
    fr = times(f, (sh, power), (su, -1))   # the forces at unit scale
    size = np.max(np.abs(ref)) if ref.size else 0.0
    if size > 0 and np.log10(size) + np.log10(su) - power * np.log10(sh) < -290:
        event("forces underflow")
        return   # the true forces underflow f64 (to subnormals or 0): finite, not comparable digit by digit
    cond = max(np.linalg.cond(Hr[k]) if Hr[k].size else 1.0 for k in range(nf))
    tol = 1e-7 * max(1.0, cond) ** power
    # a chosen λ of subnormal FRFs is reported in their units, a subnormal of
    # few digits: the forces (solved with the λ in the line's units) are
    # compared with the choice at unit scale instead
    tiny = sh < np.finfo(float).tiny
    if not (tiny and method == "tikhonov" and choice != "fixed"):
        check(fr, ref, tol)
        event("compared with numpy")
    # scale invariance: at a power-of-two scale each line at unit scale is the
    # unit-scale problem's, bit for bit, and so is every choice (rank, λ/σ_max,
    # forces). (A decimal scale rounds the stored numbers: a flat criterion may
    # then choose a neighbouring point of its grid.)
    if choice != "fixed" and all(np.frexp(v)[0] == 0.5 for v in (sh, su)):
        kw1 = dict(kw)
        if "noise" in kw1:
            kw1["noise"] = (np.asarray(kw1["noise"]) / amplitude(p)).tolist()
        one = identify(p, Hr, ur, kw1)
        event("choice compared at unit scale")
        assert np.array_equal(one.info.rank, info.rank)
        if method == "tikhonov" and not tiny:   # (a subnormal λ is reported with few digits)
            with np.errstate(invalid="ignore"):
                assert np.allclose(info.parameter / sh, one.info.parameter, rtol=1e-12, atol=0, equal_nan=True)
        check(fr, one.values, 1e-12)
