"""Batch coupling from a job file: ``fbsfast couple JOB.toml``.

A job file (TOML) names the substructures (UFF 58 / HDF5 / npz files, or a
generated dataset), the connections (rigid, springs, ``K(ω)`` from a file),
the conditioning, the outputs and inputs, and a list or a grid of variants.
Every variant is one coupling; its result is written atomically (HDF5, UFF
58 and/or npz) and recorded in ``manifest.json`` (job hash, fbsfast version,
variant parameters, output files with SHA-256 checksums, timings, a
condition-number summary, a status per variant), rewritten atomically after
every variant: a killed run loses at most the variants in progress, and
``--resume`` skips the variants whose files verify against the manifest.

The unit of work is a *task*: one variant over one range of lines (the whole
band, or ``chunk_lines`` lines when ``[job] distribute_lines`` is set). The
same task function runs in this process (``--executor local``) or on a
dask.distributed cluster (``--executor dask``); only the driver writes files,
so workers need no shared file system for the results, and the results are
identical either way.

The job file format is documented in ``docs/jobs.md`` and by the example in
``examples/roadnoise_job.toml``.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import time
import tomllib
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from . import dofs as _dofs

MANIFEST = "manifest.json"
MANIFEST_FORMAT = "fbsfast-run/1"
FORMATS = {"hdf5": ".h5", "uff": ".uff", "npz": ".npz"}
CONNECTORS = ("rigid", "spring", "bushing")

_TOP = {"job", "dataset", "substructures", "connections", "conditioning", "variants"}
_JOB = {"name", "outputs", "inputs", "formats", "method", "rcond", "rtol", "atol", "rank", "trunc", "mode",
        "cond_limit", "info", "chunk_lines", "distribute_lines", "threads"}
_DATASET = {"generator", "size", "seed", "noise"}
_SUB = {"path", "dataset", "negate"}
_CONN = {"name", "a", "a_dofs", "b", "b_dofs", "type", "k", "loss_factor", "K", "file"}
_COND = {"symmetrise", "smooth"}
_SYM = {"substructures", "bands", "method"}
_SMOOTH = {"substructures", "n_components", "energy", "bands", "axis"}
_SOLVE = ("method", "rcond", "rtol", "atol", "rank", "trunc", "mode", "cond_limit")


class JobError(ValueError):
    """A job file that cannot run: the message names the file and the key."""


def _closest(word: str, known: Iterable[str]) -> str:
    return _dofs.closest(word, sorted(known))


# ======================================================================================
# The job file
# ======================================================================================

@dataclass
class Job:
    """A parsed and checked job file (no data loaded)."""

    path: Path
    text: str
    sha256: str
    spec: dict[str, Any]
    variants: list[dict[str, Any]]

    @property
    def name(self) -> str:
        return self.spec["job"].get("name", self.path.stem)

    @property
    def base(self) -> Path:
        return self.path.parent


def load_job(path: Any) -> Job:
    """Read and check a job file; :class:`JobError` names what is wrong."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise JobError(f"{p}: cannot read the job file: {e.strerror or e}") from None
    text = raw.decode("utf-8", errors="replace")
    try:
        spec = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise JobError(f"{p}: not valid TOML: {e}") from None
    return parse_job(spec, p, text)


