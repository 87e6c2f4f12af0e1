"""Sandia's ForceFinder as a numpy-in / numpy-out reference for inverse source estimation.

ForceFinder (``pip install forcefinder``; written against 0.2.2, which runs on
SDynPy 0.23) estimates blocked forces from FRFs and responses through its
source-path-receiver objects: :class:`forcefinder.LinearSourcePathReceiver`
(linear spectra, one response vector per object) and
:class:`forcefinder.PowerSourcePathReceiver` (CSD matrices). Every function here
builds those objects from plain arrays (SDynPy ``TransferFunctionArray``,
``SpectrumArray``, ``PowerSpectralDensityArray`` with made-up labels: response
``i`` is node ``i + 1`` direction ``+X``, reference ``j`` is node ``100001 + j``
direction ``+X``), calls ForceFinder's own public inverse method and reads the
forces back, in the input order. Nothing of ForceFinder is reimplemented here.

Conventions (read from the 0.2.2 source and proven in
tests/test_forcefinder_reference.py against explicit numpy formulas):

* **Tikhonov** (``method='tikhonov'``, ``regularization_parameter=lam``;
  ``sdynpy/signal_processing/sdynpy_frf_inverse.py``, ``pinv_by_tikhonov``,
  line 247 ``s/(s*s+regularization_parameter)``): the SVD filter
  ``σ / (σ² + lam)``, i.e. ``f = (Hᴴ H + μ I)⁻¹ Hᴴ u`` with **μ = lam** (not
  lam²). ``lam`` is a scalar or one value per line.
* **Truncation** (``method='truncation'``, ``num_retained_values=keep``;
  same file, ``pinv_by_truncation``): ``keep`` is the number of singular values
  *kept* (the largest ones), per line or for all; an absolute count, not a
  threshold. ``keep`` larger than ``min(n_resp, n_ref)`` is clipped with a
  warning; ``keep = 0`` gives zero forces; a line where one of the kept
  singular values is exactly zero gives zero forces for the whole line (line 339).
* **Threshold** (``method='threshold'``, ``cond_num_threshold=c``):
  ``np.linalg.pinv(H, rcond=1/c)``, i.e. singular values below ``σ_max / c``
  are dropped (relative).
* **Standard**: ``np.linalg.pinv(H)`` with numpy's default ``rcond``.
* **Power form**: ``S_ff = H⁺ S_uu H⁺ᴴ`` with the same ``H⁺``.
* Response and reference transformations default to identity in ForceFinder
  and its decorators apply them by default (``use_transformation=True``);
  every call here passes ``use_transformation=False`` (and ``use_buzz=False``
  in the power form), so the problem solved is exactly the one above. No
  response or reference weighting is applied.
* **Auto Tikhonov by L-curve** (``auto_tikhonov_by_l_curve``;
  ``forcefinder/core/auto_regularization.py``): per line, ``lam`` on a
  geometric grid of ``n_values`` (100) points from ``σ_min`` to ``σ_max``
  (the singular values themselves, not their squares, though lam is added to
  σ²; lines 90-100), the "standard" L-curve ``(log ‖u - H f‖², log ‖f‖²)``
  against ``log lam``, numerical derivatives by ``np.gradient``, and the
  point of largest ``|κ|`` with ``κ = (ρ'ν'' - ν'ρ'') / (ν'² + ρ''²)^{3/2}``
  (line 708: the denominator has ρ'' where the textbook curvature has ρ').
  The linear form chooses one lam per line *per response vector* (one object
  per case).
* **Auto Tikhonov by cross validation** (``auto_tikhonov_by_cv_rse``,
  ``cross_validation_type='loocv'``): leave-one-response-DOF-out on the same
  grid: for each response row ``i`` the Tikhonov forces of the other rows
  predict row ``i``; lam minimises the sum over ``i`` of ``|u_i - h_i f|²``
  (ordinary leave-one-out / PRESS, not GCV).
* **Auto truncation by L-curve** (``auto_truncation_by_l_curve``): ``keep``
  from 1 to ``n_ref``; default corner by the normalised distance to the
  origin of the ``(log residual, log penalty)`` curve.
"""

