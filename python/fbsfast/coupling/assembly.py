"""Assemblies of labelled substructures: coupling and decoupling.

``Assembly`` holds substructures by name (labelled :class:`~fbsfast.FRF`
objects, measured or synthesised), connections between their DoFs by label
(rigid, springs, bushings: :mod:`fbsfast.models.connectors`) and answers, from one
per-line factorisation of the interface problem, the coupled FRFs between
chosen outputs and inputs (eqs. 4.1–4.6) — only the requested blocks are
read and computed, never the full matrix. Transfer path analysis of the
coupled model lives in :mod:`fbsfast.coupling.paths`, connector studies in
:mod:`fbsfast.coupling.sensitivity`, identification in
:mod:`fbsfast.coupling.identification`; the :class:`Assembly` methods of the
same names call them.

The coupling is LM-FBS: for the pairs of connected DoFs, ``Bu`` is signed
Boolean (+1 on the first substructure, −1 on the second; one +1 for a
connection to ground), ``Bf = Bu``, and ``Γ = K⁻¹`` holds the connectors'
flexibility. With two substructures this is the thesis' eq. 4.1,
``Cc = H_A[ca,ca] + H_B[cb,cb] + K⁻¹``. The core's coupling problem (index
maps, signs, ``Γ``) is built once per layout and reused by every query
until a substructure or a connection is added.

Signs: the interface force ``λ_k`` of a pair is the force the connection
applies on the pair's second DoF (``−λ_k`` on the first); for a spring,
``λ = K (u_a − u_b)``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal, overload

import numpy as np

from .. import _core
from ..data import dofs
from ..data._arrays import readable, resolve_threads
from ..data.frf import FRF, LINE_RTOL, QUANTITIES, check_rtol, check_same_lines
from ..data.info import SolveInfo
from ..data.options import SolveOptions, solve_options
from ..io import HDF5Writer, LazyFRF
from ..models.connectors import Connector, Rigid
from .diagnosis import InterfaceDiagnostics
from .paths import (
    interface_forces,
    motion_transmissibility,
    path_contributions,
    response,
    response_psd,
    transmissibility,
)
from .sensitivity import sensitivity, sweep

__all__ = ["Assembly", "Connection", "couple", "decouple", "SEP"]

SEP = "/"

#: what a DoF must be for a query: an output (a row of its FRF) or an input (a column)
KINDS = {"output": "row", "input": "col"}


@dataclass
class Connection:
    """Pairs ``(a_dofs[i], b_dofs[i])`` of DoFs joined by one connector."""

    a: str
    a_dofs: list[str]
    b: str | None
    b_dofs: list[str]
    connector: Connector
    name: str

    @property
    def pair_labels(self) -> list[str]:
        """``name:a_label>b_label`` for each pair (``>ground`` to the ground)."""
        return [f"{self.name}:{x}>{y if self.b is not None else 'ground'}" for x, y in zip(self.a_dofs, self.b_dofs)]


@dataclass
class _Sub:
    frf: FRF
    negate: bool
    dof_labels: list[str]  # the substructure's DoF set: outputs, then inputs not among them
    row_map: list[int]     # per DoF: output index or -1
    col_map: list[int]     # per DoF: input index or -1
    index: dict[str, int]  # label -> position in dof_labels (thousands of channels: no list scans)
    offset: int = 0

    @classmethod
    def of(cls, frf: FRF, negate: bool) -> _Sub:
        o = {x: i for i, x in enumerate(frf.outputs)}
        labels = list(frf.outputs) + [x for x in frf.inputs if x not in o]
        i_ = {x: i for i, x in enumerate(frf.inputs)}
        return cls(frf, negate, labels, [o.get(x, -1) for x in labels], [i_.get(x, -1) for x in labels],
                   {x: k for k, x in enumerate(labels)})


class Assembly:
    """Substructures joined at labelled DoFs.

    >>> asm = Assembly()
    >>> asm.add("A", frf_a).add("B", frf_b)
    >>> asm.connect("A", ["1:+X", "1:+Y"], "B", ["7:+X", "7:+Y"], Spring(1e6))
    >>> Yc = asm.couple(outputs=["B/mic:S"], inputs=["A/ti:+Z"])

    DoFs are named ``substructure/NODE:DIR``; the plain ``NODE:DIR`` is
    accepted where it is unique among the substructures. A reversed label
    (``A/1:-X``) names the same DoF as ``A/1:+X``: results are labelled and
    given in the canonical (``+``) frame; use :meth:`FRF.values
    <fbsfast.FRF.values>` for the numbers along the directions asked.

    Parameters
    ----------
    freq_rtol : float, default :data:`fbsfast.data.frf.LINE_RTOL` (1e-5)
        How far the frequency lines of two substructures may differ and
        still be the same lines: ``|f_a - f_b| <= min(freq_rtol * |f|,
        0.01 * line spacing)`` on every line (the first substructure's lines
        are used). 1e-5 covers the 6 significant digits of UFF ASCII files;
        0 demands equal lines. Must be in [0, 0.01).

    Partial substructures (an FRF with a ``present`` mask, e.g. an
    incomplete UFF matrix) are accepted: a query that needs a missing entry
    (the interface block, or the requested outputs/inputs against the
    interface) raises a ``ValueError`` naming it; entries it does not need
    are never read.
    """

    def __init__(self, *, freq_rtol: float = LINE_RTOL) -> None:
        self.freq_rtol = check_rtol(freq_rtol, "Assembly: freq_rtol")
        self._subs: dict[str, _Sub] = {}
        self._connections: list[Connection] = []
        self._freq: np.ndarray | None = None
        self._problem: _core.CouplingProblem | None = None

    # ------------------------------------------------------------ building
    def add(self, name: str, frf: Any, *, negate: bool = False, outputs: Sequence[str] | None = None,
            inputs: Sequence[str] | None = None, freq: Any = None, quantity: str | None = None,
            present: Any = None) -> Assembly:
        """Add substructure ``name``.

        Parameters
        ----------
        name : str
            The substructure's name (no ``/``).
        frf : FRF, LazyFRF or array_like
            An :class:`~fbsfast.FRF`; a :class:`~fbsfast.io.LazyFRF` (an
            HDF5 file, read chunk by chunk by :meth:`couple_to_hdf5`); or a
            plain array ``(n_lines, n_outputs, n_inputs)`` (pyFBS layout)
            with ``outputs``, ``inputs`` and ``freq`` given.
        negate : bool
            Add ``−Y``: the residual substructure of a decoupling (eq. 4.1
            with a negated admittance removes it from an assembly).
        outputs, inputs : sequence of str
            The array's DoF labels (only with an array).
        freq : array_like
            The array's frequencies in Hz (only with an array).
        quantity : str, optional
            The array's quantity (default ``"receptance"``; only with an array).
        present : (n_outputs, n_inputs) bool array, optional
            Which entries of the array were measured (only with an array).
        """

        if not isinstance(name, str) or not name or SEP in name:
            raise ValueError(f"substructure name must be a non-empty string without {SEP!r}, got {name!r}")
        if name in self._subs:
            raise ValueError(f"substructure {name!r} is already in the assembly")
        extra = {k: v for k, v in (("outputs", outputs), ("inputs", inputs), ("freq", freq),
                                   ("quantity", quantity), ("present", present)) if v is not None}
        if isinstance(frf, (FRF, LazyFRF)):
            if extra:
                raise ValueError(f"substructure {name!r}: {', '.join(extra)} given with an {type(frf).__name__}, "
                                 "which carries its own; they are only for a plain array")
        else:
            frf = _array_frf(name, frf, outputs, inputs, freq, quantity, present)
        if self._freq is None:
            self._freq = frf.freq
        else:
            check_same_lines(self._freq, frf.freq, f"substructure {name!r} against {next(iter(self._subs))!r}",
                             rtol=self.freq_rtol)
        if self._subs and frf.quantity != next(iter(self._subs.values())).frf.quantity:
            raise ValueError(f"substructure {name!r} is {frf.quantity}; the others are "
                             f"{next(iter(self._subs.values())).frf.quantity} (convert with .to())")
        self._subs[name] = _Sub.of(frf, negate)
        self._problem = None
        return self

    def connect(self, a: str, a_dofs: Sequence[str] | str, b: str | None = None,
                b_dofs: Sequence[str] | str | None = None, connector: Connector | None = None,
                name: str | None = None) -> Assembly:
        """Join DoF ``a_dofs[i]`` of ``a`` to ``b_dofs[i]`` of ``b`` (the same
        labels if omitted), or to the ground if ``b`` is None, through
        ``connector`` (rigid by default)."""
        a_list = [a_dofs] if isinstance(a_dofs, str) else list(a_dofs)
        if b is None:
            if b_dofs is not None:
                raise ValueError("b_dofs given for a connection to the ground (b=None)")
            b_list = ["ground"] * len(a_list)
        else:
            b_list = a_list if b_dofs is None else ([b_dofs] if isinstance(b_dofs, str) else list(b_dofs))
        if not a_list:
            raise ValueError("a connection needs at least one DoF pair")
        if len(a_list) != len(b_list):
            raise ValueError(f"{len(a_list)} DoFs on {a!r} but {len(b_list)} on {b!r}: they are joined pair by pair")
        for sub, labels in ((a, a_list), (b, b_list)):
            if sub is None:
                continue
            s = self._sub(sub)
            canon = [dofs.parse(x, f"DoF of {sub!r}").label for x in labels]
            for lab, c in zip(labels, canon):
                if c not in s.index:
                    raise ValueError(f"connection: {sub!r} has no DoF {lab!r}{dofs.closest(c, s.dof_labels)}")
        a_can = [dofs.parse(x).label for x in a_list]
        b_can = b_list if b is None else [dofs.parse(x).label for x in b_list]
        conn = Connection(a, a_can, b, b_can, connector or Rigid(), name or f"c{len(self._connections)}")
        if any(c.name == conn.name for c in self._connections):
            raise ValueError(f"a connection named {conn.name!r} exists already")
        self._connections.append(conn)
        self._problem = None
        return self

    def replace(self, *, connectors: dict[str, Connector] | None = None,
                substructures: dict[str, Any] | None = None) -> Assembly:
        """A copy with some connections' connectors and/or substructures'
        FRFs replaced (by name; the same labels). Nothing is copied: the
        FRFs are shared."""
        connectors = dict(connectors or {})
        substructures = dict(substructures or {})
        for name in connectors:
            if name not in {c.name for c in self._connections}:
                raise ValueError(f"no connection {name!r}{dofs.closest(name, [c.name for c in self._connections])}")
        for name in substructures:
            self._sub(name)
        new = Assembly(freq_rtol=self.freq_rtol)
        for name, s in self._subs.items():
            frf = substructures.get(name, s.frf)
            if name in substructures and (tuple(frf.outputs), tuple(frf.inputs)) != (tuple(s.frf.outputs),
                                                                                   tuple(s.frf.inputs)):
                raise ValueError(f"replacement FRF of {name!r} must have the same outputs and inputs")
            new.add(name, frf, negate=s.negate)
        # the labels were checked when they were connected: the connections are copied
        new._connections = [Connection(c.a, list(c.a_dofs), c.b, list(c.b_dofs),
                                       connectors.get(c.name, c.connector), c.name) for c in self._connections]
        return new

    # ------------------------------------------------------------ queries
    def _sub(self, name: str) -> _Sub:
        if name not in self._subs:
            raise ValueError(f"unknown substructure {name!r}{dofs.closest(name, list(self._subs))}")
        return self._subs[name]

    @property
    def freq(self) -> np.ndarray:
        if self._freq is None:
            raise ValueError("the assembly has no substructure")
        return self._freq

    @property
    def substructures(self) -> list[str]:
        return list(self._subs)

    @property
    def connections(self) -> list[Connection]:
        return list(self._connections)

    def substructure(self, name: str) -> FRF:
        """The FRF of substructure ``name`` as it was added (not negated)."""
        return self._sub(name).frf

    def is_negated(self, name: str) -> bool:
        """Whether substructure ``name`` enters as ``−Y`` (decoupling)."""
        return self._sub(name).negate

    @property
    def quantity(self) -> str:
        """The substructures' quantity (receptance, mobility or accelerance)."""
        if not self._subs:
            raise ValueError("the assembly has no substructure")
        return next(iter(self._subs.values())).frf.quantity

    @property
    def pair_labels(self) -> list[str]:
        """One label per interface pair (``connection:a>b``), in constraint order."""
        return [lab for c in self._connections for lab in c.pair_labels]

    @property
    def n_pairs(self) -> int:
        """The number of interface pairs, ``m``: the size of the interface matrix."""
        return sum(len(c.a_dofs) for c in self._connections)

    def _layout(self) -> None:
        o = 0
        for s in self._subs.values():
            s.offset = o
            o += len(s.dof_labels)

    def resolve(self, label: str, what: str = "DoF") -> tuple[str, str]:
        """``(substructure, canonical label)`` of ``sub/NODE:DIR`` or a
        plain label that is unique among the substructures."""
        if not isinstance(label, str):
            raise ValueError(f"{what} {label!r} is not a string")
        head, sep, rest = label.partition(SEP)
        if sep and head in self._subs:
            d = dofs.parse(rest, what)
            s = self._subs[head]
            if d.label not in s.index:
                raise ValueError(f"unknown {what} {label!r}: {head!r} has no DoF {rest!r}"
                                 f"{dofs.closest(d.label, s.dof_labels)}")
            return head, d.label
        d = dofs.parse(label, what)
        owners = [n for n, s in self._subs.items() if d.label in s.index]
        if not owners:
            every = [f"{n}{SEP}{x}" for n, s in self._subs.items() for x in s.dof_labels]
            raise ValueError(f"unknown {what} {label!r}{dofs.closest(label, every)}")
        if len(owners) > 1:
            raise ValueError(f"{what} {label!r} is ambiguous: it is a DoF of {owners}; "
                             f"write it as '{owners[0]}{SEP}{d.label}'")
        return owners[0], d.label

    def dof_indices(self, labels: Iterable[str] | str, kind: str = "output") -> tuple[list[int], list[str]]:
        """The global DoF numbers of ``labels`` in the coupling problem and
        their qualified canonical labels (``sub/NODE:DIR``); ``kind`` is
        ``"output"`` (each must be an output of its FRF) or ``"input"``. A
        reversed label names the same DoF: results are in the canonical frame."""
        if kind not in KINDS:
            raise ValueError(f"kind must be 'output' or 'input', got {kind!r}")
        self._layout()
        idx, names = [], []
        labels = [labels] if isinstance(labels, str) else list(labels)
        if not labels:
            raise ValueError(f"no {kind} given")
        for lab in labels:
            sub, canon = self.resolve(lab, kind)
            s = self._subs[sub]
            k = s.index[canon]
            if kind == "output" and s.row_map[k] < 0:
                raise ValueError(f"output {lab!r} is not an output of {sub!r}'s FRF (it is only an input there)")
            if kind == "input" and s.col_map[k] < 0:
                raise ValueError(f"input {lab!r} is not an input of {sub!r}'s FRF (it is only an output there)")
            idx.append(s.offset + k)
            names.append(f"{sub}{SEP}{canon}")
        if len(set(idx)) != len(idx):
            dup = next(n for n in names if names.count(n) > 1)
            raise ValueError(f"{kind} {dup!r} is given twice (a reversed label names the same DoF)")
        return idx, names

    def interface_dofs(self, name: str) -> list[str]:
        """The canonical labels of substructure ``name``'s connected DoFs, in
        connection order (each once)."""
        self._sub(name)
        labs = [lab for c in self._connections for sub, ls in ((c.a, c.a_dofs), (c.b, c.b_dofs))
                if sub == name for lab in ls]
        return list(dict.fromkeys(labs))

    def require_entries(self, outputs: Sequence[str] = (), inputs: Sequence[str] = ()) -> None:
        """Raise a ``ValueError`` naming the entry if a query of ``outputs``
        and ``inputs`` (qualified labels, as :meth:`dof_indices` gives them)
        needs an FRF entry that a partial substructure lacks. Per
        substructure the query reads ``Y[o ∪ c, i ∪ c]``: its requested
        outputs ``o`` and inputs ``i`` and its interface DoFs ``c``."""
        for name, s in self._subs.items():
            if not isinstance(s.frf, FRF) or s.frf.present is None:
                continue
            iface = self.interface_dofs(name)
            outs = [x.partition(SEP)[2] for x in outputs if x.partition(SEP)[0] == name]
            ins = [x.partition(SEP)[2] for x in inputs if x.partition(SEP)[0] == name]
            rows = list(dict.fromkeys(outs + iface))
            cols = list(dict.fromkeys(ins + iface))
            if rows and cols:
                s.frf.require(rows, cols, what=f"substructure {name!r}")

    # ------------------------------------------------------------ the coupling problem
    def problem(self) -> _core.CouplingProblem:
        """The core's coupling problem of this layout: blocks with their DoF
        maps and signs, the signed Boolean ``Bu`` as CSR, ``Γ`` of the
        connectors. Built on first use and cached until :meth:`add` or
        :meth:`connect` changes the layout; the FRFs are held, not copied."""
        if self._problem is None:
            self.require_entries()  # the interface block of every partial substructure
            self._problem = self._build_problem()
        return self._problem

    def _build_problem(self) -> _core.CouplingProblem:
        if not self._subs:
            raise ValueError("the assembly has no substructure")
        if not self._connections:
            raise ValueError("the assembly has no connection: add one with .connect()")
        self._layout()
        n = sum(len(s.dof_labels) for s in self._subs.values())
        pairs = [(c, i) for c in self._connections for i in range(len(c.a_dofs))]
        m = len(pairs)
        indptr = np.zeros(m + 1, dtype=np.int64)
        indices, data = [], []
        for k, (c, i) in enumerate(pairs):
            sa = self._subs[c.a]
            for sub, lab, w in [(sa, c.a_dofs[i], 1.0)] + (
                [] if c.b is None else [(self._subs[c.b], c.b_dofs[i], -1.0)]
            ):
                j = sub.index[lab]
                if sub.row_map[j] < 0 or sub.col_map[j] < 0:
                    which = "output" if sub.row_map[j] < 0 else "input"
                    nm = [nm for nm, s in self._subs.items() if s is sub][0]
                    raise ValueError(f"interface DoF {nm}{SEP}{lab} of connection {c.name!r} is not an {which} of "
                                     f"its FRF: a coupling needs the interface driving-point and transfer FRFs")
                indices.append(sub.offset + j)
                data.append(w)
            indptr[k + 1] = len(indices)
        csr = (indptr, np.asarray(indices, dtype=np.int64), np.asarray(data, dtype=np.complex128), m, n)
        lazy = [nm for nm, s in self._subs.items() if not isinstance(s.frf, FRF)]
        if lazy:
            raise ValueError(f"substructures {lazy} are on disk (LazyFRF): couple them chunk by chunk with "
                             f".couple_to_hdf5(), or read them into memory with .read()")
        subs = list(self._subs.values())
        return _core.CouplingProblem(
            [readable(s.frf.data) for s in subs], list(self._subs), csr,
            row_maps=[s.row_map for s in subs], col_maps=[s.col_map for s in subs],
            negated=[s.negate for s in subs], flexibility=self._flexibility(m))

    def _flexibility(self, m: int) -> np.ndarray | None:
        """Γ of all pairs: ``(nf, m)`` one value per pair, ``(nf, m, m)``
        with a full connector, or None for a rigid assembly."""
        nf = self.freq.size
        parts = []
        for c in self._connections:
            parts.append(c.connector.flexibility(self.freq, c.a_dofs))
        if all(g is None for g in parts):
            return None
        if all(g is None or g.ndim == 2 for g in parts):
            diag = np.zeros((nf, m), dtype=np.complex128)
            o = 0
            for c, g in zip(self._connections, parts):
                d = len(c.a_dofs)
                if g is not None:
                    diag[:, o:o + d] = g
                o += d
            return diag
        full = np.zeros((nf, m, m), dtype=np.complex128)
        o = 0
        for c, g in zip(self._connections, parts):
            d = len(c.a_dofs)
            if g is not None:
                if g.ndim == 2:
                    full[:, np.arange(o, o + d), np.arange(o, o + d)] = g
                else:
                    full[:, o:o + d, o:o + d] = g
            o += d
        return full

    def _label_error(self, e: Exception) -> ValueError:
        """A core NaN/Inf error re-told with the substructure's labels."""
        arg, line, row, col = e.arg, e.line, e.row, e.col
        s = self._subs.get(arg)
        if s is None or row is None or col is None:
            return ValueError(str(e.args[0]))
        f = s.frf
        return ValueError(f"substructure {arg!r}: the FRF from input {f.inputs[col]} to output {f.outputs[row]} "
                          f"is not finite at line {line} ({f.freq[line]:g} Hz)")

    def _solve(self, call, *args):
        """Run a query of the coupling problem, NaN/Inf errors told with labels."""
        try:
            return call(*args)
        except _core.NonFiniteError as e:
            raise self._label_error(e) from None

    # ------------------------------------------------------------ coupling
    @overload
    def couple(self, outputs: Sequence[str] | str, inputs: Sequence[str] | str, *,
               return_info: Literal[False] = False, **options: Any) -> FRF: ...

    @overload
    def couple(self, outputs: Sequence[str] | str, inputs: Sequence[str] | str, *,
               return_info: Literal[True], **options: Any) -> tuple[FRF, SolveInfo]: ...

    def couple(self, outputs: Sequence[str] | str, inputs: Sequence[str] | str, *, method: str | None = None,
               rcond: Any = None, rtol: Any = None, atol: Any = None, rank: int | None = None,
               trunc: int | None = None, mode: str | None = None, cond_limit: float | None = None,
               return_info: bool = False, threads: int | None = None,
               options: SolveOptions | None = None) -> FRF | tuple[FRF, SolveInfo]:
        """The coupled FRF from ``inputs`` to ``outputs`` (labels), a labelled
        :class:`~fbsfast.FRF` (``sub/NODE:DIR``). Solve options as
        :class:`~fbsfast.SolveOptions` (or as keyword arguments)."""
        rows, out_names = self.dof_indices(outputs, "output")
        cols, in_names = self.dof_indices(inputs, "input")
        problem = self.problem()
        self.require_entries(out_names, in_names)
        m = problem.n_constraints
        opts = solve_options(options, method=method, rcond=rcond, rtol=rtol, atol=atol, rank=rank, trunc=trunc,
                             mode=mode, cond_limit=cond_limit, threads=threads).check(m)
        out, raw = self._solve(problem.couple, rows, cols, opts, bool(return_info))
        frf = FRF.from_validated(self.freq, out, tuple(out_names), tuple(in_names), self.quantity)
        if return_info:
            return frf, SolveInfo.from_core(raw, m)
        return frf

    def diagnostics(self, threads: int | None = None):
        """Singular values of the interface matrix per line
        (:class:`~fbsfast.InterfaceDiagnostics`), without coupling."""

        problem = self.problem()
        sv = self._solve(problem.interface_singular_values, resolve_threads(threads))
        return InterfaceDiagnostics(sv, self.freq)

    def blocks(self, outputs, inputs, threads: int | None = None):
        """The gathered per-line blocks of the coupling kernel:
        ``(Cc (nf,m,m), x (nf,p,m), y (nf,m,q), direct (nf,p,q))`` with
        ``Y_C = direct − x Cc⁺ y`` (eq. 4.12)."""
        rows, out_names = self.dof_indices(outputs, "output")
        cols, in_names = self.dof_indices(inputs, "input")
        problem = self.problem()
        self.require_entries(out_names, in_names)
        return self._solve(problem.blocks, rows, cols, resolve_threads(threads))

    def adjoints(self, outputs, inputs, *, options: SolveOptions | None = None, **kw: Any):
        """The coupled FRF data with its adjoint factors from one
        factorisation per line, the blocks read in place:
        ``(Y_C (nf,p,q), a = x Cc⁻¹ (nf,p,m), b = Cc⁻¹ y (nf,m,q))``, so that
        ``∂Y_C = −a ∂Cc b`` (eq. 4.12 differentiated). The interface matrix
        must be invertible on every line (a truncated pseudo-inverse has no
        such derivative). Solve options as :meth:`couple`."""
        rows, out_names = self.dof_indices(outputs, "output")
        cols, in_names = self.dof_indices(inputs, "input")
        problem = self.problem()
        self.require_entries(out_names, in_names)
        opts = solve_options(options, **kw).check(problem.n_constraints)
        return self._solve(problem.adjoints, rows, cols, opts)

    def coupled_variants(self, outputs, inputs, flex_diag, flex_full, per_line: bool, options: SolveOptions):
        """Every connector variant's coupled FRF data ``(P, nf, p, q)``,
        ``Y[R,Q] − x (Cc + Γ_v)⁺ y`` with the blocks read in place, line by
        line (``Cc`` with this assembly's own connectors): the one core call
        of :func:`fbsfast.sensitivity.sweep`."""
        rows, out_names = self.dof_indices(outputs, "output")
        cols, in_names = self.dof_indices(inputs, "input")
        problem = self.problem()
        self.require_entries(out_names, in_names)
        return self._solve(problem.sweep, rows, cols, flex_diag, flex_full, per_line, options)

    def sampled_statistics(self, outputs, inputs, parts, n: int, seed: int, common_random_numbers: bool,
                           levels, keep_samples: bool, options: SolveOptions):
        """The Monte Carlo statistics of the coupled FRF under the FRF errors
        ``parts``, the blocks read in place line by line: ``(mean, std,
        magnitude_std, percentiles, samples)`` (the one core call of
        :func:`fbsfast.uncertainty.monte_carlo`)."""
        rows, out_names = self.dof_indices(outputs, "output")
        cols, in_names = self.dof_indices(inputs, "input")
        problem = self.problem()
        self.require_entries(out_names, in_names)
        return self._solve(problem.monte_carlo, rows, cols, parts, n, seed, common_random_numbers, levels,
                           keep_samples, options)

    def forces(self, inputs, *, outputs=None, return_info: bool = False, options: SolveOptions | None = None,
               **kw: Any):
        """The interface forces per unit input ``λ = Cc⁺ (Bu Y)[:, inputs]``
        ``(nf, m, q)`` from one factorisation per line (eqs. 4.7–4.11); with
        ``outputs`` also ``x = (Y Bfᵀ)[outputs, :]`` and the direct part
        ``Y[outputs, inputs]`` (``Y_C = direct − x λ``: the path terms).
        Returns ``(λ, x, direct, info)`` (None where not asked)."""
        cols, in_names = self.dof_indices(inputs, "input")
        rows, out_names = (None, []) if outputs is None else self.dof_indices(outputs, "output")
        problem = self.problem()
        self.require_entries(out_names, in_names)
        m = problem.n_constraints
        opts = solve_options(options, **kw).check(m)
        lam, x, d, raw = self._solve(problem.forces, cols, opts, rows, bool(return_info))
        return lam, x, d, (SolveInfo.from_core(raw, m) if return_info else None)

    def couple_chunks(self, outputs: Sequence[str] | str, inputs: Sequence[str] | str, *,
                      chunk_lines: int = 256, lines: slice | None = None, **options: Any):
        """Couple chunk by chunk of lines: yields ``(lines, FRF)`` — or
        ``(lines, (FRF, SolveInfo))`` with ``return_info=True`` — with memory
        bounded by the chunk. Substructures given as
        :class:`~fbsfast.io.LazyFRF` are read one chunk at a time, and only
        the FRFs the coupling needs (the requested outputs and inputs, and
        the interface DoFs), into one buffer reused by every chunk.
        ``lines`` restricts the run to a slice of lines (a distributed run
        gives each worker its own). Options as :meth:`couple`."""
        if isinstance(chunk_lines, bool) or not isinstance(chunk_lines, (int, np.integer)) or chunk_lines < 1:
            raise ValueError(f"chunk_lines must be a positive integer, got {chunk_lines!r}")
        _, out_names = self.dof_indices(outputs, "output")
        _, in_names = self.dof_indices(inputs, "input")
        nf = self.freq.size
        lo, hi, st = (lines if lines is not None else slice(None)).indices(nf)
        if st != 1 or hi <= lo:
            raise ValueError(f"lines must be a non-empty slice of consecutive lines of {nf}, got {lines!r}")
        need: dict[str, tuple[list[str], list[str]]] = {}
        for name in self._subs:
            iface = [lab for c in self._connections for sub, labs in ((c.a, c.a_dofs), (c.b, c.b_dofs))
                     if sub == name for lab in labs]
            outs = [x.partition(SEP)[2] for x in out_names if x.partition(SEP)[0] == name]
            ins = [x.partition(SEP)[2] for x in in_names if x.partition(SEP)[0] == name]
            need[name] = (list(dict.fromkeys(outs + iface)), list(dict.fromkeys(ins + iface)))
        step = min(int(chunk_lines), hi - lo)
        # one read buffer per file, reused by every chunk: a fresh multi-GB array per
        # chunk would pay its page faults again each time
        buffers = {}
        for name, s in self._subs.items():
            if not isinstance(s.frf, FRF):
                outs, ins = need[name]
                no = len(set(outs)) if outs else len(s.frf.outputs)
                ni = len(set(ins)) if ins else len(s.frf.inputs)
                buffers[name] = np.empty((step, no, ni), dtype=np.complex128)
        for a in range(lo, hi, step):
            sl = slice(a, min(hi, a + step))
            chunk = Assembly(freq_rtol=self.freq_rtol)
            for name, s in self._subs.items():
                outs, ins = need[name]
                if isinstance(s.frf, FRF):
                    part = s.frf.lines(sl).sel(outs or None, ins or None)
                else:
                    part = s.frf.read_block(sl, outputs=outs or None, inputs=ins or None,
                                            out=buffers[name][:sl.stop - sl.start])
                chunk.add(name, part, negate=s.negate)
            for c in self._connections:
                chunk.connect(c.a, c.a_dofs, c.b, None if c.b is None else c.b_dofs,
                              c.connector.restrict(sl), name=c.name)
            yield sl, chunk.couple(out_names, in_names, **options)

    def couple_to_hdf5(self, path: Any, outputs: Sequence[str] | str, inputs: Sequence[str] | str, *,
                       chunk_lines: int = 256, dtype: Any = np.complex128, overwrite: bool = False,
                       progress: Any = None, **options: Any) -> Any:
        """Couple chunk by chunk of lines (:meth:`couple_chunks`) and write
        the result to an HDF5 file, with memory bounded by the chunk. The
        file appears only when every chunk is written (atomic).
        ``progress(done_lines, total_lines)`` is called after each chunk.
        Options as :meth:`couple`. Returns the path."""

        if options.get("return_info"):
            raise ValueError("couple_to_hdf5 writes the FRF only: for the per-line info iterate over "
                             "couple_chunks(..., return_info=True)")
        options.pop("return_info", None)
        _, out_names = self.dof_indices(outputs, "output")
        _, in_names = self.dof_indices(inputs, "input")
        nf = self.freq.size
        with HDF5Writer(path, self.freq, out_names, in_names, self.quantity, dtype=dtype,
                        overwrite=overwrite) as w:
            for sl, frf in self.couple_chunks(out_names, in_names, chunk_lines=chunk_lines, **options):
                w.write(sl, frf.data)
                if progress is not None:
                    progress(sl.stop, nf)
        return path

    # ------------------------------------------------------------ transfer paths (fbsfast.coupling.paths)
    def transmissibility(self, inputs: Sequence[str] | str, **options: Any) -> FRF:
        """Interface force transmissibility (:func:`fbsfast.coupling.paths.transmissibility`)."""

        return transmissibility(self, inputs, **options)

    def interface_forces(self, inputs: Sequence[str] | str, spectrum: Any, **options: Any) -> np.ndarray:
        """Interface forces for input spectra (:func:`fbsfast.coupling.paths.interface_forces`)."""

        return interface_forces(self, inputs, spectrum, **options)

    def path_contributions(self, output: str, inputs: Sequence[str] | str, spectrum: Any, **options: Any):
        """Path contributions to an output (:func:`fbsfast.coupling.paths.path_contributions`)."""

        return path_contributions(self, output, inputs, spectrum, **options)

    def response(self, outputs, inputs, spectrum: Any, **options: Any) -> np.ndarray:
        """Output spectra for input spectra (:func:`fbsfast.coupling.paths.response`)."""

        return response(self, outputs, inputs, spectrum, **options)

    def motion_transmissibility(self, outputs, inputs, **options: Any) -> FRF:
        """Outputs per unit imposed motion (:func:`fbsfast.coupling.paths.motion_transmissibility`)."""

        return motion_transmissibility(self, outputs, inputs, **options)

    def response_psd(self, outputs, inputs, psd: Any, *, excitation: str = "force", **options: Any) -> np.ndarray:
        """Output PSD matrices (:func:`fbsfast.coupling.paths.response_psd`)."""

        return response_psd(self, outputs, inputs, psd, excitation=excitation, **options)

    # ------------------------------------------------------------ connector studies (fbsfast.coupling.sensitivity)
    def sweep(self, outputs, inputs, variants: Any, **options: Any):
        """The coupled FRF for many connector variants in one Rust call
        (:func:`fbsfast.sensitivity.sweep`)."""

        return sweep(self, outputs, inputs, variants, **options)

    def sensitivity(self, outputs, inputs, parameters: Sequence[str], **options: Any):
        """Analytic derivatives of the coupled FRF with respect to connector
        parameters (:func:`fbsfast.sensitivity.sensitivity`)."""

        return sensitivity(self, outputs, inputs, parameters, **options)


