"""A TPA job (a job file with a ``[tpa]`` table): blocked forces identified
from operating data, validated on board, and transferred to new receivers.

Its variants are steps: variant 0, ``forces``, identifies the blocked forces
(:func:`fbsfast.tpa.blocked_forces`) on the identification system — an
assembled FRF file or the job's substructures and connections — and writes

- ``forces.h5``: the forces (operating HDF5, ``quantity = "force"``, spectra
  or CSD as the responses);
- ``inversion.npz``: the per-line inversion report (:class:`~fbsfast.tpa.InversionInfo`
  columns, the method and choice, the indicators and force labels);
- ``validation.json`` (with validation channels): median level error, consistency,
  per-channel and per-band errors;

then one variant per ``[[tpa.transfer]]`` predicts its targets through the
new receiver (:meth:`~fbsfast.tpa.Forces.predict`) and ranks the paths
(:meth:`~fbsfast.tpa.Forces.contributions`): ``transfer_NAME.h5`` (operating)
and ``transfer_NAME.contributions.json``. The run directory, manifest,
resume, lock and executors are those of a coupling job (:mod:`.run`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ... import io
from ...data import dofs
from ...data.frf import FRF
from ...io import atomic_path
from ...tpa import REPORT, Forces, InversionInfo, blocked_forces
from .build import assembly_from, read_frf, read_responses
from .spec import TPA_KEYS, TRANSFER_FILES, Job, JobError

__all__ = ["FORCES", "INVERSION", "VALIDATION", "FILE_PATTERN", "result_names", "transfer_files", "run_step",
           "write_step", "load_forces", "preflight_tpa", "validation_summary"]

FORCES = "forces.h5"
INVERSION = "inversion.npz"
VALIDATION = "validation.json"
#: the file names a TPA run owns (for ``--force``)
FILE_PATTERN = (r"forces\.h5|inversion\.npz|validation\.json"
                r"|transfer_[A-Za-z0-9][A-Za-z0-9_-]*(\.h5|\.contributions\.json)")
#: the validation bands when ``tpa.validation_bands`` is not given: this many of equal width
DEFAULT_BANDS = 10


def _transfer(job: Job, index: int) -> dict[str, Any]:
    return job.spec["tpa"]["transfer"][index - 1]


def transfer_files(name: str) -> tuple[str, str]:
    """A transfer's prediction (operating HDF5) and contribution (JSON) file names."""
    pred, contrib = (pattern.format(name) for pattern in TRANSFER_FILES)
    return pred, contrib


def result_names(job: Job) -> list[str]:
    """Every file a run of ``job`` may write."""
    return [FORCES, INVERSION, VALIDATION] + [n for tr in job.spec["tpa"]["transfer"]
                                              for n in transfer_files(tr["name"])]


def _responses(job: Job) -> Any:
    t = job.spec["tpa"]
    return read_responses(job.base / t["responses"], f"{job.path}: key 'tpa.responses'")


def _identification_system(job: Job) -> Any:
    t = job.spec["tpa"]
    if "frf" in t:
        return read_frf(job.base / t["frf"], f"{job.path}: key 'tpa.frf'")
    return assembly_from(job.spec, job, {}, "", lazy=False)


def _receiver(job: Job, index: int) -> Any:
    tr = _transfer(job, index)
    key = f"tpa.transfer[{index - 1}]"
    if "frf" in tr:
        return read_frf(job.base / tr["frf"], f"{job.path}: key '{key}.frf'")
    return assembly_from(tr, job, {}, key, lazy=False)


# ------------------------------------------------------------------ checks before the run
def _labels_in(have: Any, labels: list[str], what: str, key: str, job: Job) -> None:

    known = set(have)
    for x in labels:
        if x not in known:
            raise JobError(f"{job.path}: key '{key}': {x!r} is not among the {what}{dofs.closest(x, sorted(known))}")


