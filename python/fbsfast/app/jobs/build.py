"""Building one variant's coupling from a parsed job: the data (generated
or read, cached per process), the conditioning, the connectors with the
variant's parameters, the solve options."""

from __future__ import annotations

import threading
import time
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

__all__ = ["build_assembly", "assembly_from", "solve_options", "cached", "read_frf", "read_responses",
           "shared_inputs", "prime", "setup_taken", "describe_input", "clear_cache"]

_CACHE: dict[Any, Any] = {}     # per process: generated datasets and read files
_LOCK = threading.Lock()        # guards _CACHE and _MAKING
_MAKING: dict[Any, threading.Lock] = {}   # one lock per key being made
_SETUP = threading.local()      # this thread's setup time and the inputs it made (see setup_taken)


def cached(key: Any, make: Callable[[], Any]) -> Any:
    """``make()`` once per ``key`` in this process (at most 17 kept).

    Threads of one dask worker run tasks at once: the first to ask for a
    key makes it, the others wait for it instead of making their own copy
    (a dataset is seconds of work and hundreds of MB). The time spent
    making or waiting counts as this thread's setup (:func:`setup_taken`).
    """
    with _LOCK:
        if key in _CACHE:
            return _CACHE[key]
        lock = _MAKING.setdefault(key, threading.Lock())
    t0 = time.perf_counter()
    outer = not getattr(_SETUP, "depth", 0)      # a make() inside a make() is timed by the outer one
    _SETUP.depth = getattr(_SETUP, "depth", 0) + 1
    try:
        with lock:
            with _LOCK:
                if key in _CACHE:            # made by another thread while this one waited
                    return _CACHE[key]
            value = make()
            _note_made(key)
            with _LOCK:
                if len(_CACHE) > 16:
                    _CACHE.clear()
                _CACHE[key] = value
                _MAKING.pop(key, None)
            return value
    finally:
        _SETUP.depth -= 1
        if outer:
            _SETUP.seconds = getattr(_SETUP, "seconds", 0.0) + time.perf_counter() - t0


def clear_cache() -> None:
    """Forget every cached input of this process (a cold start: benchmarks, tests)."""
    with _LOCK:
        _CACHE.clear()


def _note_made(key: Any) -> None:
    made = getattr(_SETUP, "made", None)
    if made is None:
        made = _SETUP.made = []
    made.append(describe_input(key))


def setup_taken() -> tuple[float, list[str]]:
    """This thread's setup since the last call: the seconds spent making (or
    waiting for) cached inputs, and what it made; both reset."""
    s, made = getattr(_SETUP, "seconds", 0.0), getattr(_SETUP, "made", None) or []
    _SETUP.seconds, _SETUP.made = 0.0, []
    return s, made


def describe_input(key: Any) -> str:
    """A cached input in words (the manifest's setup entries)."""
    if key[0] == "road_noise":
        return f"road_noise(size={key[1]!r}, seed={key[2]}, noise={key[3]})"
    if key[0] == "job":
        return "job file parsed"
    return f"{key[0]} {key[1]}"


def _dataset_key(ds_spec: dict[str, Any]) -> tuple[Any, ...]:
    return ("road_noise", ds_spec.get("size", "S"), int(ds_spec.get("seed", 0)), float(ds_spec.get("noise", 0.0)))


def _dataset(ds_spec: dict[str, Any]) -> Any:
    key = _dataset_key(ds_spec)
    _, size, seed, noise = key
    return cached(key, lambda: road_noise(size, seed=seed, noise=noise))


def _variant_dataset_spec(job: Job, params: dict[str, Any]) -> dict[str, Any] | None:
    """The job's ``[dataset]`` with a variant's ``dataset.*`` parameters over it."""
    if "dataset" not in job.spec:
        return None
    ds_spec = dict(job.spec["dataset"])
    for k in ("seed", "noise", "size"):
        if f"dataset.{k}" in params:
            ds_spec[k] = params[f"dataset.{k}"]
    return ds_spec


def shared_inputs(job: Job, variants: list[int]) -> dict[Any, Any]:
    """The generated datasets that ``variants`` of ``job`` need and this
    process holds already (the driver's preflight made variant 0's), by
    cache key: what a dask driver scatters to its workers once, so that no
    worker generates them again. Files are not in it: workers read their own."""
    keys = set()
    for i in variants:
        ds_spec = _variant_dataset_spec(job, job.variants[i] if job.kind != "tpa" else {})
        if ds_spec is not None:
            keys.add(_dataset_key(ds_spec))
    with _LOCK:
        return {k: _CACHE[k] for k in sorted(keys, key=repr) if k in _CACHE}


def prime(entries: dict[Any, Any] | None) -> None:
    """Put inputs made elsewhere (:func:`shared_inputs`, scattered) into this
    process's cache, where they are missing; a dask worker holds one copy."""
    if not entries:
        return
    with _LOCK:
        for k, v in entries.items():
            if k not in _CACHE:
                if len(_CACHE) > 16:
                    _CACHE.clear()
                _CACHE[k] = v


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

    where = str(job.path)
    at = f"{prefix}." if prefix else ""
    ds = None
    ds_spec = _variant_dataset_spec(job, params)
    if ds_spec is not None:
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