def parse_job(spec: dict[str, Any], path: Path, text: str = "") -> Job:
    where = str(path)
    _keys(spec, _TOP, "", where)
    job = _table(spec, "job", where, required=True)
    _keys(job, _JOB, "job.", where)
    for key in ("outputs", "inputs"):
        v = job.get(key)
        if isinstance(v, str):
            job[key] = v = [v]
        if not (isinstance(v, list) and v and all(isinstance(x, str) for x in v)):
            raise JobError(f"{where}: key 'job.{key}' must be a non-empty list of labels, got {v!r}")
    formats = job.setdefault("formats", ["hdf5"])
    if isinstance(formats, str):
        job["formats"] = formats = [formats]
    if not (isinstance(formats, list) and formats):
        raise JobError(f"{where}: key 'job.formats' must be a list among {list(FORMATS)}")
    for f in formats:
        if f not in FORMATS:
            raise JobError(f"{where}: key 'job.formats': unknown format {f!r}{_closest(str(f), FORMATS)}")
    for key in ("chunk_lines", "threads"):
        v = job.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise JobError(f"{where}: key 'job.{key}' must be a positive integer, got {v!r}")
    for key in ("info", "distribute_lines"):
        if not isinstance(job.get(key, True if key == "info" else False), bool):
            raise JobError(f"{where}: key 'job.{key}' must be true or false, got {job[key]!r}")
    _check_solve(job, "job.", where)

    ds = spec.get("dataset")
    if ds is not None:
        _need_table(ds, "dataset", where)
        _keys(ds, _DATASET, "dataset.", where)
        if ds.get("generator", "road_noise") != "road_noise":
            raise JobError(f"{where}: key 'dataset.generator': unknown generator {ds['generator']!r} "
                           f"(known: 'road_noise')")
        ds.setdefault("generator", "road_noise")
        _check_dataset(ds, "dataset.", where)

    subs = spec.get("substructures")
    if subs is None:
        if ds is None:
            raise JobError(f"{where}: no [substructures] and no [dataset]: nothing to couple")
    else:
        _need_table(subs, "substructures", where)
        if not subs:
            raise JobError(f"{where}: [substructures] is empty")
        for name, sub in subs.items():
            key = f"substructures.{name}"
            _need_table(sub, key, where)
            _keys(sub, _SUB, key + ".", where)
            if ("path" in sub) == ("dataset" in sub):
                raise JobError(f"{where}: key '{key}' needs exactly one of 'path' (a file) or 'dataset' "
                               f"(a substructure of the [dataset])")
            if "dataset" in sub and ds is None:
                raise JobError(f"{where}: key '{key}.dataset' refers to a [dataset], but the job has none")
            if "dataset" in sub and sub["dataset"] not in ("A", "B"):
                raise JobError(f"{where}: key '{key}.dataset' must be 'A' or 'B', got {sub['dataset']!r}")
            if "path" in sub and not isinstance(sub["path"], str):
                raise JobError(f"{where}: key '{key}.path' must be a file name, got {sub['path']!r}")
            if not isinstance(sub.get("negate", False), bool):
                raise JobError(f"{where}: key '{key}.negate' must be true or false")

    conns = spec.get("connections")
    if conns is None:
        if ds is None:
            raise JobError(f"{where}: no [[connections]] (and no [dataset] to take them from)")
    else:
        if not isinstance(conns, list) or not conns:
            raise JobError(f"{where}: 'connections' must be an array of tables [[connections]]")
        names = set()
        for i, c in enumerate(conns):
            key = f"connections[{i}]"
            _need_table(c, key, where)
            _keys(c, _CONN, key + ".", where)
            for k in ("a", "a_dofs"):
                if k not in c:
                    raise JobError(f"{where}: key '{key}' has no '{k}'")
            for k in ("a_dofs", "b_dofs"):
                if k in c and not (isinstance(c[k], list) and c[k] and all(isinstance(x, str) for x in c[k])):
                    raise JobError(f"{where}: key '{key}.{k}' must be a non-empty list of labels")
            if ("b" in c) != ("b_dofs" in c):
                raise JobError(f"{where}: key '{key}': give both 'b' and 'b_dofs', or neither (to the ground)")
            t = c.setdefault("type", "rigid")
            if t not in CONNECTORS:
                raise JobError(f"{where}: key '{key}.type': unknown connector {t!r}{_closest(str(t), CONNECTORS)}")
            if t == "spring" and "k" not in c:
                raise JobError(f"{where}: key '{key}': a spring needs 'k' (N/m, one value, one per pair, "
                               f"or a table by direction)")
            if t == "bushing" and "file" not in c:
                raise JobError(f"{where}: key '{key}': a bushing needs 'file' (npz with arrays 'freq' and 'K')")
            if t == "rigid" and ({"k", "file", "loss_factor"} & set(c)):
                raise JobError(f"{where}: key '{key}': a rigid connection takes no "
                               f"{sorted({'k', 'file', 'loss_factor'} & set(c))}")
            c.setdefault("name", f"c{i}")
            if c["name"] in names:
                raise JobError(f"{where}: key '{key}.name': {c['name']!r} is used twice")
            names.add(c["name"])

    cond = spec.get("conditioning", {})
    _need_table(cond, "conditioning", where)
    _keys(cond, _COND, "conditioning.", where)
    for op, allowed in (("symmetrise", _SYM), ("smooth", _SMOOTH)):
        v = cond.get(op)
        if v is None or v is False:
            continue
        if v is True:
            cond[op] = v = {}
        _need_table(v, f"conditioning.{op}", where)
        _keys(v, allowed, f"conditioning.{op}.", where)
        if op == "smooth" and ("n_components" in v) == ("energy" in v):
            raise JobError(f"{where}: key 'conditioning.smooth' needs one of 'n_components' or 'energy'")

    variants = _variants(spec.get("variants"), where)
    return Job(path.resolve() if path.exists() else path, text,
               hashlib.sha256(text.encode()).hexdigest(), spec, variants)


def _keys(d: dict, allowed: set, prefix: str, where: str) -> None:
    for k in d:
        if k not in allowed:
            raise JobError(f"{where}: unknown key '{prefix}{k}'{_closest(k, allowed)}")


def _table(spec: dict, key: str, where: str, required: bool = False) -> dict:
    v = spec.get(key)
    if v is None:
        if required:
            raise JobError(f"{where}: no [{key}] table")
        return {}
    _need_table(v, key, where)
    return v