def preflight_tpa(job: Job) -> None:
    """Read the responses and the identification system and resolve every
    label of ``[tpa]`` (and each FRF transfer's targets and interface), so
    that a bad label, file or frequency axis stops the job before anything
    is written."""

    t = job.spec["tpa"]
    resp = _responses(job)
    interface = t["interface"]
    val = t.get("validation", [])
    _labels_in(resp.channels, val, "response channels", "tpa.validation", job)
    ind = t.get("indicators") or [c for c in resp.channels if c not in set(val)]
    _labels_in(resp.channels, ind, "response channels", "tpa.indicators", job)
    if not ind:
        raise JobError(f"{job.path}: key 'tpa.indicators': no indicator channel is left (every response channel "
                       f"is a validation channel)")
    system = _identification_system(job)
    if isinstance(system, FRF):
        _labels_in(system.inputs, interface, "inputs of the FRF 'tpa.frf'", "tpa.interface", job)
        _labels_in(system.outputs, ind, "outputs of the FRF 'tpa.frf'", "tpa.indicators", job)
        _labels_in(system.outputs, val, "outputs of the FRF 'tpa.frf'", "tpa.validation", job)
    else:
        for key, labels in (("tpa.interface", interface), ("tpa.indicators", ind), ("tpa.validation", val)):
            try:
                if labels:
                    system.dof_indices(labels, "input" if key == "tpa.interface" else "output")
            except ValueError as e:
                raise JobError(f"{job.path}: key '{key}': {e}") from None
    try:
        resp.same_lines(system.freq, "tpa.responses vs the identification system")
    except ValueError as e:
        raise JobError(f"{job.path}: key 'tpa.responses': {e}") from None
    for i, tr in enumerate(t["transfer"]):
        if "frf" in tr:
            frf = _receiver(job, i + 1)
            key = f"tpa.transfer[{i}]"
            _labels_in(frf.outputs, tr["targets"], f"outputs of {tr['frf']!r}", f"{key}.targets", job)
            _labels_in(frf.inputs, interface, f"inputs of {tr['frf']!r} (the interface)", f"{key}.frf", job)


# ------------------------------------------------------------------ the steps
def run_step(job: Job, index: int, given: Any, threads: int | None) -> dict[str, Any]:
    """Variant ``index`` of a TPA job: the forces (0) or a transfer (its
    receiver, ``given`` the forces); returns the data, not files."""

    t = job.spec["tpa"]
    t0 = time.perf_counter()
    if index == 0:
        kw = {k: t[k] for k in TPA_KEYS if k in t}
        try:
            forces = blocked_forces(_identification_system(job), _responses(job), t["interface"],
                                    indicators=t.get("indicators"), validation=t.get("validation"),
                                    threads=threads, **kw)
        except ValueError as e:
            raise JobError(f"{job.path}: the identification: {e}") from None
        return {"variant": 0, "lines": (0, forces.freq.size), "forces": forces, "cond": None,
                "summary": _forces_summary(forces, t), "seconds": time.perf_counter() - t0}
    tr = _transfer(job, index)
    forces = given
    try:
        system = _receiver(job, index)
        if isinstance(system, FRF):
            paths = system.sel(tr["targets"], list(forces.labels))
        else:       # couple the new receiver once, for the prediction and the contributions
            paths = system.couple(tr["targets"], list(forces.labels), threads=threads)
        pred = forces.predict(paths, tr["targets"], threads=threads)
        contrib = forces.contributions(paths, tr["targets"], groups=t.get("groups"), threads=threads)
        band = t.get("band")
        ranking = {x: {"dof": contrib.ranking(x, by="dof", band=band),
                       "group": contrib.ranking(x, by="group", band=band),
                       "power_dof": contrib.ranking(x, by="dof", band=band, normalised=False)}
                   for x in tr["targets"]}
    except ValueError as e:
        raise JobError(f"{job.path}: key 'tpa.transfer[{index - 1}]' ({tr['name']}): {e}") from None
    rms = pred.band_rms(tuple(band) if band else None)
    summary = {"targets": len(tr["targets"]), "band": band,
               "rms": {x: float(rms[k]) for k, x in enumerate(pred.channels)},
               "top_path": {x: ranking[x]["dof"][0][0] for x in tr["targets"]}}
    return {"variant": index, "lines": (0, pred.n_lines), "prediction": pred, "ranking": ranking, "cond": None,
            "summary": summary, "seconds": time.perf_counter() - t0}


def _cond_stats(info: Any) -> dict[str, Any]:
    c = info.cond
    fin = c[np.isfinite(c)]
    return {"max": float(fin.max()) if fin.size else None, "median": float(np.median(fin)) if fin.size else None,
            "singular_lines": int(np.count_nonzero(~np.isfinite(c)))}


