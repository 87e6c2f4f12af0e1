"""Building one variant's coupling from a parsed job: the data (generated
or read, cached per process), the conditioning, the connectors with the
variant's parameters, the solve options."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ... import io
from ...coupling import conditioning
from ...coupling.assembly import Assembly
from ...data.frf import FRF
from ...data.options import SolveOptions
from ...datasets import road_noise
from ...models.connectors import Bushing, Rigid, Spring
from .spec import SOLVE_KEYS, Job, JobError, closest

__all__ = ["build_assembly", "assembly_from", "solve_options", "cached", "read_frf", "read_responses"]

_CACHE: dict[Any, Any] = {}     # per process: generated datasets and read files


def cached(key: Any, make: Callable[[], Any]) -> Any:
    """``make()`` once per ``key`` in this process (at most 17 kept)."""
    if key not in _CACHE:
        if len(_CACHE) > 16:
            _CACHE.clear()
        _CACHE[key] = make()
    return _CACHE[key]


def _dataset(ds_spec: dict[str, Any]) -> Any:

    size, seed, noise = ds_spec.get("size", "S"), int(ds_spec.get("seed", 0)), float(ds_spec.get("noise", 0.0))
    return cached(("road_noise", size, seed, noise), lambda: road_noise(size, seed=seed, noise=noise))


def _cached_read(kind: str, path: Path, where: str, read: Callable[[Path], Any]) -> Any:
    """``read(path)`` once per file version (its mtime and size key the cache); a
    missing or unreadable file is a :class:`JobError` naming the key ``where``."""

    def load():
        if not path.exists():
            raise JobError(f"{where}: file {str(path)!r} does not exist")
        try:
            return read(path)
        except (ValueError, OSError) as e:
            raise JobError(f"{where}: cannot read {str(path)!r}: {e}") from None

    st = path.stat() if path.exists() else None
    return cached((kind, str(path), st.st_mtime_ns if st else 0, st.st_size if st else 0), load)


def _read_any(path: Path) -> Any:
    if path.suffix.lower() in (".h5", ".hdf5"):
        return io.open_hdf5(path)           # read lazily, chunk by chunk
    return io.read(path)


def _read_file(path: Path, where: str) -> Any:
    return _cached_read("file", path, where, _read_any)


def read_frf(path: Path, where: str) -> Any:
    """A whole :class:`~fbsfast.FRF` file in memory (any format; cached)."""
    return _cached_read("frf", path, where, io.read)


def read_responses(path: Path, where: str) -> Any:
    """An operating file (:func:`fbsfast.io.read_operating`: spectra or a CSD; cached)."""
    return _cached_read("operating", path, where, io.read_operating)


def _bushing_file(path: Path, where: str, freq: np.ndarray) -> Any:

    def load():
        if not path.exists():
            raise JobError(f"{where}: file {str(path)!r} does not exist")
        try:
            with np.load(path, allow_pickle=False) as z:
                if "K" not in z or "freq" not in z:
                    raise JobError(f"{where}: {str(path)!r} must hold arrays 'freq' and 'K' (has {sorted(z)})")
                return np.asarray(z["freq"], float), np.asarray(z["K"])
        except (ValueError, OSError) as e:
            raise JobError(f"{where}: cannot read {str(path)!r}: {e}") from None

    f, K = cached(("bushing", str(path)), load)
    if f.shape != freq.shape or not np.allclose(f, freq, rtol=1e-9, atol=0):
        raise JobError(f"{where}: {str(path)!r} gives K on {f.size} lines that differ from the substructures' "
                       f"{freq.size} lines")
    return Bushing(K, freq=f)


def _with_loss(conn: Any, eta: float) -> Any:

    if isinstance(conn, Spring):
        return Spring(conn.k, loss_factor=eta)
    if isinstance(conn, Bushing):
        return Bushing(conn.K, freq=conn.freq, loss_factor=eta)
    if isinstance(conn, Rigid):
        return conn
    raise JobError(f"cannot set the loss factor of {conn!r}")


def _reciprocal_pairs(frf: Any) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Every ``(H_ij, H_ji)`` pair a labelled FRF holds both of."""
    o = {x: k for k, x in enumerate(frf.outputs)}
    i = {x: k for k, x in enumerate(frf.inputs)}
    both = [x for x in frf.outputs if x in i]
    return [((o[a], i[b]), (o[b], i[a])) for n, a in enumerate(both) for b in both[n + 1:]]


def _condition(frf: Any, cond: dict[str, Any], name: str, params: dict[str, Any]) -> Any:

    sym = cond.get("symmetrise")
    if "symmetrise" in params:
        sym = (sym or {}) if params["symmetrise"] else None
    smooth = cond.get("smooth")
    if smooth is not None and "smooth.n_components" in params:
        smooth = {k: v for k, v in smooth.items() if k != "energy"} | {"n_components": params["smooth.n_components"]}
    data = None
    if sym is not None and sym is not False and name in sym.get("substructures", [name]):
        pairs = _reciprocal_pairs(frf)
        if pairs:
            data = conditioning.symmetrise(frf.data, pairs=pairs, bands=sym.get("bands"),
                                           method=sym.get("method", "pca"))
    if smooth is not None and smooth is not False and name in smooth.get("substructures", [name]):
        r = conditioning.smooth(frf.data if data is None else data, smooth.get("n_components"),
                                energy=smooth.get("energy"), bands=smooth.get("bands"),
                                axis=smooth.get("axis", "inputs"))
        data = r.H
    if data is None:
        return frf
    return FRF.from_validated(frf.freq, data, frf.outputs, frf.inputs, frf.quantity)