def _array_frf(name: str, data: Any, outputs: Any, inputs: Any, freq: Any, quantity: str | None,
               present: Any) -> FRF:
    """A substructure given as a plain ``(n_lines, n_outputs, n_inputs)`` array with its labels."""
    what = f"substructure {name!r}"
    missing = [k for k, v in (("outputs", outputs), ("inputs", inputs), ("freq", freq)) if v is None]
    if missing:
        raise ValueError(f"{what}: a plain array needs {', '.join(missing)}= (its labels and frequencies), "
                         f"or pass an fbsfast.FRF; got {type(data).__name__} without them")
    for key, labels in (("outputs", outputs), ("inputs", inputs)):
        if isinstance(labels, str):
            raise ValueError(f"{what}: {key} must be a sequence of labels, not one string {labels!r}")
    q = "receptance" if quantity is None else quantity
    if q not in QUANTITIES:
        raise ValueError(f"{what}: quantity must be one of {sorted(QUANTITIES)}, got {quantity!r}")
    try:
        arr = np.asarray(data)
    except Exception as exc:
        raise ValueError(f"{what}: data is not an array ({exc})") from None
    if arr.dtype == object or not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{what}: data must be a numeric array, got dtype {arr.dtype}")
    outs, ins = list(outputs), list(inputs)
    f = np.asarray(freq)
    expected = (f.size if f.ndim == 1 else -1, len(outs), len(ins))
    if arr.ndim != 3 or arr.shape != expected:
        raise ValueError(f"{what}: data has shape {arr.shape}, expected (lines, outputs, inputs) = {expected} "
                         f"from {f.size if f.ndim == 1 else f.shape} frequencies, {len(outs)} outputs and "
                         f"{len(ins)} inputs")
    try:
        return FRF(f, arr, outs, ins, q, layout="pyfbs", present=present)
    except ValueError as exc:
        raise ValueError(f"{what}: {exc}") from None