def _need_table(v: Any, key: str, where: str) -> None:
    if not isinstance(v, dict):
        raise JobError(f"{where}: key '{key}' must be a table, got {type(v).__name__} {v!r}")


def _check_solve(d: dict, prefix: str, where: str) -> None:
    m = d.get("method", "svd")
    if m not in ("svd", "lu", "auto"):
        raise JobError(f"{where}: key '{prefix}method' must be 'svd', 'lu' or 'auto', got {m!r}")
    for k in ("rcond", "rtol", "atol", "cond_limit"):
        v = d.get(k)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0):
            raise JobError(f"{where}: key '{prefix}{k}' must be a non-negative number, got {v!r}")
    for k in ("rank", "trunc"):
        v = d.get(k)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
            raise JobError(f"{where}: key '{prefix}{k}' must be a non-negative integer, got {v!r}")
    if d.get("mode", "remove") not in ("remove", "keep"):
        raise JobError(f"{where}: key '{prefix}mode' must be 'remove' or 'keep', got {d['mode']!r}")


def _check_dataset(ds: dict, prefix: str, where: str) -> None:
    if ds.get("size", "S") not in ("S", "M", "L", "XL"):
        raise JobError(f"{where}: key '{prefix}size' must be one of S, M, L, XL, got {ds.get('size')!r}")
    if ds.get("size") == "XL":
        raise JobError(f"{where}: key '{prefix}size': XL is written to disk by the generator; generate it with "
                       f"fbsfast.datasets.road_noise('XL', path=...) and name its files in [substructures]")
    s = ds.get("seed", 0)
    if isinstance(s, bool) or not isinstance(s, int) or s < 0:
        raise JobError(f"{where}: key '{prefix}seed' must be a non-negative integer, got {s!r}")
    n = ds.get("noise", 0.0)
    if isinstance(n, bool) or not isinstance(n, (int, float)) or not np.isfinite(n) or n < 0:
        raise JobError(f"{where}: key '{prefix}noise' must be a number >= 0, got {n!r}")


# -------------------------------------------------------------------- variants
# A variant parameter: "stiffness.NAME", "loss_factor" / "loss_factor.NAME",
# "dataset.seed|noise|size", a solve option, "symmetrise" (on/off),
# "smooth.n_components".
_VARIANT_SOLVE = set(_SOLVE)


def _variants(v: Any, where: str) -> list[dict[str, Any]]:
    if v is None:
        return [{}]
    _need_table(v, "variants", where)
    _keys(v, {"grid", "list"}, "variants.", where)
    grid = v.get("grid", {})
    lst = v.get("list", [])
    _need_table(grid, "variants.grid", where)
    if not isinstance(lst, list) or not all(isinstance(x, dict) for x in lst):
        raise JobError(f"{where}: key 'variants.list' must be an array of tables")
    for k, vals in grid.items():
        if not isinstance(vals, list) or not vals:
            raise JobError(f"{where}: key 'variants.grid.{k}' must be a non-empty list of values")
    combos = [dict(zip(grid, c)) for c in itertools.product(*grid.values())] if grid else [{}]
    out = [{**base, **c} for base in (lst or [{}]) for c in combos]
    for i, params in enumerate(out):
        for k, val in params.items():
            _check_param(k, val, f"variants (variant {i + 1}) key '{k}'", where)
    return out


def _check_param(k: str, val: Any, what: str, where: str) -> None:
    head, _, tail = k.partition(".")
    number = not isinstance(val, bool) and isinstance(val, (int, float)) and np.isfinite(val)
    if head == "stiffness" and tail:
        if not (number and val > 0):
            raise JobError(f"{where}: {what}: a stiffness must be a positive number, got {val!r}")
    elif head == "loss_factor":
        if not (number and val >= 0):
            raise JobError(f"{where}: {what}: a loss factor must be a number >= 0, got {val!r}")
    elif head == "dataset" and tail in ("seed", "noise", "size"):
        _check_dataset({tail: val}, "dataset.", f"{where}: {what}")
    elif head in _VARIANT_SOLVE and not tail:
        _check_solve({head: val}, "", f"{where}: {what}")
    elif k == "symmetrise":
        if not isinstance(val, bool):
            raise JobError(f"{where}: {what}: must be true or false")
    elif k == "smooth.n_components":
        if isinstance(val, bool) or not isinstance(val, int) or val < 1:
            raise JobError(f"{where}: {what}: must be a positive integer")
    else:
        known = ["stiffness.<connection>", "loss_factor", "loss_factor.<connection>", "dataset.seed",
                 "dataset.noise", "dataset.size", "symmetrise", "smooth.n_components", *_SOLVE]
        raise JobError(f"{where}: {what}: unknown variant parameter (known: {', '.join(known)})")


def variant_name(index: int) -> str:
    return f"v{index + 1:04d}"


# ======================================================================================
# Building a variant's coupling
# ======================================================================================

_CACHE: dict[Any, Any] = {}     # per process: generated datasets and read files


