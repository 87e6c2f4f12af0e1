"""Assemblies of labelled substructures: coupling, decoupling, TPA.

``Assembly`` holds substructures by name (labelled :class:`~fbsfast.FRF`
objects, measured or synthesised), connections between their DoFs by label
(rigid, springs, bushings: :mod:`fbsfast.connectors`) and answers, from one
per-line factorisation of the interface problem:

- coupled FRFs between chosen outputs and inputs (eqs. 4.1–4.6) — only the
  requested blocks are read and computed, never the full matrix;
- interface force transmissibility (eqs. 4.7–4.11) and interface forces for
  an input spectrum;
- path contributions to an output (eq. 4.4 split by interface DoF and by
  connection), ranked;
- operating responses to an input spectrum or an input PSD matrix, and their
  band RMS.

The coupling is LM-FBS: for the pairs of connected DoFs, ``Bu`` is signed
Boolean (+1 on the first substructure, −1 on the second; one +1 for a
connection to ground), ``Bf = Bu``, and ``Γ = K⁻¹`` holds the connectors'
flexibility. With two substructures this is the thesis' eq. 4.1,
``Cc = H_A[ca,ca] + H_B[cb,cb] + K⁻¹``.

Signs: the interface force ``λ_k`` of a pair is the force the connection
applies on the pair's second DoF (``−λ_k`` on the first); for a spring,
``λ = K (u_a − u_b)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np

from . import _core, dofs
from ._arrays import _readable, resolve_threads
from .connectors import Connector, Rigid
from .frf import FRF, check_same_lines
from .info import SolveInfo
from .linalg import _cond_limit, _method, truncation_args

__all__ = ["Assembly", "Connection", "PathContributions", "couple", "decouple", "band_rms"]

SEP = "/"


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
    def of(cls, frf: FRF, negate: bool) -> "_Sub":
        o = {x: i for i, x in enumerate(frf.outputs)}
        labels = list(frf.outputs) + [x for x in frf.inputs if x not in o]
        i_ = {x: i for i, x in enumerate(frf.inputs)}
        return cls(frf, negate, labels, [o.get(x, -1) for x in labels], [i_.get(x, -1) for x in labels],
                   {x: k for k, x in enumerate(labels)})


@dataclass(frozen=True)
class PathContributions:
    """Contributions to the response of one output.

    ``by_pair`` ``(n_lines, n_pairs)`` and ``by_connection`` ``(n_lines,
    n_connections)`` sum, with ``direct`` (the output's own response to the
    inputs when it is on the loaded substructure), to ``total``.
    ``ranking`` lists the connections by RMS contribution over the lines,
    largest first: ``(name, rms, share of the sum of the RMS)``.
    """

    freq: np.ndarray
    output: str
    total: np.ndarray
    direct: np.ndarray
    by_pair: np.ndarray
    pair_labels: list[str]
    by_connection: np.ndarray
    connection_names: list[str]
    ranking: list[tuple[str, float, float]] = field(default_factory=list)

    def table(self) -> str:
        rows = [f"{'rank':>4}  {'connection':<24} {'RMS':>12} {'share':>7}"]
        for i, (nm, rms, share) in enumerate(self.ranking, 1):
            rows.append(f"{i:>4}  {nm:<24} {rms:12.4e} {share:7.1%}")
        return "\n".join(rows)


class Assembly:
    """Substructures joined at labelled DoFs.

    >>> asm = Assembly()
    >>> asm.add("A", frf_a).add("B", frf_b)
    >>> asm.connect("A", ["1:+X", "1:+Y"], "B", ["7:+X", "7:+Y"], Spring(1e6))
    >>> Yc = asm.couple(outputs=["B/mic:S"], inputs=["A/ti:+Z"])

    DoFs are named ``substructure/NODE:DIR``; the plain ``NODE:DIR`` is
    accepted where it is unique among the substructures.
    """

    def __init__(self) -> None:
        self._subs: dict[str, _Sub] = {}
        self._connections: list[Connection] = []
        self._freq: np.ndarray | None = None

    # ------------------------------------------------------------ building
    def add(self, name: str, frf: Any, *, negate: bool = False) -> "Assembly":
        """Add substructure ``name``: an :class:`~fbsfast.FRF`, or a
        :class:`~fbsfast.io.LazyFRF` (an HDF5 file, read chunk by chunk by
        :meth:`couple_to_hdf5`). ``negate=True`` adds ``−Y``: the residual
        substructure of a decoupling (eq. 4.1 with a negated admittance
        removes it from an assembly)."""
        from .io import LazyFRF

        if not isinstance(name, str) or not name or SEP in name:
            raise ValueError(f"substructure name must be a non-empty string without {SEP!r}, got {name!r}")
        if name in self._subs:
            raise ValueError(f"substructure {name!r} is already in the assembly")
        if not isinstance(frf, (FRF, LazyFRF)):
            raise ValueError(f"substructure {name!r} must be an fbsfast.FRF or LazyFRF, got {type(frf).__name__}")
        if self._freq is None:
            self._freq = frf.freq
        else:
            check_same_lines(self._freq, frf.freq, f"substructure {name!r} against {next(iter(self._subs))!r}")
        if self._subs and frf.quantity != next(iter(self._subs.values())).frf.quantity:
            raise ValueError(f"substructure {name!r} is {frf.quantity}; the others are "
                             f"{next(iter(self._subs.values())).frf.quantity} (convert with .to())")
        self._subs[name] = _Sub.of(frf, negate)
        return self

    def connect(self, a: str, a_dofs: Sequence[str] | str, b: str | None = None,
                b_dofs: Sequence[str] | str | None = None, connector: Connector | None = None,
                name: str | None = None) -> "Assembly":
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
        return self

    def replace(self, *, connectors: dict[str, Connector] | None = None,
                substructures: dict[str, Any] | None = None) -> "Assembly":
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
        new = Assembly()
        for name, s in self._subs.items():
            frf = substructures.get(name, s.frf)
            if name in substructures and (tuple(frf.outputs), tuple(frf.inputs)) != (tuple(s.frf.outputs),
                                                                                   tuple(s.frf.inputs)):
                raise ValueError(f"replacement FRF of {name!r} must have the same outputs and inputs")
            new.add(name, frf, negate=s.negate)
        for c in self._connections:
            new._connections.append(Connection(c.a, list(c.a_dofs), c.b, list(c.b_dofs),
                                               connectors.get(c.name, c.connector), c.name))
        return new

    def sweep(self, outputs, inputs, variants: Any, **options: Any):
        """The coupled FRF for many connector variants in one Rust call
        (:func:`fbsfast.sensitivity.sweep`)."""
        from .sensitivity import sweep

        return sweep(self, outputs, inputs, variants, **options)

    def sensitivity(self, outputs, inputs, parameters: Sequence[str], **options: Any):
        """Analytic derivatives of the coupled FRF with respect to connector
        parameters (:func:`fbsfast.sensitivity.sensitivity`)."""
        from .sensitivity import sensitivity

        return sensitivity(self, outputs, inputs, parameters, **options)

    # ------------------------------------------------------------ helpers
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

    def _global(self, labels: Iterable[str], what: str, need: str) -> tuple[list[int], list[str]]:
        """Global DoF numbers and qualified canonical labels; ``need`` is
        ``"row"`` (an output) or ``"col"`` (an input). A reversed label names
        the same DoF: results and spectra are in the canonical frame."""
        self._layout()
        idx, names = [], []
        labels = [labels] if isinstance(labels, str) else list(labels)
        if not labels:
            raise ValueError(f"no {what} given")
        for lab in labels:
            sub, canon = self.resolve(lab, what)
            s = self._subs[sub]
            k = s.index[canon]
            if need == "row" and s.row_map[k] < 0:
                raise ValueError(f"{what} {lab!r} is not an output of {sub!r}'s FRF (it is only an input there)")
            if need == "col" and s.col_map[k] < 0:
                raise ValueError(f"{what} {lab!r} is not an input of {sub!r}'s FRF (it is only an output there)")
            idx.append(s.offset + k)
            names.append(f"{sub}{SEP}{canon}")
        return idx, names

    def _problem(self) -> tuple[tuple, int, int]:
        """The core's coupling problem: blocks with their DoF maps, Bu, Γ."""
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
        flex = self._flexibility(m)
        blocks = [_readable(-s.frf.data if s.negate else s.frf.data) for s in self._subs.values()]
        maps = ([s.row_map for s in self._subs.values()], [s.col_map for s in self._subs.values()])
        full, diag = flex if flex is not None else (None, None)
        problem = (blocks, list(self._subs), None, csr, None, None, full, diag, maps[0], maps[1])
        return problem, n, m

    def _flexibility(self, m: int):
        """``(full, diag)`` Γ of all pairs, or None for a rigid assembly."""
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
            return None, diag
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
        return full, None

    def _pair_labels(self) -> list[str]:
        return [lab for c in self._connections for lab in c.pair_labels]

    # ------------------------------------------------------------ coupling
    def couple(self, outputs: Sequence[str] | str, inputs: Sequence[str] | str, *, method: str = "svd",
               rcond: Any = None, rtol: Any = None, atol: Any = None, rank: int | None = None,
               trunc: int | None = None, mode: str = "remove", cond_limit: float = 1e8,
               return_info: bool = False, threads: int | None = None):
        """The coupled FRF from ``inputs`` to ``outputs`` (labels), a labelled
        :class:`~fbsfast.FRF` (``sub/NODE:DIR``). Options as
        :func:`fbsfast.lm_fbs`."""
        rows, out_names = self._global(outputs, "output", "row")
        cols, in_names = self._global(inputs, "input", "col")
        problem, n, m = self._problem()
        rt, at, keep, remove = truncation_args(rcond, rtol, atol, rank, trunc, mode, m)
        meth = _method(method, rcond=rcond, rtol=rtol, atol=atol, rank=rank, trunc=trunc)
        try:
            out, raw = _core.lm_fbs(problem, rows, cols, meth, rt, at, keep, remove, _cond_limit(cond_limit),
                                    bool(return_info), resolve_threads(threads))
        except _core.NonFiniteError as e:
            raise self._label_error(e) from None
        frf = FRF._raw(self.freq, out, tuple(out_names), tuple(in_names), self._quantity())
        if return_info:
            return frf, SolveInfo._from_core(raw, m)
        return frf

    def _quantity(self) -> str:
        return next(iter(self._subs.values())).frf.quantity

    def _label_error(self, e: Exception) -> ValueError:
        """A core NaN/Inf error re-told with the substructure's labels."""
        arg, line, row, col = e.arg, e.line, e.row, e.col
        s = self._subs.get(arg)
        if s is None:
            return ValueError(str(e.args[0]))
        f = s.frf
        return ValueError(f"substructure {arg!r}: the FRF from input {f.inputs[col]} to output {f.outputs[row]} "
                          f"is not finite at line {line} ({f.freq[line]:g} Hz)")

    def diagnostics(self, threads: int | None = None):
        """Singular values of the interface matrix per line
        (:class:`~fbsfast.InterfaceDiagnostics`), without coupling."""
        from .diagnostics import InterfaceDiagnostics

        problem, _, _ = self._problem()
        try:
            sv = _core.interface_singular_values(problem, resolve_threads(threads))
        except _core.NonFiniteError as e:
            raise self._label_error(e) from None
        return InterfaceDiagnostics(sv, self.freq)

    def blocks(self, outputs, inputs, threads: int | None = None):
        """The gathered per-line blocks of the coupling kernel:
        ``(Cc (nf,m,m), x (nf,p,m), y (nf,m,q), direct (nf,p,q))`` with
        ``Y_C = direct − x Cc⁺ y`` (eq. 4.12)."""
        rows, _ = self._global(outputs, "output", "row")
        cols, _ = self._global(inputs, "input", "col")
        problem, _, _ = self._problem()
        try:
            return _core.coupling_blocks(problem, rows, cols, resolve_threads(threads))
        except _core.NonFiniteError as e:
            raise self._label_error(e) from None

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
        _, out_names = self._global(outputs, "output", "row")
        _, in_names = self._global(inputs, "input", "col")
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
            chunk = Assembly()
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
        from .io import HDF5Writer

        if options.get("return_info"):
            raise ValueError("couple_to_hdf5 writes the FRF only: for the per-line info iterate over "
                             "couple_chunks(..., return_info=True)")
        options.pop("return_info", None)
        _, out_names = self._global(outputs, "output", "row")
        _, in_names = self._global(inputs, "input", "col")
        nf = self.freq.size
        with HDF5Writer(path, self.freq, out_names, in_names, self._quantity(), dtype=dtype,
                        overwrite=overwrite) as w:
            for sl, frf in self.couple_chunks(out_names, in_names, chunk_lines=chunk_lines, **options):
                w.write(sl, frf.data)
                if progress is not None:
                    progress(sl.stop, nf)
        return path

    # ------------------------------------------------------------ TPA
    def transmissibility(self, inputs: Sequence[str] | str, *, rtol: Any = None, atol: Any = None,
                         rank: int | None = None, threads: int | None = None) -> FRF:
        """Interface force transmissibility (eqs. 4.7–4.11): the force ``λ``
        in every connected pair per unit input, an FRF whose outputs are the
        pairs (``connection:a>b``). The thesis' ``R = −Cc⁻¹ H_A[ca, ia]`` is
        the force on the first substructure, ``−λ``."""
        cols, in_names = self._global(inputs, "input", "col")
        C, _, Yy, _ = self.blocks([self._first_output()], in_names, threads)
        lam = _core_kernel_identity(C, Yy, rtol, atol, rank, threads)
        return FRF._raw(self.freq, lam, tuple(self._pair_labels()), tuple(in_names), "receptance")

    def interface_forces(self, inputs: Sequence[str] | str, spectrum: Any, **kw) -> np.ndarray:
        """The force ``λ`` in every pair, ``(n_lines, n_pairs)``, for the input
        force spectra ``spectrum`` ``(n_lines, n_inputs)``."""
        T = self.transmissibility(inputs, **kw)
        f = _spectrum(spectrum, T.data.shape[0], T.data.shape[2])
        return np.einsum("kmq,kq->km", T.data, f)

    def path_contributions(self, output: str, inputs: Sequence[str] | str, spectrum: Any, *,
                           rtol: Any = None, atol: Any = None, rank: int | None = None,
                           threads: int | None = None) -> PathContributions:
        """Split the response of ``output`` to the input spectra into the
        direct part and one contribution per interface pair and connection
        (eq. 4.4 split by path), ranked by RMS."""
        C, X, Yy, D = self.blocks([output], inputs, threads)
        f = _spectrum(spectrum, C.shape[0], Yy.shape[2])
        lam = np.einsum("kmq,kq->km", _core_kernel_identity(C, Yy, rtol, atol, rank, threads), f)
        by_pair = -X[:, 0, :] * lam
        direct = np.einsum("kq,kq->k", D[:, 0, :], f)
        total = direct + by_pair.sum(axis=1)
        names = [c.name for c in self._connections]
        sizes = [len(c.a_dofs) for c in self._connections]
        by_conn = np.stack([s.sum(axis=1) for s in np.split(by_pair, np.cumsum(sizes)[:-1], axis=1)], axis=1)
        rms = np.sqrt(np.mean(np.abs(by_conn) ** 2, axis=0))
        order = np.argsort(-rms)
        tot = rms.sum() or 1.0
        ranking = [(names[i], float(rms[i]), float(rms[i] / tot)) for i in order]
        qual = self._global([output], "output", "row")[1][0]
        return PathContributions(self.freq, qual, total, direct, by_pair, self._pair_labels(), by_conn, names,
                                 ranking)

    # ------------------------------------------------------------ operating responses
    def response(self, outputs, inputs, spectrum: Any, **kw) -> np.ndarray:
        """Output spectra ``(n_lines, n_outputs)`` for input spectra
        ``(n_lines, n_inputs)`` (``Y_C f`` per line)."""
        H = self.couple(outputs, inputs, **kw).data
        return np.einsum("kpq,kq->kp", H, _spectrum(spectrum, H.shape[0], H.shape[2]))

    def motion_transmissibility(self, outputs, inputs, **kw) -> FRF:
        """Outputs per unit *motion* imposed at the inputs (e.g. a road
        displacement at the tyre patch): ``T = Y_C[o, i] · Y_C[i, i]⁺``, the
        forces at the inputs that produce that motion, applied. The inputs
        must also be outputs (their driving-point FRFs are needed)."""
        Hoi = self.couple(outputs, inputs, **kw)
        Hii = self.couple(inputs, inputs, **kw)
        from .linalg import kernel

        q = Hii.data.shape[1]
        T = kernel(Hoi.data, Hii.data, np.eye(q, dtype=complex), threads=kw.get("threads"))
        return FRF._raw(self.freq, T, Hoi.outputs, Hoi.inputs, self._quantity())

    def response_psd(self, outputs, inputs, psd: Any, *, excitation: str = "force", **kw) -> np.ndarray:
        """Output PSD matrices ``S_x = H S_in Hᴴ`` per line, ``(n_lines, p,
        p)``, for an input PSD matrix ``(n_lines, q, q)`` (or ``(n_lines, q)``
        uncorrelated inputs): forces (``H = Y_C``), or ``excitation="motion"``
        for imposed motions such as a road displacement PSD at the tyre
        patches (``H`` = :meth:`motion_transmissibility`)."""
        if excitation not in ("force", "motion"):
            raise ValueError(f"excitation must be 'force' or 'motion', got {excitation!r}")
        H = (self.couple(outputs, inputs, **kw) if excitation == "force"
             else self.motion_transmissibility(outputs, inputs, **kw)).data
        nf, p, q = H.shape
        S = np.asarray(psd, dtype=complex)
        if S.shape == (nf, q):
            S = S[:, :, None] * np.eye(q)[None]
        if S.shape != (nf, q, q):
            raise ValueError(f"psd has shape {S.shape}, expected ({nf}, {q}, {q}) or ({nf}, {q})")
        return H @ S @ H.conj().transpose(0, 2, 1)

    # ------------------------------------------------------------ internals
    def _first_output(self) -> str:
        for name, s in self._subs.items():
            for k, lab in enumerate(s.dof_labels):
                if s.row_map[k] >= 0:
                    return f"{name}{SEP}{lab}"
        raise ValueError("no substructure has an output")