def couple(substructures: dict[str, FRF], connections: Sequence[tuple], outputs, inputs, **kw):
    """One-call coupling: ``substructures`` by name, ``connections`` as
    ``(a, a_dofs, b, b_dofs[, connector])`` tuples."""
    asm = Assembly()
    for name, frf in substructures.items():
        asm.add(name, frf)
    for c in connections:
        asm.connect(*c)
    return asm.couple(outputs, inputs, **kw)


def decouple(assembled: FRF, residual: FRF, interface: Sequence[str] | None, outputs, inputs, **kw) -> FRF:
    """Remove substructure ``residual`` from the ``assembled`` FRFs (LM-FBS
    with the residual's admittance negated). ``interface``: the DoFs where
    the two are joined in the assembly (default: every DoF of ``residual``
    that the assembly also has — the 'extended interface' that is best
    conditioned). Returns the FRF of the remaining substructure between
    ``outputs`` and ``inputs`` (labels of ``assembled``)."""
    if interface is None:
        have = set(assembled.outputs) & set(assembled.inputs)
        interface = [x for x in residual.outputs if x in have and x in set(residual.inputs)]
        if not interface:
            raise ValueError("decouple: the residual substructure shares no DoF with the assembly")
    asm = Assembly().add("AB", assembled).add("R", residual, negate=True)
    asm.connect("AB", interface, "R", interface)
    out = asm.couple([f"AB{SEP}{x}" for x in ([outputs] if isinstance(outputs, str) else outputs)],
                     [f"AB{SEP}{x}" for x in ([inputs] if isinstance(inputs, str) else inputs)], **kw)
    return FRF.from_validated(out.freq, out.data, tuple(x.partition(SEP)[2] for x in out.outputs),
                    tuple(x.partition(SEP)[2] for x in out.inputs), out.quantity)