def _cached(key: Any, make: Callable[[], Any]) -> Any:
    if key not in _CACHE:
        if len(_CACHE) > 16:
            _CACHE.clear()
        _CACHE[key] = make()
    return _CACHE[key]


def _dataset(ds_spec: dict[str, Any]) -> Any:
    from .datasets import road_noise

    size, seed, noise = ds_spec.get("size", "S"), int(ds_spec.get("seed", 0)), float(ds_spec.get("noise", 0.0))
    return _cached(("road_noise", size, seed, noise), lambda: road_noise(size, seed=seed, noise=noise))


def _read_file(path: Path, where: str) -> Any:
    from . import io

    def load():
        if not path.exists():
            raise JobError(f"{where}: file {str(path)!r} does not exist")
        try:
            if path.suffix.lower() in (".h5", ".hdf5"):
                return io.open_hdf5(path)           # read lazily, chunk by chunk
            return io.read(path)
        except (ValueError, OSError) as e:
            raise JobError(f"{where}: cannot read {str(path)!r}: {e}") from None

    st = path.stat() if path.exists() else None
    return _cached(("file", str(path), st.st_mtime_ns if st else 0, st.st_size if st else 0), load)


def _bushing_file(path: Path, where: str, freq: np.ndarray) -> Any:
    from .connectors import Bushing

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

    f, K = _cached(("bushing", str(path)), load)
    if f.shape != freq.shape or not np.allclose(f, freq, rtol=1e-9, atol=0):
        raise JobError(f"{where}: {str(path)!r} gives K on {f.size} lines that differ from the substructures' "
                       f"{freq.size} lines")
    return Bushing(K, freq=f)


def _with_loss(conn: Any, eta: float) -> Any:
    from .connectors import Bushing, Rigid, Spring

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
    from . import conditioning
    from .frf import FRF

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
    return FRF._raw(frf.freq, data, frf.outputs, frf.inputs, frf.quantity)


def _conditioned(cond: dict[str, Any], name: str, params: dict[str, Any]) -> bool:
    sym = cond.get("symmetrise")
    if "symmetrise" in params:
        sym = (sym or {}) if params["symmetrise"] else None
    smooth = cond.get("smooth")
    return any(op is not None and op is not False and name in op.get("substructures", [name])
               for op in (sym, smooth))


def build_assembly(job: Job, params: dict[str, Any]) -> Any:
    """The :class:`~fbsfast.Assembly` of one variant."""
    from .assembly import Assembly
    from .connectors import Rigid, Spring
    from .frf import FRF

    spec, where = job.spec, str(job.path)
    ds = None
    if "dataset" in spec:
        ds_spec = dict(spec["dataset"])
        for k in ("seed", "noise", "size"):
            if f"dataset.{k}" in params:
                ds_spec[k] = params[f"dataset.{k}"]
        ds = _dataset(ds_spec)
    subs: dict[str, tuple[Any, bool]] = {}
    if "substructures" in spec:
        for name, sub in spec["substructures"].items():
            frf = getattr(ds, sub["dataset"]) if "dataset" in sub else _read_file(job.base / sub["path"],
                                                                                    f"{where}: key 'substructures.{name}.path'")
            subs[name] = (frf, bool(sub.get("negate", False)))
    else:
        subs = {"A": (ds.A, False), "B": (ds.B, False)}
    cond = spec.get("conditioning", {})
    asm = Assembly()
    for name, (frf, negate) in subs.items():
        if _conditioned(cond, name, params):
            if not isinstance(frf, FRF):
                frf = frf.read()    # conditioning works over bands of lines: the whole FRF in memory
            frf = _condition(frf, cond, name, params)
        try:
            asm.add(name, frf, negate=negate)
        except ValueError as e:
            raise JobError(f"{where}: key 'substructures.{name}': {e}") from None
    freq = asm.freq
    if "connections" in spec:
        conns = []
        for i, c in enumerate(spec["connections"]):
            key = f"{where}: key 'connections[{i}]'"
            t = c["type"]
            if t == "rigid":
                conn = Rigid()
            elif t == "spring":
                k = c["k"]
                try:
                    conn = Spring(k, loss_factor=float(c.get("loss_factor", 0.0)))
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
            raise JobError(f"{where}: variant parameter {k!r}: no connection {tail!r}{_closest(tail, names)}")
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


def solve_options(job: Job, params: dict[str, Any]) -> dict[str, Any]:
    opts = {k: job.spec["job"][k] for k in _SOLVE if k in job.spec["job"]}
    opts.update({k: params[k] for k in _SOLVE if k in params})
    return opts


# ======================================================================================
# Tasks: one variant over a range of lines (runs here or on a dask worker)
# ======================================================================================

@dataclass
class Task:
    variant: int
    lines: tuple[int, int] | None      # None: every line