def _conditioned(cond: dict[str, Any], name: str, params: dict[str, Any]) -> bool:
    sym = cond.get("symmetrise")
    if "symmetrise" in params:
        sym = (sym or {}) if params["symmetrise"] else None
    smooth = cond.get("smooth")
    return any(op is not None and op is not False and name in op.get("substructures", [name])
               for op in (sym, smooth))


def build_assembly(job: Job, params: dict[str, Any]) -> Any:
    """The :class:`~fbsfast.Assembly` of one variant."""
    return assembly_from(job.spec, job, params, "")


def assembly_from(tables: dict[str, Any], job: Job, params: dict[str, Any], prefix: str, *,
                  lazy: bool = True) -> Any:
    """The :class:`~fbsfast.Assembly` of ``tables``: the ``substructures``,
    ``connections`` and ``conditioning`` of the job's top level (``prefix``
    empty) or of a TPA transfer at ``prefix``, the job's ``[dataset]``, a
    variant's ``params``. ``lazy``: HDF5 substructures read chunk by chunk
    as the coupling needs them (else whole, in memory)."""

    spec, where = job.spec, str(job.path)
    at = f"{prefix}." if prefix else ""
    ds = None
    if "dataset" in spec:
        ds_spec = dict(spec["dataset"])
        for k in ("seed", "noise", "size"):
            if f"dataset.{k}" in params:
                ds_spec[k] = params[f"dataset.{k}"]
        ds = _dataset(ds_spec)
    subs: dict[str, tuple[Any, bool]] = {}
    if "substructures" in tables:
        for name, sub in tables["substructures"].items():
            if "dataset" in sub:
                frf = getattr(ds, sub["dataset"])
            else:
                read = _read_file if lazy else read_frf
                frf = read(job.base / sub["path"], f"{where}: key '{at}substructures.{name}.path'")
            subs[name] = (frf, bool(sub.get("negate", False)))
    else:
        subs = {"A": (ds.A, False), "B": (ds.B, False)}
    cond = tables.get("conditioning", {})
    asm = Assembly()
    for name, (frf, negate) in subs.items():
        if _conditioned(cond, name, params):
            if not isinstance(frf, FRF):
                frf = frf.read()    # conditioning works over bands of lines: the whole FRF in memory
            frf = _condition(frf, cond, name, params)
        try:
            asm.add(name, frf, negate=negate)
        except ValueError as e:
            raise JobError(f"{where}: key '{at}substructures.{name}': {e}") from None
    freq = asm.freq
    if "connections" in tables:
        conns = []
        for i, c in enumerate(tables["connections"]):
            key = f"{where}: key '{at}connections[{i}]'"
            t = c["type"]
            if t == "rigid":
                conn = Rigid()
            elif t == "spring":
                k = c["k"]
                try:
                    conn = Spring(k, loss_factor=c.get("loss_factor", 0.0))
                except (TypeError, ValueError) as e:
                    raise JobError(f"{key}.k: {e}") from None
            else:
                conn = _bushing_file(job.base / c["file"], f"{key}.file", freq)
                if c.get("loss_factor"):
                    conn = _with_loss(conn, float(c["loss_factor"]))
            conns.append((c["a"], c["a_dofs"], c.get("b"), c.get("b_dofs"), conn, c["name"], key))
    else:
        conns = [(a, ad, b, bd, conn, name, f"{where}: dataset connection {name!r}")
                 for a, ad, b, bd, conn, name in ds.connections]
    names = [c[5] for c in conns]
    for k in params:
        head, _, tail = k.partition(".")
        if head in ("stiffness", "loss_factor") and tail and tail not in names:
            raise JobError(f"{where}: variant parameter {k!r}: no connection {tail!r}{closest(tail, names)}")
    for a, ad, b, bd, conn, name, key in conns:
        if f"stiffness.{name}" in params:
            eta = getattr(conn, "loss_factor", 0.0)
            conn = Spring(float(params[f"stiffness.{name}"]), loss_factor=eta)
        eta = params.get(f"loss_factor.{name}", params.get("loss_factor"))
        if eta is not None:
            conn = _with_loss(conn, float(eta))
        try:
            asm.connect(a, ad, b, bd, conn, name=name)
        except ValueError as e:
            raise JobError(f"{key}: {e}") from None
    return asm


def solve_options(job: Job, params: dict[str, Any]) -> SolveOptions:
    """The solve options of one variant: the job's, with the variant's over
    them (both checked when the job was parsed)."""
    opts = {k: job.spec["job"][k] for k in SOLVE_KEYS if k in job.spec["job"]}
    opts.update({k: params[k] for k in SOLVE_KEYS if k in params})
    return SolveOptions(**opts)