from __future__ import annotations

import os
import time
import warnings

import numpy as np
import peers

__all__ = [
    "available",
    "standard",
    "threshold",
    "tikhonov",
    "truncation",
    "power_standard",
    "power_tikhonov",
    "power_truncation",
    "l_curve_tikhonov",
    "cv_tikhonov",
    "l_curve_truncation",
    "power_l_curve_tikhonov",
    "run_forcefinder_benchmark",
]

_REF_NODE0 = 100001  # reference node labels start here, far above any response node


def available() -> tuple[bool, str]:
    """Whether ForceFinder (and the SDynPy it runs on) can be imported.

    Returns
    -------
    tuple of (bool, str)
        ``(True, version string)`` or ``(False, the reason)``.
    """
    for peer in ("sdynpy", "forcefinder"):     # probed in a subprocess first: SDynPy can crash at import
        ok, why = peers.probe(peer)
        if not ok:
            return False, f"{why}; scripts/test.sh installs it"
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")  # SDynPy imports Qt; no display here
    peers.neutralise_gpu_probe()                           # as in the probe: SDynPy then skips Qt
    try:
        import forcefinder  # noqa: F401
        import sdynpy  # noqa: F401
        from importlib.metadata import version
    except Exception as exc:  # any import failure is a reason to skip, with its text
        return False, f"forcefinder cannot be imported ({type(exc).__name__}: {exc}); scripts/test.sh installs it"
    try:
        ver = version("forcefinder")
    except Exception:  # installed without metadata
        ver = "unknown"
    return True, f"forcefinder {ver}"


# ---------------------------------------------------------------------------
# building ForceFinder's objects from arrays
# ---------------------------------------------------------------------------


def _modules():
    ok, why = available()
    if not ok:
        raise ImportError(why)
    import forcefinder
    import sdynpy
    from sdynpy.core.sdynpy_coordinate import coordinate_array, outer_product
    from sdynpy.core.sdynpy_data import FunctionTypes

    return forcefinder, sdynpy, coordinate_array, outer_product, FunctionTypes


def _check(freq, H, resp, resp_name, power):
    H = np.asarray(H)
    if H.ndim != 3:
        raise ValueError(f"H must be (n_lines, n_resp, n_ref), got shape {H.shape}")
    n_lines, n_resp, _ = H.shape
    resp = np.asarray(resp)
    want = (n_lines, n_resp, n_resp) if power else (n_lines, n_resp)
    if resp.ndim != 3 or resp.shape[:2] != want[:2] or (power and resp.shape != want):
        tail = "n_resp" if power else "n_cases"
        raise ValueError(f"{resp_name} must be (n_lines, n_resp, {tail}) = ({n_lines}, {n_resp}, {tail}), got {resp.shape}")
    if freq is None:
        freq = np.arange(1, n_lines + 1, dtype=float)
    freq = np.asarray(freq, dtype=float)
    if freq.shape != (n_lines,):
        raise ValueError(f"freq must be (n_lines,) = ({n_lines},), got {freq.shape}")
    if n_lines > 1 and not np.allclose(np.diff(freq), freq[1] - freq[0]):
        raise ValueError("freq must be evenly spaced (SDynPy's abscissa_spacing requires it)")
    return freq, H.astype(complex), resp.astype(complex)


class _Labels:
    """Made-up SDynPy coordinates for ``n_resp`` responses and ``n_ref`` references."""

    def __init__(self, n_resp, n_ref):
        _, _, coordinate_array, outer_product, _ = _modules()
        self.resp = coordinate_array(np.arange(1, n_resp + 1), 1)
        self.ref = coordinate_array(np.arange(_REF_NODE0, _REF_NODE0 + n_ref), 1)
        self.outer = outer_product

    def ref_order(self, coords):
        """Indices (input order) of ForceFinder's reference coordinates ``coords``."""
        nodes = np.asarray(coords.node, dtype=np.int64).ravel() - _REF_NODE0
        return nodes