def _core_kernel_identity(C, Yy, rtol, atol, rank, threads) -> np.ndarray:
    """``λ = Cc⁺ y`` per line (the kernel with ``x = I``)."""
    from .linalg import kernel

    m = C.shape[1]
    return kernel(np.eye(m, dtype=complex), C, Yy, rtol=rtol, atol=atol, rank=rank, threads=threads)


def _spectrum(spectrum: Any, nf: int, q: int) -> np.ndarray:
    f = np.asarray(spectrum, dtype=complex)
    if f.ndim == 1 and q == 1 and f.shape == (nf,):
        f = f[:, None]
    if f.shape != (nf, q):
        raise ValueError(f"spectrum has shape {f.shape}, expected (n_lines, n_inputs) = ({nf}, {q})")
    return f


def band_rms(freq: Any, psd: Any, band: tuple[float, float] | None = None) -> np.ndarray:
    """RMS over a band from a (one-sided) PSD: ``sqrt(∫ S(f) df)``, the
    trapezoid rule over the lines in ``[f_lo, f_hi]`` (all lines if None).
    ``psd`` is ``(n_lines, …)``; the result has the trailing shape."""
    f = np.asarray(freq, dtype=float)
    S = np.asarray(psd)
    if S.shape[:1] != f.shape:
        raise ValueError(f"psd has {S.shape[0] if S.ndim else 0} lines, freq has {f.size}")
    if np.iscomplexobj(S):
        if np.abs(S.imag).max(initial=0.0) > 1e-12 * np.abs(S.real).max(initial=1.0):
            raise ValueError("psd must be real (auto spectra); pass the diagonal of a PSD matrix")
        S = S.real
    sel = np.ones(f.size, bool) if band is None else (f >= band[0]) & (f <= band[1])
    if np.count_nonzero(sel) < 2:
        raise ValueError(f"band {band} holds fewer than two frequency lines")
    return np.sqrt(np.trapezoid(S[sel], f[sel], axis=0))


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
    return FRF._raw(out.freq, out.data, tuple(x.partition(SEP)[2] for x in out.outputs),
                    tuple(x.partition(SEP)[2] for x in out.inputs), out.quantity)
