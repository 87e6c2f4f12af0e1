"""Shared helpers of the fbsfast test suite.

Everything here is plain numpy: references are written the way FBS users
write them (pyFBS-style expressions on frequency-first stacks
``(n_lines, rows, cols)``), so that the tests compare fbsfast with an
independent implementation and never with itself.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

# A relative PYTHONPATH (``PYTHONPATH=python`` in a checkout) made absolute: the
# subprocesses some tests start in another folder (cwd="/") then import the same
# fbsfast as this process, not another one installed on the machine.
if os.environ.get("PYTHONPATH"):
    os.environ["PYTHONPATH"] = os.pathsep.join(
        str(Path(p).resolve()) for p in os.environ["PYTHONPATH"].split(os.pathsep) if p)

# ---------------------------------------------------------------------------
# fixtures and error measures
# ---------------------------------------------------------------------------


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator (a fresh one per test: tests do not depend on order)."""
    return np.random.default_rng(20240611)


def rel_err(a, b) -> float:
    """Largest per-line relative Frobenius error ``||a - b||_F / ||b||_F``.

    ``a`` and ``b`` are ``(..., rows, cols)`` (a 2-D array is one line, a
    1-D array one vector). A line where ``b`` is exactly zero is measured
    absolutely (``||a||_F``), so a zero reference still has to be matched.
    """
    a = np.asarray(a)
    b = np.asarray(b)
    assert a.shape == b.shape, f"shape {a.shape} != reference shape {b.shape}"
    if b.ndim == 1:
        a, b = a[None, :, None], b[None, :, None]
    elif b.ndim == 2:
        a, b = a[None], b[None]
    num = np.linalg.norm(a - b, axis=(-2, -1))
    den = np.linalg.norm(b, axis=(-2, -1))
    den = np.where(den == 0, 1.0, den)
    out = num / den
    # NaN anywhere must fail any "<=" assertion.
    if not np.all(np.isfinite(out)):
        return float("inf")
    return float(np.max(out))


# ---------------------------------------------------------------------------
# random stacks
# ---------------------------------------------------------------------------


def crandn(rng: np.random.Generator, shape) -> np.ndarray:
    """Complex Gaussian array (unit variance per part)."""
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def random_stack(rng, nf: int, m: int, n: int | None = None) -> np.ndarray:
    """A random complex ``(nf, m, n)`` stack."""
    return crandn(rng, (nf, m, m if n is None else n))


def random_sym(rng, nf: int, n: int) -> np.ndarray:
    """A random complex *symmetric* (``Y = Yᵀ``, not Hermitian) stack, as
    reciprocal receptances are."""
    x = crandn(rng, (nf, n, n))
    return x + x.transpose(0, 2, 1)


def random_unitary(rng, nf: int, n: int) -> np.ndarray:
    """``(nf, n, n)`` random unitary matrices (Haar), from the QR of a complex
    Gaussian with the phases of R's diagonal moved into Q."""
    q, r = np.linalg.qr(crandn(rng, (nf, n, n)))
    d = np.diagonal(r, axis1=-2, axis2=-1)
    return q * (d / np.abs(d))[:, None, :]


def with_singular_values(rng, s, m: int, n: int) -> np.ndarray:
    """``U diag(s) Vᴴ`` per line with random unitary ``U`` (m×m), ``V`` (n×n).

    ``s`` is ``(k,)`` (the same for every line; then one line) or
    ``(nf, k)``, ``k <= min(m, n)``; missing singular values are zero, so
    this builds rank-deficient stacks too.
    """
    s = np.atleast_2d(np.asarray(s, dtype=float))
    nf, k = s.shape
    assert k <= min(m, n)
    u = random_unitary(rng, nf, m)[:, :, :k]
    v = random_unitary(rng, nf, n)[:, :, :k]
    return (u * s[:, None, :]) @ v.conj().transpose(0, 2, 1)


def log_singular_values(k: int, cond: float, smax: float = 1.0) -> np.ndarray:
    """``k`` singular values log-spaced from ``smax`` to ``smax / cond``."""
    return smax * np.logspace(0.0, -np.log10(cond), k)


def ill_conditioned_stack(rng, nf: int, n: int, cond: float = 1e12) -> np.ndarray:
    """``(nf, n, n)`` with singular values log-spaced over ``cond`` per line."""
    return with_singular_values(rng, np.tile(log_singular_values(n, cond), (nf, 1)), n, n)


# ---------------------------------------------------------------------------
# numpy references
# ---------------------------------------------------------------------------