def _frf_array(freq, H, lab):
    _, sdpy, _, outer_product, FT = _modules()
    return sdpy.data_array(FT.FREQUENCY_RESPONSE_FUNCTION, freq, np.moveaxis(H, 0, -1), outer_product(lab.resp, lab.ref))


def _linear_spr(freq, H, u, lab, frf=None):
    ff, sdpy, _, _, FT = _modules()
    frf = _frf_array(freq, H, lab) if frf is None else frf
    spectrum = sdpy.data_array(FT.SPECTRUM, freq, np.moveaxis(u, 0, -1), lab.resp[:, np.newaxis])
    return ff.LinearSourcePathReceiver(frfs=frf, target_response=spectrum)


def _power_spr(freq, H, S, lab):
    ff, sdpy, _, outer_product, FT = _modules()
    frf = _frf_array(freq, H, lab)
    psd = sdpy.data_array(FT.POWER_SPECTRAL_DENSITY, freq, np.moveaxis(S, 0, -1), outer_product(lab.resp, lab.resp))
    return ff.PowerSourcePathReceiver(frfs=frf, target_response=psd)


def _linear_force(spr, lab):
    f = spr.force  # SpectrumArray (n_ref,) over lines
    idx = lab.ref_order(f.response_coordinate)
    out = np.empty((f.ordinate.shape[-1], idx.size), dtype=complex)
    out[:, idx] = np.moveaxis(f.ordinate, -1, 0)
    return out


def _power_force(spr, lab):
    S = spr.force.reshape_to_matrix()  # (n_ref, n_ref) over lines
    rows = lab.ref_order(S[:, 0].response_coordinate)
    cols = lab.ref_order(S[0, :].reference_coordinate)
    out = np.empty((S.ordinate.shape[-1], rows.size, cols.size), dtype=complex)
    out[:, rows[:, None], cols[None, :]] = np.moveaxis(S.ordinate, -1, 0)
    return out


def _per_case(freq, H, U, call, settings_key=None):
    """Run ``call(spr)`` on one LinearSourcePathReceiver per case (column of ``U``)."""
    n_lines, n_resp, n_ref = H.shape
    lab = _Labels(n_resp, n_ref)
    frf = _frf_array(freq, H, lab)
    forces = np.empty((n_lines, n_ref, U.shape[2]), dtype=complex)
    params = []
    for c in range(U.shape[2]):
        spr = _linear_spr(freq, H, U[:, :, c], lab, frf)
        call(spr)
        forces[:, :, c] = _linear_force(spr, lab)
        if settings_key is not None:
            params.append(np.broadcast_to(np.asarray(spr.inverse_settings[settings_key]), (n_lines,)))
    if settings_key is None:
        return forces
    return np.stack(params, axis=1), forces


# ---------------------------------------------------------------------------
# manual inverses, linear spectra
# ---------------------------------------------------------------------------


def standard(freq, H, U):
    """Forces by ForceFinder's ``manual_inverse(method='standard')``: ``pinv(H) u``.

    Parameters
    ----------
    freq : array_like of float, shape (n_lines,) or None
        Evenly spaced frequency lines (None: 1, 2, …).
    H : array_like of complex, shape (n_lines, n_resp, n_ref)
        FRFs.
    U : array_like of complex, shape (n_lines, n_resp, n_cases)
        Linear response spectra, one column per case.

    Returns
    -------
    numpy.ndarray of complex, shape (n_lines, n_ref, n_cases)
        The forces ForceFinder estimates.
    """
    freq, H, U = _check(freq, H, U, "U", power=False)
    return _per_case(freq, H, U, lambda s: s.manual_inverse(method="standard", use_transformation=False))


