"""The Monte Carlo cross-check of the first-order propagation (the method:
the package docstring): :func:`monte_carlo`, in one Rust call, and its
statistics (:class:`MonteCarlo`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..coupling.assembly import Assembly
from ..coupling.sensitivity import study_options
from ..data.frf import FRF
from ..data.options import SolveOptions
from ._frf_uncertainty import checked_array, sampled_entries
from ._parts import Part, checked_uncertainty, query_names, query_parts


@dataclass(frozen=True)
class MonteCarlo:
    """Monte Carlo statistics of a coupled FRF over ``n`` samples: complex
    ``mean`` and ``std`` (``√(mean |Y − mean|²)``), ``magnitude_std`` (of
    ``|Y|``) and ``percentiles`` of ``|Y|`` ``(len(q), n_lines, p, q)`` at
    the levels ``q`` (percent); ``samples`` ``(n, n_lines, p, q)`` when kept;
    ``frf`` the nominal coupling."""

    frf: FRF
    mean: np.ndarray
    std: np.ndarray
    magnitude_std: np.ndarray
    percentiles: np.ndarray
    q: tuple[float, ...]
    n: int
    seconds: float
    samples: np.ndarray | None = None

    def percentile(self, level: float) -> np.ndarray:
        """The percentile ``level`` (one of :attr:`q`) of ``|Y|`` per line."""
        if level not in self.q:
            raise ValueError(f"percentile {level!r} was not computed; levels: {self.q}")
        return self.percentiles[self.q.index(level)]


def _maps(part: Part, p: int, q: int, sign: float) -> tuple[np.ndarray, ...]:
    """The part's rows and columns as CSR maps into ``G = [[D, x], [y, Cc]]``
    (rows: the ``p`` outputs then the constraints; columns: the ``q`` inputs
    then the constraints); the sign of a decoupled part on the rows."""
    rows = np.concatenate([part.E_o, part.B_r], axis=0) * sign     # (p + m, r)
    cols = np.concatenate([part.E_i.T, part.B_c], axis=0)          # (q + m, c)

    def csr(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = a.T                                                     # one row per entry of the block
        nz = t != 0
        ptr = np.concatenate([[0], np.cumsum(nz.sum(axis=1))]).astype(np.int64)
        to = np.nonzero(nz)[1].astype(np.int64)
        return ptr, to, np.ascontiguousarray(t[nz], dtype=float)

    return (*csr(rows), *csr(cols))


def monte_carlo(asm: Assembly, outputs: Sequence[str] | str, inputs: Sequence[str] | str,
                uncertainty: Mapping[str, Any], n: int = 1000, seed: int | None = 0, *,
                q: Sequence[float] = (2.5, 50.0, 97.5), common_random_numbers: bool = False,
                keep_samples: bool = False, method: str | None = None, threads: int | None = None,
                options: SolveOptions | None = None, **solve: Any) -> MonteCarlo:
    """Monte Carlo statistics of the coupled FRF under the FRF errors of
    ``uncertainty`` (as :func:`propagate`), in one Rust call.

    Each sample perturbs every needed entry of each uncertain substructure
    (its rows at the outputs and interface, columns at the inputs and
    interface) by an independent complex circular Gaussian of variance
    ``E|δH|²`` and, where the model has gain errors, by ``H[j, l] (ε_j +
    ε_l)`` with one circular Gaussian gain error per output channel and per
    input (the row's or column's common factor): the perturbation enters the blocks of the interface problem
    through the same signed Boolean maps as the FRF itself, and each
    (sample, line) is solved like a coupling line. A task is one line with
    all its samples, so mean, standard deviations and percentiles are
    computed in the core without holding the samples (``n × n_lines × p ×
    q``) unless ``keep_samples``.

    Parameters
    ----------
    n : int
        Samples (≥ 2).
    seed : int or None
        The random streams: sample ``s`` of line ``k`` has its own stream
        keyed by ``(seed, s, k)`` — the results do not depend on
        ``threads``. None draws a fresh seed.
    q : percent levels of the percentiles of ``|Y|``.
    common_random_numbers : bool
        One random pattern per sample for every line (keyed by ``(seed,
        s)``), scaled by each line's σ: each line's statistics are still
        exact, but the lines' Monte Carlo errors are correlated (smooth
        bands across frequency).
    keep_samples : keep the samples ``(n, n_lines, p, q)`` in the result.
    method, threads, options, **solve
        Solve options (``method="lu"`` by default).
    """
    import time

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"n must be an integer >= 2 (samples), got {n!r}")
    qa = checked_array(q, "q", nonnegative=False)
    if qa.ndim > 1:
        raise ValueError(f"q must be a sequence of percent levels, got shape {qa.shape}")
    levels = tuple(float(x) for x in qa.reshape(-1))
    if any(not 0 <= x <= 100 for x in levels):
        raise ValueError(f"percentile levels q must be in [0, 100], got {levels}")
    if seed is None:
        seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0])
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
        raise ValueError(f"seed must be an integer in [0, 2**64) or None, got {seed!r}")
    t0 = time.perf_counter()
    unc = checked_uncertainty(asm, uncertainty)
    out_names, in_names = query_names(asm, outputs, inputs)
    opts = study_options(options, method, threads=threads, **solve).check(asm.n_pairs)
    nominal = asm.couple(out_names, in_names, options=opts)
    p, qn = len(out_names), len(in_names)
    parts = []
    for part in query_parts(asm, out_names, in_names, list(unc)):
        if not part.rows or not part.cols:
            continue
        sign = -1.0 if asm.is_negated(part.name) else 1.0
        std, H, rg, cg = sampled_entries(unc[part.name], part)
        parts.append((*_maps(part, p, qn, sign), std, H, rg, cg))
    # one core call, the blocks read in place line by line
    mean, std, mstd, pct, samples = asm.sampled_statistics(out_names, in_names, parts, int(n), int(seed),
                                                           bool(common_random_numbers), list(levels),
                                                           bool(keep_samples), opts)
    return MonteCarlo(nominal, mean, std, mstd, pct, levels, int(n), time.perf_counter() - t0, samples)