def run_task(job_text: str, job_path: str, task: Task, threads: int | None) -> dict[str, Any]:
    """Couple one variant over one range of lines; returns the data, not files.

    Top-level and picklable (dask ships it to its workers): the job is
    re-parsed from its text, the data loaded (and cached) where it runs.
    """
    job = _job_from_text(job_text, job_path)
    params = job.variants[task.variant]
    t0 = time.perf_counter()
    asm = build_assembly(job, params)
    spec = job.spec["job"]
    want_info = bool(spec.get("info", True))
    opts = solve_options(job, params)
    nf = asm.freq.size
    lo, hi = task.lines if task.lines is not None else (0, nf)
    chunk = int(spec.get("chunk_lines", 1024))
    try:
        parts = list(asm.couple_chunks(spec["outputs"], spec["inputs"], chunk_lines=chunk, lines=slice(lo, hi),
                                       return_info=want_info, threads=threads, **opts))
    except ValueError as e:
        raise JobError(f"{job.path}: {e}") from None
    if want_info:
        from .info import SolveInfo

        frfs = [p[1][0] for p in parts]
        info = SolveInfo.concatenate([p[1][1] for p in parts])
        cond, rank = info.cond, info.rank
    else:
        frfs = [p[1] for p in parts]
        cond = rank = None
    first = frfs[0]
    return {"variant": task.variant, "lines": (lo, hi), "data": np.concatenate([f.data for f in frfs]),
            "outputs": list(first.outputs), "inputs": list(first.inputs), "quantity": first.quantity,
            "freq": asm.freq, "cond": cond, "rank": rank, "size": len(asm._pair_labels()),
            "seconds": time.perf_counter() - t0}


def _job_from_text(text: str, path: str) -> Job:
    key = ("job", hashlib.sha256(text.encode()).hexdigest(), path)
    return _cached(key, lambda: parse_job(tomllib.loads(text), Path(path), text))


def tasks_of(job: Job, variant: int, n_lines: int | None) -> list[Task]:
    spec = job.spec["job"]
    if not spec.get("distribute_lines") or n_lines is None:
        return [Task(variant, None)]
    step = int(spec.get("chunk_lines", 1024))
    return [Task(variant, (a, min(n_lines, a + step))) for a in range(0, n_lines, step)]


# ======================================================================================
# The run: manifest, files, resume
# ======================================================================================

def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass
class Run:
    job: Job
    out: Path
    manifest: dict[str, Any] = field(default_factory=dict)

    @property
    def manifest_path(self) -> Path:
        return self.out / MANIFEST

    def save(self) -> None:
        from .io import atomic_path

        self.manifest["updated"] = _now()
        text = json.dumps(self.manifest, indent=2, default=_json_default) + "\n"
        with atomic_path(self.manifest_path, overwrite=True) as tmp:
            Path(tmp).write_text(text, encoding="utf-8")

    def verified(self, record: dict[str, Any]) -> bool:
        """A done variant whose every file exists with its recorded checksum."""
        if record.get("status") != "done" or not record.get("files"):
            return False
        for f in record["files"]:
            p = self.out / f["path"]
            if not p.exists() or p.stat().st_size != f["bytes"] or sha256_file(p) != f["sha256"]:
                return False
        return True


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def prepare(job: Job, out: Path, resume: bool, force: bool) -> Run:
    """The run directory: fresh, resumed (same job), or refused."""
    from . import __version__

    run = Run(job, out)
    ours = [variant_name(i) + ext for i in range(len(job.variants)) for ext in FORMATS.values()]
    if run.manifest_path.exists():
        try:
            old = json.loads(run.manifest_path.read_text(encoding="utf-8"))
            if old.get("format") != MANIFEST_FORMAT:
                raise ValueError(f"format {old.get('format')!r}")
        except ValueError as e:
            if not force:
                raise JobError(f"{run.manifest_path}: not an fbsfast run manifest ({e}); use --force to start "
                               f"over") from None
            old = None
        if old is not None and not force:
            if not resume:
                raise JobError(f"{out} holds a run already: --resume to finish it, --force to start over")
            if old.get("job", {}).get("sha256") != job.sha256:
                raise JobError(f"{out} holds a run of another job (or the job file changed since): "
                               f"--force to start over")
            run.manifest = old
            return run
    elif not force:
        existing = [n for n in ours if (out / n).exists()]
        if existing:
            raise JobError(f"{out} holds result files but no manifest ({', '.join(existing[:3])}"
                           f"{', …' if len(existing) > 3 else ''}): --force to overwrite them")
    run.manifest = {
        "format": MANIFEST_FORMAT,
        "job": {"path": str(job.path), "name": job.name, "sha256": job.sha256},
        "fbsfast": __version__,
        "started": _now(),
        "variants": [{"index": i, "name": variant_name(i), "params": p, "status": "pending", "files": []}
                     for i, p in enumerate(job.variants)],
    }
    run.save()
    return run