def threshold(freq, H, U, cond):
    """Forces by ``manual_inverse(method='threshold')``: ``pinv(H, rcond=1/cond) u``.

    Parameters
    ----------
    freq, H, U
        As in :func:`standard`.
    cond : float
        The condition-number threshold: singular values below ``σ_max / cond``
        are dropped.

    Returns
    -------
    numpy.ndarray of complex, shape (n_lines, n_ref, n_cases)
    """
    freq, H, U = _check(freq, H, U, "U", power=False)
    return _per_case(freq, H, U, lambda s: s.manual_inverse(method="threshold", cond_num_threshold=cond,
                                                            use_transformation=False))


def tikhonov(freq, H, U, lam):
    """Forces by ``manual_inverse(method='tikhonov', regularization_parameter=lam)``.

    ForceFinder's convention: ``f = (Hᴴ H + μ I)⁻¹ Hᴴ u`` with ``μ = lam``
    (SVD filter ``σ / (σ² + lam)``; lam is *not* squared).

    Parameters
    ----------
    freq, H, U
        As in :func:`standard`.
    lam : float or array_like of float, shape (n_lines,)
        The regularisation parameter, for all lines or per line.

    Returns
    -------
    numpy.ndarray of complex, shape (n_lines, n_ref, n_cases)
    """
    freq, H, U = _check(freq, H, U, "U", power=False)
    lam = _lam(lam, H.shape[0])
    return _per_case(freq, H, U, lambda s: s.manual_inverse(method="tikhonov", regularization_parameter=lam,
                                                            use_transformation=False))


def truncation(freq, H, U, keep):
    """Forces by ``manual_inverse(method='truncation', num_retained_values=keep)``.

    Truncated SVD keeping the ``keep`` largest singular values per line.

    Parameters
    ----------
    freq, H, U
        As in :func:`standard`.
    keep : int or array_like of int, shape (n_lines,)
        Number of singular values kept, for all lines or per line.

    Returns
    -------
    numpy.ndarray of complex, shape (n_lines, n_ref, n_cases)
    """
    freq, H, U = _check(freq, H, U, "U", power=False)
    keep = _keep(keep, H.shape[0])
    return _per_case(freq, H, U, lambda s: s.manual_inverse(method="truncation", num_retained_values=keep,
                                                            use_transformation=False))


def _lam(lam, n_lines):
    lam = np.asarray(lam, dtype=float)
    if lam.ndim == 0 or lam.shape == (n_lines,):
        if not np.all(np.isfinite(lam)) or np.any(lam < 0):
            raise ValueError("lam must be finite and >= 0")
        return lam if lam.ndim == 0 else lam.copy()
    raise ValueError(f"lam must be a scalar or (n_lines,) = ({n_lines},), got shape {lam.shape}")


def _keep(keep, n_lines):
    k = np.asarray(keep)
    if not (k.ndim == 0 or k.shape == (n_lines,)):
        raise ValueError(f"keep must be a scalar or (n_lines,) = ({n_lines},), got shape {k.shape}")
    if not np.issubdtype(k.dtype, np.integer) or np.any(k < 0):
        raise ValueError("keep must be integers >= 0 (ForceFinder casts to int and would truncate)")
    return k.copy()


# ---------------------------------------------------------------------------
# manual inverses, power spectra (CSD matrices)
# ---------------------------------------------------------------------------


def _power(freq, H, S, **kwargs):
    freq, H, S = _check(freq, H, S, "S", power=True)
    lab = _Labels(H.shape[1], H.shape[2])
    spr = _power_spr(freq, H, S, lab)
    spr.manual_inverse(use_transformation=False, use_buzz=False, **kwargs)
    return _power_force(spr, lab)


