"""Hybrid models: System Equivalent Model Mixing (SEMM) and expansion.

System Equivalent Model Mixing (Klaassen, van der Seijs, de Klerk, "System
equivalent model mixing", MSSP 105, 2018) mixes a *numerical* model, known on
many DoFs, with an *overlay*, an FRF measured on a subset of them, into one
hybrid FRF on the numerical model's DoFs that reproduces the measurement.
It is an LM-FBS coupling of three models on the same lines:

- the *parent* ``Y_par``: the numerical model on all its DoFs (outputs ``o``,
  inputs ``i``);
- the *removed* model ``Y_rem``, subtracted (decoupled): the numerical model
  at the overlay's channels ``b_o`` and impacts ``b_i``;
- the *overlay* ``Y_ov``: the measurement at ``b_o × b_i``.

With ``D = Y_rem − Y_ov`` and ``A⁺`` the Moore–Penrose pseudo-inverse, per line:

- **basic** (paper eq. 21; the interface is the overlay DoFs)::

      Y_SEMM = Y_par − Y_par[:, b_i] · Y_rem⁺ · D · Y_rem⁺ · Y_par[b_o, :]

- **fully extended** (eq. 31; every DoF of the numerical model is boundary,
  so the measurement is spread over all of them in the least-squares sense)::

      Y_SEMM = Y_par − Y_par · Y_par[b_o, :]⁺ · D · Y_par[:, b_i]⁺ · Y_par

  ``Y_par[b_o, :]`` is the *compatibility operator* (its rows are the overlay
  channels), ``Y_par[:, b_i]`` the *equilibrium operator* (its columns are
  the overlay impacts).
- **fully extended with SVD filtering** (the paper's singular-value
  truncation of both operators): the same expression with truncated
  pseudo-inverses, ``red_comp`` smallest singular values of the compatibility
  operator and ``red_eq`` smallest of the equilibrium operator dropped on
  every line: the weakest directions of each operator, where the inverse
  amplifies the overlay's noise most, are left out of the fit.

One fused Rust pass over the lines computes ``Y_SEMM`` (``fbsfast-core``'s
``hybrid`` module): per line the operators and ``D`` are formed from ``Y`` in
the task's workspace (no gathered copies in memory), each pseudo-inverse is
applied through the kernels' factorisation policy — a certified thin QR for
a full-rank rectangular operator (the same answer as the SVD pseudo-inverse
to rounding), the truncated SVD otherwise — and the products run through the
thin impact side: ``(Y · Y[b_o, :]⁺ D) · (Y[:, b_i]⁺ Y)``, whose columns at
the impacts are exactly the identity's where nothing is truncated.

Per-line channel *weights* ``w`` (``(n_lines, n_channels)``, ≥ 0) scale the
compatibility equations' rows by ``√w``: ``(√W C)⁺ √W D`` is the weighted
least-squares fit of the overlay channels (basic SEMM: the rows of ``Y_rem``,
``D`` and ``Y_par[b_o, :]``, so both of its ``Y_rem⁺`` are weighted); a zero
weight drops the channel on that line, constant weights change nothing.

Scale: each operator is formed, per line, times a power of two that brings
its largest entry to about 1 where it is outside 1e-100 … 1e100 (with its
right-hand side: the result is invariant), so ``semm(s·Y, s·Y_ov) =
s·semm(Y, Y_ov)`` to rounding for ``s`` from 1e-300 to 1e300; the
consistency check scales each line likewise and forms its ratios of squares
on scaled values.

Expansion: :func:`expand` (an FRF on unmeasured DoFs by SEMM) and
:func:`serep` (SEREP of mode shapes, ``T = Φ Φ_m⁺``).

Differences from pyFBS 1.0.7 (``pyfbs.expansion.semm``): there the branch
``elif semm_type == "fully-extend" or "extended":`` is always true, so
``semm_type="fully-extend-svd"`` runs plain fully extended SEMM and ignores
``red_comp``/``red_eq``; and its docstring says they count the *largest*
singular values left out while its ``tpinv(..., mode="remove")`` drops the
*smallest*. Here ``"fully-extend-svd"`` truncates, and ``red_comp``/``red_eq``
are the numbers of the **smallest** singular values dropped (pyFBS's code,
not its docstring). pyFBS's basic type inverts ``Y_rem`` with ``inv`` on one
side and ``pinv`` on the other; here both are pseudo-inverses (the same where
``Y_rem`` is square and invertible, and defined where it is not).
"""

from ._consistency import ConsistencyReport, consistency
from ._semm import KINDS, expand, semm
from ._serep import serep

__all__ = ["KINDS", "semm", "expand", "consistency", "ConsistencyReport", "serep"]