def write_result(run: Run, index: int, parts: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Join a variant's chunks and write its files (each atomically)."""
    from . import io
    from .frf import FRF

    parts = sorted(parts, key=lambda p: p["lines"][0])
    first = parts[0]
    data = np.concatenate([p["data"] for p in parts]) if len(parts) > 1 else first["data"]
    frf = FRF._raw(first["freq"], data, tuple(first["outputs"]), tuple(first["inputs"]), first["quantity"])
    files = []
    for fmt in run.job.spec["job"]["formats"]:
        path = run.out / (variant_name(index) + FORMATS[fmt])
        if fmt == "hdf5":
            io.write_hdf5(path, frf, overwrite=True)
        elif fmt == "uff":
            io.write_uff(path, frf, overwrite=True)
        else:
            io.write_npz(path, frf, overwrite=True)
        files.append({"path": path.name, "format": fmt, "sha256": sha256_file(path), "bytes": path.stat().st_size})
    return files


def cond_summary(parts: list[dict[str, Any]]) -> dict[str, Any] | None:
    if parts[0]["cond"] is None:
        return None
    cond = np.concatenate([p["cond"] for p in parts])
    rank = np.concatenate([p["rank"] for p in parts])
    finite = cond[np.isfinite(cond)]
    return {"max": float(finite.max()) if finite.size else None,
            "median": float(np.median(finite)) if finite.size else None,
            "singular_lines": int(np.count_nonzero(~np.isfinite(cond))),
            "truncated_lines": int(np.count_nonzero(rank < parts[0]["size"])),
            "interface_size": int(parts[0]["size"])}


def preflight(job: Job) -> None:
    """Build the first variant and resolve the outputs and inputs, so that a
    bad label or an unreadable file stops the job before anything is written."""
    asm = build_assembly(job, job.variants[0])
    spec = job.spec["job"]
    for key in ("outputs", "inputs"):
        try:
            asm._global(spec[key], key[:-1], "row" if key == "outputs" else "col")
        except ValueError as e:
            raise JobError(f"{job.path}: key 'job.{key}': {e}") from None


def _clean_stale(out: Path, names: list[str]) -> None:
    """Temporary files a killed run left behind (``atomic_path`` names them
    ``.NAME.<hex>.tmp``); the finished files are never touched."""
    for n in names:
        for tmp in out.glob(f".{n}.*.tmp"):
            tmp.unlink(missing_ok=True)


class _Lock:
    """One ``fbsfast couple`` per run directory at a time (an flock on
    ``DIR/.fbsfast-run.lock``, released by the OS if the process dies)."""

    def __init__(self, out: Path):
        self.path = out / ".fbsfast-run.lock"

    def __enter__(self) -> "_Lock":
        import fcntl

        self.f = open(self.path, "a+")
        try:
            fcntl.flock(self.f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.f.close()
            raise JobError(f"{self.path.parent}: another fbsfast couple is running in this directory") from None
        return self

    def __exit__(self, *exc: Any) -> None:
        self.f.close()


def execute(job: Job, out: Any, *, resume: bool = False, force: bool = False, threads: int | None = None,
            executor: str = "local", scheduler: str | None = None, progress: bool = True,
            log: Callable[[str], None] = print) -> int:
    """Run every variant not yet done; returns the number of failed variants."""
    if executor not in ("local", "dask"):
        raise JobError(f"unknown executor {executor!r} (local or dask)")
    preflight(job)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with _Lock(out):
        run = prepare(job, out, resume, force)
        _clean_stale(out, [MANIFEST] + [variant_name(i) + e for i in range(len(job.variants))
                                         for e in FORMATS.values()])
        return _execute(run, resume, threads, executor, scheduler, progress, log)


def _execute(run: Run, resume: bool, threads, executor: str, scheduler, progress: bool, log) -> int:
    job = run.job
    records = run.manifest["variants"]
    todo = []
    for r in records:
        if resume and run.verified(r):
            continue
        if resume and r.get("status") == "done":
            log(f"{r['name']}: files do not verify against the manifest: running it again")
        r.update(status="pending", files=[], error=None)
        todo.append(r["index"])
    skipped = len(records) - len(todo)
    if skipped:
        log(f"resume: {skipped} of {len(records)} variants verified and kept")
    run.save()
    threads = threads or job.spec["job"].get("threads")
    if executor == "local":
        failed = _execute_local(run, todo, threads, progress, log)
    else:
        failed = _execute_dask(run, todo, threads, scheduler, progress, log)
    run.manifest["finished"] = _now()
    run.save()
    return failed


def _n_lines(job: Job) -> int | None:
    """The job's line count (loaded only when lines are distributed)."""
    if not job.spec["job"].get("distribute_lines"):
        return None
    return build_assembly(job, job.variants[0]).freq.size


def _finish(run: Run, index: int, parts: list[dict[str, Any]], error: str | None, log) -> bool:
    rec = run.manifest["variants"][index]
    if error is None:
        try:
            rec["files"] = write_result(run, index, parts)
        except (OSError, ValueError) as e:
            error = f"cannot write the result: {e}"
    if error is None:
        rec.update(status="done", error=None, seconds=sum(p["seconds"] for p in parts),
                   cond=cond_summary(parts), finished=_now())
    else:
        rec.update(status="failed", error=error, files=[], finished=_now())
        log(f"{rec['name']} {rec['params']}: FAILED: {error}")
    run.save()
    return error is None


def _bar(total: int, desc: str, unit: str, enabled: bool, position: int = 0):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, position=position, leave=position == 0)


def _throttle() -> None:
    # testing aid: FBSFAST_JOB_THROTTLE seconds of pause after each variant, so that a
    # test can interrupt a run between two variants
    t = os.environ.get("FBSFAST_JOB_THROTTLE")
    if t:
        time.sleep(float(t))


def _execute_local(run: Run, todo: list[int], threads, progress: bool, log) -> int:
    job = run.job
    failed = 0
    try:
        n_lines = _n_lines(job)
    except JobError as e:
        n_lines = None
        log(f"cannot load the data: {e}")
    with _bar(len(todo), "variants", "variant", progress) as vbar:
        for index in todo:
            tasks = tasks_of(job, index, n_lines)
            parts, error = [], None
            with _bar(len(tasks), f"  {variant_name(index)} lines", "chunk", progress and len(tasks) > 1, 1) as lbar:
                for t in tasks:
                    try:
                        parts.append(run_task(job.text, str(job.path), t, threads))
                    except (JobError, ValueError, np.linalg.LinAlgError) as e:
                        error = str(e)
                        break
                    lbar.update(1)
            failed += not _finish(run, index, parts, error, log)
            vbar.update(1)
            _throttle()
    return failed


def _execute_dask(run: Run, todo: list[int], threads, scheduler: str | None, progress: bool, log) -> int:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise JobError("--executor dask needs dask.distributed: pip install 'fbsfast[dask]'") from None
    job = run.job
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        n = max(1, min(2, os.cpu_count() or 1))
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    failed = 0
    try:
        n_lines = _n_lines(job)
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        per_task_threads = threads or max(1, (os.cpu_count() or 1) // workers)
        futures, owner = [], {}
        for index in todo:
            for t in tasks_of(job, index, n_lines):
                fut = client.submit(run_task, job.text, str(job.path), t, per_task_threads, pure=False)
                futures.append(fut)
                owner[fut.key] = index
        left = {i: sum(1 for f in futures if owner[f.key] == i) for i in todo}
        parts: dict[int, list] = {i: [] for i in todo}
        errors: dict[int, str] = {}
        with _bar(len(todo), "variants", "variant", progress) as vbar:
            for fut in as_completed(futures):
                index = owner[fut.key]
                try:
                    parts[index].append(fut.result())
                except Exception as e:  # a worker's error, re-raised here: recorded, the others go on
                    errors.setdefault(index, str(e))
                left[index] -= 1
                if left[index] == 0:
                    failed += not _finish(run, index, parts.pop(index), errors.get(index), log)
                    vbar.update(1)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return failed


# ======================================================================================
# fbsfast info / fbsfast report
# ======================================================================================

def describe_file(path: Any) -> str:
    """What an FRF file holds: labels, lines, band, quantity."""
    from . import io

    p = Path(path)
    if not p.exists():
        raise JobError(f"{p}: no such file")
    try:
        if p.suffix.lower() in (".h5", ".hdf5"):
            with io.open_hdf5(p) as f:
                freq, outs, ins, q, dtype = f.freq, f.outputs, f.inputs, f.quantity, str(f.dtype)
        else:
            f = io.read(p)
            freq, outs, ins, q, dtype = f.freq, f.outputs, f.inputs, f.quantity, str(f.data.dtype)
    except (ValueError, OSError) as e:
        raise JobError(f"{p}: cannot read: {e}") from None
    df = np.diff(freq)
    step = f"{df[0]:g} Hz" if df.size and np.allclose(df, df[0]) else "non-uniform"
    show = lambda labels: ", ".join(labels[:8]) + (f", … ({len(labels)} in all)" if len(labels) > 8 else "")  # noqa: E731
    return "\n".join([
        f"{p}: {q}, {dtype}",
        f"  lines:   {freq.size}, {freq[0]:g} – {freq[-1]:g} Hz, step {step}",
        f"  outputs: {len(outs)}: {show(list(outs))}",
        f"  inputs:  {len(ins)}: {show(list(ins))}",
    ])


def report(run_dir: Any, outputs: list[str] | None = None, inputs: list[str] | None = None,
           band: tuple[float, float] | None = None) -> list[Path]:
    """Plots of chosen FRFs across the variants of a run, overlaid, and a
    table of the variant parameters with the band RMS of each chosen FRF
    (dB) and the worst interface condition number: ``report.md`` and
    ``report.html`` in the run directory. Returns the files written."""
    import html as _html

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import io
    from .io import atomic_path

    d = Path(run_dir)
    mpath = d / MANIFEST
    if not mpath.exists():
        raise JobError(f"{d}: no {MANIFEST}: not a run directory of fbsfast couple")
    try:
        man = json.loads(mpath.read_text(encoding="utf-8"))
    except ValueError as e:
        raise JobError(f"{mpath}: not valid JSON: {e}") from None
    done = [v for v in man.get("variants", []) if v.get("status") == "done" and v.get("files")]
    if not done:
        raise JobError(f"{d}: no finished variant to report")
    frfs = {}
    for v in done:
        f = sorted(v["files"], key=lambda f: ["hdf5", "npz", "uff"].index(f["format"]))[0]
        try:
            frfs[v["name"]] = io.read(d / f["path"])
        except (ValueError, OSError) as e:
            raise JobError(f"{d / f['path']}: cannot read: {e}") from None
    first = next(iter(frfs.values()))
    outs = outputs or list(first.outputs[:2])
    ins = inputs or list(first.inputs[:1])
    pairs = [(o, i) for o in outs for i in ins]
    for o, i in pairs:
        if o not in first.outputs or i not in first.inputs:
            raise JobError(f"{d}: the results have no FRF {o} / {i} "
                           f"(outputs {list(first.outputs)[:6]}…, inputs {list(first.inputs)})")
    freq = first.freq
    sel = np.ones(freq.size, bool) if band is None else (freq >= band[0]) & (freq <= band[1])
    written: list[Path] = []
    images = []
    for k, (o, i) in enumerate(pairs):
        fig, ax = plt.subplots(figsize=(8, 4))
        for name, frf in frfs.items():
            h = frf.data[:, frf.outputs.index(o), frf.inputs.index(i)]
            with np.errstate(divide="ignore"):
                ax.plot(frf.freq, 20 * np.log10(np.abs(h)), lw=0.9, label=name)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("|H| [dB]")
        ax.set_title(f"{o} / {i}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        img = d / f"report_{k + 1}.png"
        with atomic_path(img, overwrite=True) as tmp:
            fig.savefig(tmp, dpi=100, format="png")
        plt.close(fig)
        images.append((img.name, f"{o} / {i}"))
        written.append(img)
    keys = sorted({k for v in done for k in v["params"]})
    head = ["variant", *keys, *[f"RMS {o}/{i} [dB]" for o, i in pairs], "max cond", "truncated lines", "time [s]"]
    rows = []
    for v in done:
        frf = frfs[v["name"]]
        rms = []
        for o, i in pairs:
            h = frf.data[sel, frf.outputs.index(o), frf.inputs.index(i)]
            rms.append(f"{20 * np.log10(np.sqrt(np.mean(np.abs(h) ** 2))):.2f}")
        c = v.get("cond") or {}
        rows.append([v["name"], *[str(v["params"].get(k, "")) for k in keys], *rms,
                     f"{c['max']:.3g}" if c.get("max") is not None else "—", str(c.get("truncated_lines", "—")),
                     f"{v.get('seconds', 0):.2f}"])
    failed = [v for v in man["variants"] if v.get("status") == "failed"]
    title = f"fbsfast run: {man.get('job', {}).get('name', d.name)}"
    md = [f"# {title}", "", f"Job `{man['job'].get('path')}` (sha256 {man['job'].get('sha256', '')[:12]}…), "
          f"fbsfast {man.get('fbsfast')}, {len(done)} variants done, {len(failed)} failed"
          + (f", band {band[0]:g}–{band[1]:g} Hz" if band else "") + ".", "",
          "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    md.append("")
    for v in failed:
        md.append(f"- **{v['name']} failed** {v['params']}: {v.get('error')}")
    md += ["", *[f"![{cap}]({name})" for name, cap in images], ""]
    h = [f"<!doctype html><meta charset='utf-8'><title>{_html.escape(title)}</title>",
         f"<h1>{_html.escape(title)}</h1><p>{_html.escape(md[2])}</p><table border=1 cellpadding=4>",
         "<tr>" + "".join(f"<th>{_html.escape(x)}</th>" for x in head) + "</tr>"]
    h += ["<tr>" + "".join(f"<td>{_html.escape(x)}</td>" for x in r) + "</tr>" for r in rows]
    h.append("</table>")
    h += [f"<p><b>{_html.escape(v['name'])} failed</b>: {_html.escape(str(v.get('error')))}</p>" for v in failed]
    h += [f"<h3>{_html.escape(cap)}</h3><img src='{name}'>" for name, cap in images]
    for name, text in (("report.md", "\n".join(md)), ("report.html", "\n".join(h) + "\n")):
        with atomic_path(d / name, overwrite=True) as tmp:
            Path(tmp).write_text(text, encoding="utf-8")
        written.append(d / name)
    return written