def power_standard(freq, H, S):
    """Force CSD by ``PowerSourcePathReceiver.manual_inverse(method='standard')``.

    ``S_ff = H⁺ S H⁺ᴴ`` with ``H⁺ = pinv(H)``.

    Parameters
    ----------
    freq : array_like of float, shape (n_lines,) or None
        Evenly spaced frequency lines.
    H : array_like of complex, shape (n_lines, n_resp, n_ref)
        FRFs.
    S : array_like of complex, shape (n_lines, n_resp, n_resp)
        Response CSD matrices (Hermitian).

    Returns
    -------
    numpy.ndarray of complex, shape (n_lines, n_ref, n_ref)
    """
    return _power(freq, H, S, method="standard")


def power_tikhonov(freq, H, S, lam):
    """Force CSD with ForceFinder's Tikhonov inverse (``μ = lam``, as :func:`tikhonov`).

    Returns
    -------
    numpy.ndarray of complex, shape (n_lines, n_ref, n_ref)
    """
    return _power(freq, H, S, method="tikhonov", regularization_parameter=_lam(lam, np.shape(H)[0]))


def power_truncation(freq, H, S, keep):
    """Force CSD with ForceFinder's truncated SVD inverse (``keep`` as :func:`truncation`).

    Returns
    -------
    numpy.ndarray of complex, shape (n_lines, n_ref, n_ref)
    """
    return _power(freq, H, S, method="truncation", num_retained_values=_keep(keep, np.shape(H)[0]))


# ---------------------------------------------------------------------------
# automatic parameter choice
# ---------------------------------------------------------------------------


def l_curve_tikhonov(freq, H, U, n_values=100, l_curve_type="standard", optimality_condition="curvature"):
    """ForceFinder's ``auto_tikhonov_by_l_curve``: the lam it chooses and the forces.

    Parameters
    ----------
    freq, H, U
        As in :func:`standard`.
    n_values : int
        Grid size (``number_regularization_values``), geometric from σ_min to σ_max.
    l_curve_type : {'standard', 'forces'}
        ForceFinder's L-curve (residual vs penalty, or lam vs penalty).
    optimality_condition : {'curvature', 'distance'}
        ForceFinder's corner rule.

    Returns
    -------
    lam : numpy.ndarray of float, shape (n_lines, n_cases)
        The chosen parameter (``μ = lam`` in ``(HᴴH + μI)⁻¹Hᴴ``), per line and case.
    forces : numpy.ndarray of complex, shape (n_lines, n_ref, n_cases)
    """
    freq, H, U = _check(freq, H, U, "U", power=False)
    return _per_case(freq, H, U, lambda s: s.auto_tikhonov_by_l_curve(
        number_regularization_values=n_values, l_curve_type=l_curve_type,
        optimality_condition=optimality_condition, use_transformation=False), "regularization_parameter")


def cv_tikhonov(freq, H, U, n_values=100):
    """ForceFinder's ``auto_tikhonov_by_cv_rse`` (leave-one-response-out): lam and forces.

    Returns
    -------
    lam : numpy.ndarray of float, shape (n_lines, n_cases)
    forces : numpy.ndarray of complex, shape (n_lines, n_ref, n_cases)
    """
    freq, H, U = _check(freq, H, U, "U", power=False)
    return _per_case(freq, H, U, lambda s: s.auto_tikhonov_by_cv_rse(
        number_regularization_values=n_values, cross_validation_type="loocv", use_transformation=False),
        "regularization_parameter")


def l_curve_truncation(freq, H, U, optimality_condition="distance"):
    """ForceFinder's ``auto_truncation_by_l_curve``: the number kept per line and the forces.

    Returns
    -------
    keep : numpy.ndarray of int, shape (n_lines, n_cases)
    forces : numpy.ndarray of complex, shape (n_lines, n_ref, n_cases)
    """
    freq, H, U = _check(freq, H, U, "U", power=False)
    curvature_method = "numerical" if optimality_condition == "curvature" else None
    keep, forces = _per_case(freq, H, U, lambda s: s.auto_truncation_by_l_curve(
        optimality_condition=optimality_condition, curvature_method=curvature_method,
        use_transformation=False), "number_retained_values")
    return keep.astype(int), forces