def _forces_summary(forces: Any, t: dict[str, Any]) -> dict[str, Any]:
    out = {"lines": int(forces.freq.size), "forces": len(forces.labels), "indicators": len(forces.indicators),
           "kind": forces.data.kind, "method": forces.info.method, "choice": forces.info.choice,
           "cond": _cond_stats(forces.info)}
    if forces.validation is not None:
        v = validation_summary(forces.validation, t.get("validation_bands"))
        out["validation"] = {k: v[k] for k in ("median_abs_level_error_db", "median_consistency",
                                               "median_relative_error")}
    return out


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def validation_summary(v: Any, edges: list[float] | None) -> dict[str, Any]:
    """The on-board validation as JSON: medians over lines and channels,
    per channel, and the level error per band (``edges`` in Hz; default
    ``DEFAULT_BANDS`` bands of equal width over the lines)."""
    f = v.freq
    if edges is None:
        edges = list(np.linspace(f[0], f[-1], DEFAULT_BANDS + 1)) if f.size > 1 else [f[0], f[0] + 1.0]
        edges[-1] = np.nextafter(edges[-1], np.inf)     # the last line belongs to the last band
    band_err, centres = v.band_error_db(edges)
    return {
        "channels": list(v.channels),
        "median_abs_level_error_db": float(np.median(np.abs(v.error_db))),
        "median_level_error_db": float(np.median(v.error_db)),
        "median_consistency": float(np.median(v.consistency)),
        "min_consistency": float(np.min(v.consistency)),
        "median_relative_error": float(np.median(v.relative_error)),
        "per_channel": {c: {"median_level_error_db": float(np.median(v.error_db[:, k])),
                            "median_abs_level_error_db": float(np.median(np.abs(v.error_db[:, k])))}
                        for k, c in enumerate(v.channels)},
        "bands": {"edges_hz": [float(e) for e in edges], "centres_hz": [float(c) for c in centres],
                  "level_error_db": {c: [_finite(x) for x in band_err[:, k]] for k, c in enumerate(v.channels)}},
    }


# ------------------------------------------------------------------ files
def _json(path: Path, obj: Any) -> None:

    text = json.dumps(obj, indent=2) + "\n"
    with atomic_path(path, overwrite=True) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")


def _inversion_npz(path: Path, forces: Any) -> None:

    info = forces.info
    arrays = {name: getattr(info, name) for name in REPORT}
    arrays.update(freq=info.freq, method=np.array(info.method), choice=np.array(info.choice),
                  bands=info.bands if info.bands is not None else np.zeros(0, np.int64),
                  indicators=np.array(forces.indicators), forces=np.array(forces.labels),
                  response_quantity=np.array(forces.response_quantity))
    with atomic_path(path, overwrite=True) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)


def write_step(out: Path, job: Job, index: int, part: dict[str, Any]) -> list[Path]:
    """Write variant ``index``'s files (each atomically); returns their paths."""

    if index == 0:
        forces = part["forces"]
        paths = [out / FORCES, out / INVERSION]
        io.write_operating_hdf5(paths[0], forces.data, overwrite=True)
        _inversion_npz(paths[1], forces)
        if forces.validation is not None:
            paths.append(out / VALIDATION)
            _json(paths[2], validation_summary(forces.validation, job.spec["tpa"].get("validation_bands")))
        return paths
    tr = _transfer(job, index)
    pred_name, contrib_name = transfer_files(tr["name"])
    io.write_operating_hdf5(out / pred_name, part["prediction"], overwrite=True)
    band = job.spec["tpa"].get("band")
    _json(out / contrib_name, {"transfer": tr["name"], "band_hz": band, "by": ["dof", "group"],
                               "ranking": {x: {k: [[n, s] for n, s in r[k]] for k in r}
                                           for x, r in part["ranking"].items()}})
    return [out / pred_name, out / contrib_name]


def load_forces(out: Path) -> Any:
    """The :class:`~fbsfast.tpa.Forces` of a run directory, from
    ``forces.h5`` and ``inversion.npz`` (no validation)."""

    try:
        data = io.read_operating(out / FORCES)
        with np.load(out / INVERSION, allow_pickle=False) as z:
            cols = {name: z[name] for name in REPORT}
            bands = z["bands"] if z["bands"].size else None
            info = InversionInfo(z["freq"], **cols, method=str(z["method"]), choice=str(z["choice"]), bands=bands)
            indicators = tuple(str(x) for x in z["indicators"])
            quantity = str(z["response_quantity"])
    except (OSError, ValueError, KeyError) as e:
        raise JobError(f"{out}: cannot read the identified forces: {e}") from None
    return Forces(data, "blocked", indicators, info, None, quantity)