def blockdiag(stacks) -> np.ndarray:
    """``blockdiag(Y_A, Y_B, …)`` per line of a list of ``(nf, n_i, n_i)``."""
    nf = stacks[0].shape[0]
    n = sum(s.shape[-1] for s in stacks)
    out = np.zeros((nf, n, n), dtype=complex)
    o = 0
    for s in stacks:
        k = s.shape[-1]
        out[:, o : o + k, o : o + k] = s
        o += k
    return out


def lm_fbs_ref(Y, Bu, Bf=None, G=None, pinv=None) -> np.ndarray:
    """``Y - Y Bfᵀ pinv(Bu Y Bfᵀ + G) Bu Y`` (pyFBS), ``Y`` the block diagonal.

    ``G`` is an ``(nf, m, m)`` or broadcastable interface flexibility;
    ``pinv`` the pseudo-inverse to use (default ``np.linalg.pinv``), e.g. a
    truncated one from :func:`pinv_ref`.
    """
    Bf = Bu if Bf is None else Bf
    pinv = np.linalg.pinv if pinv is None else pinv
    Bu = np.asarray(Bu)
    Bf = np.asarray(Bf)
    C = Bu @ Y @ Bf.T
    if G is not None:
        C = C + G
    return Y - Y @ Bf.T @ pinv(C) @ Bu @ Y


def swap(a):
    return np.swapaxes(a, -1, -2)


def svd_pinv(a, keep) -> np.ndarray:
    """Pseudo-inverse from numpy's SVD keeping the ``keep[l]`` largest
    singular values of line ``l``: ``V_r Σ_r⁻¹ U_rᴴ``."""
    a = np.asarray(a, dtype=complex)
    u, s, vh = np.linalg.svd(a, full_matrices=False)
    keep = np.broadcast_to(np.asarray(keep), s.shape[:-1])
    idx = np.arange(s.shape[-1])
    mask = idx < keep[..., None]
    inv_s = np.where(mask, 1.0 / np.where(mask, s, 1.0), 0.0)
    return swap(vh).conj() @ (inv_s[..., :, None] * swap(u).conj())


def kept_count(s, rtol=None, atol=None, rank=None, trunc=None, mode="remove") -> np.ndarray:
    """The documented truncation rule (docs/concepts.md), written independently:
    keep ``s > atol + rtol·s_max`` and at most the count rule's number."""
    s = np.asarray(s)
    k = s.shape[-1]
    if rtol is None:
        rtol = 0.0 if atol is not None else 1e-15
    atol = 0.0 if atol is None else atol
    cutoff = atol + rtol * s[..., :1]
    by_value = np.sum(s > cutoff, axis=-1)
    if rank is not None:
        by_count = min(rank, k)
    elif trunc is not None:
        by_count = min(trunc, k) if mode == "keep" else max(k - trunc, 0)
    else:
        by_count = k
    return np.minimum(by_value, by_count)


def pinv_ref(a, rcond=None, rtol=None, atol=None, rank=None, trunc=None, mode="remove") -> np.ndarray:
    """numpy reference of ``fbsfast.pinv`` for each truncation option.

    The default and ``rcond``/``rtol`` alone are ``np.linalg.pinv`` itself;
    ``atol``, ``rank`` and ``trunc`` use a hand SVD pseudo-inverse with the
    rule of :func:`kept_count`.
    """
    if rcond is not None:
        rtol = rcond
    if atol is None and rank is None and trunc is None:
        return np.linalg.pinv(a) if rtol is None else np.linalg.pinv(a, rcond=rtol)
    s = np.linalg.svd(np.asarray(a, dtype=complex), compute_uv=False)
    return svd_pinv(a, kept_count(s, rtol=rtol, atol=atol, rank=rank, trunc=trunc, mode=mode))


def tpinv_pyfbs(a, trunc=0, mode="remove") -> np.ndarray:
    """pyFBS ``tpinv`` (truncated pinv by count), re-implemented in numpy.

    ``n = k - trunc`` singular values are kept for ``"remove"``, ``n =
    trunc`` for ``"keep"``; the pseudo-inverse is
    ``Vh[:n]ᴴ @ (U[:, :n]ᴴ / s[:n, None])`` per line, with no threshold.
    """
    u, s, vh = np.linalg.svd(np.asarray(a, dtype=complex), full_matrices=False)
    k = s.shape[-1]
    n = k - trunc if mode == "remove" else trunc
    vr = swap(vh[..., :n, :]).conj()  # (..., N, n)
    uh_scaled = swap(u[..., :, :n].conj() / s[..., None, :n])  # (..., n, M)
    return vr @ uh_scaled