def power_l_curve_tikhonov(freq, H, S, n_values=100):
    """``PowerSourcePathReceiver.auto_tikhonov_by_l_curve``: lam per line and the force CSD.

    The L-curve of the power form uses Frobenius norms of the CSD residual
    ``S - H S_ff Hᴴ`` and of ``S_ff``.

    Returns
    -------
    lam : numpy.ndarray of float, shape (n_lines,)
    forces : numpy.ndarray of complex, shape (n_lines, n_ref, n_ref)
    """
    freq, H, S = _check(freq, H, S, "S", power=True)
    lab = _Labels(H.shape[1], H.shape[2])
    spr = _power_spr(freq, H, S, lab)
    spr.auto_tikhonov_by_l_curve(number_regularization_values=n_values, use_transformation=False, use_buzz=False)
    return np.asarray(spr.inverse_settings["regularization_parameter"], dtype=float), _power_force(spr, lab)


# ---------------------------------------------------------------------------
# benchmark
# ---------------------------------------------------------------------------


def run_forcefinder_benchmark(H, U, method="tikhonov", lam=None, repeats=1, include_build=False):
    """Seconds for one full ForceFinder estimation of all cases of ``U``.

    ForceFinder's linear form takes one response vector per object, so one
    estimation is ``n_cases`` LinearSourcePathReceiver objects, each solved
    with the chosen method. By default only the inverse calls are timed:
    building an object (SDynPy's coordinate indexing of the FRFs) costs far
    more than its solve (about 10 s against 0.3 s for 256 lines, 120
    responses, 48 references on one core) and is bookkeeping, not the
    estimation; ``include_build=True`` counts it too.

    Parameters
    ----------
    H : array_like of complex, shape (n_lines, n_resp, n_ref)
    U : array_like of complex, shape (n_lines, n_resp, n_cases)
    method : {'tikhonov', 'standard', 'truncation', 'l_curve'}
        ``manual_inverse`` with that method, or ``auto_tikhonov_by_l_curve``
        (100 values, ForceFinder's defaults).
    lam : float, optional
        The Tikhonov parameter (default: 1e-3 · mean σ_max²); the number kept for
        'truncation' is ``n_ref // 2``.
    repeats : int
        The best of this many runs of each case's inverse is taken.
    include_build : bool
        Whether building each case's object is counted.

    Returns
    -------
    float
        Seconds: the sum over cases of the best inverse time (plus the builds).
    """
    freq, H, U = _check(None, H, U, "U", power=False)
    n_lines, n_resp, n_ref = H.shape
    lab = _Labels(n_resp, n_ref)
    frf = _frf_array(freq, H, lab)
    if lam is None:
        lam = 1e-3 * float(np.mean(np.linalg.svd(H, compute_uv=False)[:, 0] ** 2))
    calls = {
        "tikhonov": lambda s: s.manual_inverse(method="tikhonov", regularization_parameter=lam, use_transformation=False),
        "standard": lambda s: s.manual_inverse(method="standard", use_transformation=False),
        "truncation": lambda s: s.manual_inverse(method="truncation", num_retained_values=n_ref // 2,
                                                 use_transformation=False),
        "l_curve": lambda s: s.auto_tikhonov_by_l_curve(use_transformation=False),
    }
    if method not in calls:
        raise ValueError(f"method must be one of {sorted(calls)}, got {method!r}")
    call = calls[method]
    total = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for c in range(U.shape[2]):
            t0 = time.perf_counter()
            spr = _linear_spr(freq, H, U[:, :, c], lab, frf)
            build = time.perf_counter() - t0
            best = np.inf
            for _ in range(repeats):
                t0 = time.perf_counter()
                call(spr)
                spr.force  # noqa: B018 - the SpectrumArray the user reads
                best = min(best, time.perf_counter() - t0)
            total += best + (build if include_build else 0.0)
    return total
