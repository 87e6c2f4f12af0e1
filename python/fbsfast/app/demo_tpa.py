"""``fbsfast demo --tpa``: component TPA on a generated road-noise vehicle, checked.

Generates the road-noise dataset (:func:`fbsfast.datasets.road_noise`) and
an operating run of it (:meth:`~fbsfast.datasets.RoadNoise.operating`: ISO
8608 road loads at the tyre patch, the vehicle's responses at body channels,
the exact blocked forces and a modified body B′), then runs the component
TPA of :mod:`fbsfast.tpa` the way an NVH engineer does and compares every
step with the exact answer of the models' own matrices:

1. **identification** of the blocked forces at the body side of the
   bushings and mounts, in situ on the vehicle (``Y_C[ind, b]⁺ u[ind]``,
   the assembly coupled for the indicators), with the validation channels
   left out — numpy's ``pinv`` without noise, Tikhonov with the parameter
   chosen per line by generalised cross-validation with noise (``pinv`` is
   shown beside it); by the free velocity of the source too, as a
   cross-check;
2. **on-board validation**: the forces predict the validation channels,
   compared with their measurement per line and per band;
3. **transfer** to the modified body B′ (``run.assembly2()``): the targets
   (the cabin microphone and body channels) predicted and compared with the
   A + B′ vehicle's exact responses per line and per band in dB, and in CSD
   form (``S_ff = X S_uu Xᴴ``, ``S_tt = Y S_ff Yᴴ``) as the band RMS at the
   microphone;
4. **path ranking** at the microphone on B′ by connection over
   :data:`RANKING_BAND`, beside the ranking the exact forces give.

The noise (``noise``) is on the operating responses only: the FRFs, the free
motion of the source and the run's CSD are the model's, noiseless (the
noise on FRFs is the coupling demo's subject, ``fbsfast demo --noise``).

The check is stated: without noise the largest transfer error at the
targets below :data:`NOISELESS_DB`; with noise the median transfer error at
the targets at most ``tolerance_db`` (default :data:`TOLERANCE_DB`, the
coupling demo's); the verdict says why when it does not hold.
"""
from __future__ import annotations

import html
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import plots, tpa
from .._core import __version__
from ..data import dofs
from ..data.operating import Operating
from ..datasets import road_noise
from ..io import atomic_path
from ..tpa import Validation
from .demo import TOLERANCE_DB, html_table, print_rows, verdict

__all__ = ["run", "print_table", "verdict", "band_edges", "level_db", "NOISELESS_DB", "TOLERANCE_DB", "MIC",
           "N_BANDS", "N_CASES", "RANKING_BAND", "DEFAULT_OUT"]

#: the output folder of ``fbsfast demo --tpa``: its own, so that its report.md leaves the coupling demo's alone
DEFAULT_OUT = "fbsfast-demo-tpa"
#: the check without noise: the largest transfer error at the targets (dB, every line and target)
NOISELESS_DB = 1e-6
#: the cabin microphone: the target of the band RMS and of the path ranking
MIC = "B/mic:reri:S"
#: the band of the path ranking (Hz): structure-borne road noise; below it the road's displacement PSD
#: (∝ n⁻², ISO 8608) puts nearly all path power on the lowest lines, the rigid-body range
RANKING_BAND = (20.0, 500.0)
#: bands of the per-band tables (log-spaced over the lines)
N_BANDS = 10
#: operating cases of the run
N_CASES = 8


def band_edges(freq: np.ndarray, n: int = N_BANDS) -> np.ndarray:
    """``n`` log-spaced bands over the lines: ``n + 1`` edges from the first
    line to just above the last (so that every line falls in a band)."""
    f = np.asarray(freq, dtype=float)
    return np.geomspace(f[0], f[-1] * (1 + 1e-9), n + 1)


def level_db(pred: Any, exact: Any) -> np.ndarray:
    """``10 log10(P_pred / P_exact)`` per line and channel of two
    :class:`~fbsfast.data.operating.Operating` (``P``: the auto-spectrum, or the
    mean power over the cases)."""

    return Validation.compare(pred, exact).error_db


def _write_text(path: Path, text: str) -> None:

    with atomic_path(path, overwrite=True) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per line ``‖a − b‖ / ‖b‖`` (Frobenius over forces and cases)."""
    return np.linalg.norm(a - b, axis=(1, 2)) / np.linalg.norm(b, axis=(1, 2))


def _force_errors(F: Any, exact: np.ndarray) -> dict[str, float]:
    rel = _relative(F.values, exact)
    k = int(np.argmax(rel))
    return {"median_rel": float(np.median(rel)), "max_rel": float(rel.max()), "worst_freq": float(F.freq[k]),
            "worst_cond": float(F.info.cond[k])}


def _transfer_errors(pred: Any, exact: Any, edges: np.ndarray) -> dict[str, Any]:

    v = Validation.compare(pred, exact)
    e = np.abs(v.error_db)
    band, _ = v.band_error_db(edges)
    k, t = np.unravel_index(int(np.argmax(e)), e.shape)
    return {"median_db": float(np.median(e)), "max_db": float(e.max()), "worst_freq": float(pred.freq[k]),
            "worst_target": pred.channels[t], "per_target": [(c, float(np.median(e[:, i])), float(e[:, i].max()))
                                                             for i, c in enumerate(pred.channels)],
            "band_db": band}


#: the reference sound pressure of a sound pressure level (dB re 20 µPa)
P_REF = 20e-6


def spl_db(p_rms: Any) -> Any:
    """Sound pressure level ``20 log10(p_rms / 20 µPa)`` [dB re 20 µPa]."""
    return 20 * np.log10(np.asarray(p_rms) / P_REF)


def _rms(op: Any) -> float:
    """The RMS at the microphone over every line, by one rule for both forms:
    the sum over the lines of the power per line — ``√(Σ mean |u|²)`` of
    line-amplitude spectra (``√(G Δf)`` per line), ``√(Σ S Δf)`` of a CSD per
    Hz (``E[U Uᴴ] = S Δf``). (:meth:`~fbsfast.data.operating.Operating.band_rms`
    integrates by the trapezoid rule, which weights the first and last lines
    by one half: on a spectrum with much of its power on its first line — the
    body's bounce under the road's ``n⁻²`` PSD — it reads lower.)"""
    mic = op.sel([MIC])
    power = mic.auto()[:, 0].real
    if mic.is_csd:
        power = power * _line_spacing(mic.freq)
    return float(np.sqrt(power.sum()))


def _line_spacing(freq: np.ndarray) -> np.ndarray:
    """The width of each line's band (Δf per line; the midpoints' spacing on an uneven axis)."""
    f = np.asarray(freq, dtype=float)
    if f.size == 1:
        return np.array([f[0]])
    edges = np.concatenate([[f[0] - (f[1] - f[0]) / 2], (f[1:] + f[:-1]) / 2, [f[-1] + (f[-1] - f[-2]) / 2]])
    return np.diff(edges)


def _rms_row(pred: Any, exact: Any) -> dict[str, float]:
    p, x = _rms(pred), _rms(exact)
    return {"rms": p, "rms_exact": x, "error_db": float(20 * np.log10(p / x)), "spl_db": float(spl_db(p)),
            "spl_exact_db": float(spl_db(x))}


def run(size: str = "S", out: Any = DEFAULT_OUT, seed: int = 0, noise: float = 0.0, plots: bool = True,
        progress: bool = True, tolerance_db: float = TOLERANCE_DB) -> dict:
    """Run the TPA demo; returns its figures and writes the report.

    Parameters
    ----------
    size : {"S", "M", "L"}
        The dataset size.
    out : path
        Output folder (report.md, report.html and the PNG files).
    seed : int
        Seed of the dataset and of the run (phases and noise).
    noise : float
        Relative noise on the operating responses (>= 0); with noise the
        forces are identified with Tikhonov + GCV.
    plots : bool
        Write the PNG files.
    progress : bool
        A progress bar.
    tolerance_db : float
        With noise: the median transfer error at the targets allowed (dB).

    Returns
    -------
    dict
        ``forces``, ``free_velocity``, ``pinv`` (with noise): the force
        errors; ``validation``; ``transfer`` (per line and band, per
        target); ``band_rms`` (spectra and CSD at the microphone);
        ``ranking``; ``bands``; ``timings``; ``check`` (``ok``,
        ``tolerance``, ``text``); ``files``; ``objects`` (the
        :class:`~fbsfast.tpa.Forces` and predictions).
    """

    if not (np.isfinite(tolerance_db) and tolerance_db > 0):
        raise ValueError(f"tolerance_db must be > 0, got {tolerance_db!r}")
    if not (np.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be a finite level >= 0, got {noise!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = ["generate dataset", "operating run", "identify in situ + validate", "free velocity",
             "transfer to B′", "CSD form", "path ranking", "plots"]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(names), desc="fbsfast demo --tpa", unit="step", leave=False)
    timings: dict[str, float] = {}
    clock = [time.perf_counter()]

    def step(name: str) -> None:
        now = time.perf_counter()
        timings[name] = now - clock[0]
        clock[0] = now
        if bar is not None:
            bar.set_postfix_str(name)
            bar.update(1)

    ds = road_noise(size, seed=seed)
    step(names[0])
    orun = ds.operating(n_cases=N_CASES, seed=seed, noise=noise)
    step(names[1])
    reg = {"method": "tikhonov", "choice": "gcv"} if noise > 0 else {"method": "pinv"}
    asm = ds.assembly()
    F = tpa.blocked_forces(asm, orun.responses, orun.interface, indicators=orun.indicators,
                           validation=orun.validation, **reg)
    step(names[2])
    Fv = tpa.free_velocity(orun.source_frf, orun.free_velocity)
    step(names[3])
    asm2 = orun.assembly2()
    pred = F.predict(asm2, orun.targets)
    step(names[4])
    Fc = tpa.blocked_forces(asm, orun.responses_csd, orun.interface, indicators=orun.indicators, **reg)
    St = Fc.predict(asm2, [MIC])
    step(names[5])
    groups = {f"B/{y}": c[5] for c in ds.connections for y in c[3]}
    paths = F.contributions(asm2, [MIC], groups=groups)
    rband = (max(RANKING_BAND[0], float(ds.freq[0])), min(RANKING_BAND[1], float(ds.freq[-1])))
    ranking = paths.ranking(MIC, by="group", band=rband)
    power = dict(paths.ranking(MIC, by="group", band=rband, normalised=False))
    # the same ranking with the exact blocked forces (the same paths on B′)
    exact_forces = Operating.spectra(ds.freq, orun.blocked_forces, orun.interface, orun.responses.cases,
                                     quantity="force")
    exact_paths = replace(F, data=exact_forces, validation=None).contributions(asm2, [MIC], groups=groups)
    exact_share = dict(exact_paths.ranking(MIC, by="group", band=rband))
    ranking_rows = [(name, share, float(np.sqrt(power[name])), exact_share[name]) for name, share in ranking]
    step(names[6])

    edges = band_edges(ds.freq)
    val = F.validation
    vband, _ = val.band_error_db(edges)
    transfer = _transfer_errors(pred, orun.targets_exact2, edges)
    lines_in = np.histogram(ds.freq, edges)[0]
    bands = [{"lo": float(edges[j]), "hi": float(edges[j + 1]), "lines": int(lines_in[j]),
              "validation_db": float(np.max(np.abs(vband[j]))), "transfer_db": float(np.max(np.abs(
                  transfer["band_db"][j])))} for j in range(edges.size - 1) if lines_in[j] > 0]
    info = F.info
    with np.errstate(divide="ignore", invalid="ignore"):
        lam_rel = info.parameter / info.sigma_max if info.method == "tikhonov" else None
    r: dict[str, Any] = {
        "size": size, "seed": seed, "noise": float(noise), "fbsfast": __version__, "lines": int(ds.freq.size),
        "band": (float(ds.freq[0]), float(ds.freq[-1])), "n_cases": N_CASES, "interface": list(orun.interface),
        "indicators": list(orun.indicators), "validation_channels": list(orun.validation),
        "targets": list(orun.targets), "tolerance_db": float(tolerance_db),
        "method": info.method, "choice": info.choice,
        "lam_rel_median": float(np.nanmedian(lam_rel)) if lam_rel is not None else None,
        "cond_median": float(np.nanmedian(info.cond)), "cond_max": float(np.nanmax(info.cond)),
        "forces": _force_errors(F, orun.blocked_forces),
        "free_velocity": _force_errors(Fv, orun.blocked_forces),
        "validation": {"median_db": float(np.median(np.abs(val.error_db))),
                       "max_db": float(np.max(np.abs(val.error_db))),
                       "median_consistency": float(np.median(val.consistency)),
                       "min_consistency": float(np.min(val.consistency)), "summary": val.summary()},
        "transfer": {k: v for k, v in transfer.items() if k != "band_db"},
        "band_rms": {"spectra": _rms_row(pred, orun.targets_exact2), "csd": _rms_row(St, orun.targets_csd2)},
        "ranking": ranking_rows, "ranking_band": rband, "bands": bands,
    }
    if noise > 0:  # the same identification without regularisation, for comparison
        Fp = tpa.blocked_forces(asm, orun.responses, orun.interface, indicators=orun.indicators,
                                validation=orun.validation)
        pp = Fp.predict(asm2, orun.targets)
        tp = _transfer_errors(pp, orun.targets_exact2, edges)
        r["pinv"] = {**_force_errors(Fp, orun.blocked_forces), "transfer_median_db": tp["median_db"],
                     "transfer_max_db": tp["max_db"],
                     "validation_median_db": float(np.median(np.abs(Fp.validation.error_db)))}
    r["check"] = _check(r)
    r["objects"] = {"forces": F, "free_velocity": Fv, "prediction": pred, "csd_prediction": St,
                    "contributions": paths, "run": orun}
    files: list[str] = []
    if plots:
        files = _plots(out, F, exact_forces, pred, orun, St, r)
    r["files"] = files
    step(names[7])
    timings["total"] = sum(timings.values())
    r["timings"] = timings
    _report(out, r)
    if bar is not None:
        bar.close()
    return r


def _check(r: dict) -> dict:
    t, fo = r["transfer"], r["forces"]
    where = f"{t['worst_target']} at {t['worst_freq']:.2f} Hz"
    if r["noise"] == 0:
        tol = f"noiseless: largest transfer error at the targets < {NOISELESS_DB:g} dB"
        ok = t["max_db"] < NOISELESS_DB
        if ok:
            text = (f"the blocked forces identified in situ transfer to the modified body B′ exactly: the largest "
                    f"error at the targets is {t['max_db']:.1e} dB ({where}), the forces' largest relative error "
                    f"{fo['max_rel']:.1e}.")
        else:
            text = (f"the largest transfer error at the targets is {t['max_db']:.2e} dB ({where}), above "
                    f"{NOISELESS_DB:g} dB without noise. Why: the forces' largest relative error is "
                    f"{fo['max_rel']:.1e} at {fo['worst_freq']:.2f} Hz, where cond(Y_C[ind, b]) = "
                    f"{fo['worst_cond']:.1e}: the rounding of the coupled FRFs, amplified by the condition, "
                    f"exceeds the check. What to do: compare with numpy's pinv on that line; if it agrees, the "
                    f"inversion is as good as the FRFs allow and the check is too tight for this seed.")
        return {"ok": bool(ok), "tolerance": tol, "text": text}
    tol = f"noise {r['noise']:g}: median transfer error at the targets <= {r['tolerance_db']:g} dB"
    ok = t["median_db"] <= r["tolerance_db"]
    p = r["pinv"]
    story = (f"Tikhonov with GCV per line (median λ/σmax {r['lam_rel_median']:.1e}) against numpy's pinv: "
             f"forces' median relative error {fo['median_rel']:.3f} (pinv {p['median_rel']:.3f}), largest "
             f"{fo['max_rel']:.3g} (pinv {p['max_rel']:.3g}, at {p['worst_freq']:.2f} Hz where cond = "
             f"{p['worst_cond']:.2g}); transfer error median {t['median_db']:.4f} dB (pinv "
             f"{p['transfer_median_db']:.4f} dB), largest {t['max_db']:.3f} dB (pinv {p['transfer_max_db']:.3f} dB).")
    if ok:
        text = (f"the median transfer error at the targets is {t['median_db']:.4f} dB, within "
                f"{r['tolerance_db']:g} dB (largest {t['max_db']:.3f} dB, {where}). {story} On board, where no "
                f"exact answer exists, the validation channels show a median |level error| of "
                f"{r['validation']['median_db']:.3f} dB and a median consistency of "
                f"{r['validation']['median_consistency']:.4f}.")
    else:
        text = (f"the median transfer error at the targets is {t['median_db']:.3f} dB, above {r['tolerance_db']:g} "
                f"dB (largest {t['max_db']:.3f} dB, {where}). Why: the relative noise {r['noise']:g} on the "
                f"operating responses is amplified by the inversion, cond(Y_C[ind, b]) median "
                f"{r['cond_median']:.2g}, largest {r['cond_max']:.2g}. {story} What to do: lower the noise (more "
                f"averages), add indicators where the condition is worst, or choose the parameter per band "
                f"(bands= in fbsfast.tpa.blocked_forces); the on-board validation (median |level error| "
                f"{r['validation']['median_db']:.3f} dB) tells the same on a real vehicle, where no exact answer "
                f"exists.")
    return {"ok": bool(ok), "tolerance": tol, "text": text}


def _spectra(freq: Any, curves: dict, *, channel: str, reference: Any, path: Path, psd: bool = False,
             **kw: Any) -> None:
    """:func:`fbsfast.plots.spectra_figure`, a pressure (a scalar channel) as a sound pressure level in
    dB re 20 µPa (re (20 µPa)²/Hz for a PSD) rather than re 1 Pa."""
    import matplotlib.pyplot as plt

    scalar = dofs.parse(channel, "channel").is_scalar
    k = 1.0 / P_REF**2 if scalar else 1.0
    fig = plots.spectra_figure(freq, {n: np.asarray(c) * k for n, c in curves.items()}, channel=channel,
                               reference=np.asarray(reference) * k, psd=psd, **kw)
    if scalar:
        fig.axes[0].set_ylabel(f"{channel} SPL [dB re {'(20 µPa)²/Hz' if psd else '20 µPa'}]")
    plots.save(fig, path)
    plt.close(fig)


def _plots(out: Path, F: Any, exact_forces: Any, pred: Any, orun: Any, St: Any, r: dict) -> list[str]:

    files = []

    def put(name: str) -> Path:
        files.append(name)
        return out / name

    reg = (f"Tikhonov, λ by GCV per line (median λ/σmax {r['lam_rel_median']:.1e})" if r["method"] == "tikhonov"
           else "numpy's pinv")
    plots.forces_figure(F, reference=exact_forces, title=f"blocked forces in situ vs exact ({reg})",
                        path=put("tpa_forces.png"), close=True)
    plots.inversion_figure(F.info, path=put("tpa_inversion.png"), close=True)
    plots.validation_figure(F.validation, path=put("tpa_validation.png"), close=True)
    exact = orun.targets_exact2
    for i, target in enumerate(pred.channels[:2]):
        name = "tpa_target_" + target.split("/")[1].replace(":", "_").replace("+", "") + ".png"
        curves = {"predicted on B′ from the in-situ blocked forces": pred.auto()[:, i]}
        _spectra(pred.freq, curves, channel=target, quantity=exact.quantity, reference=exact.auto()[:, i],
                 reference_label="exact (A + B′)", title=f"{target} on the modified body B′: "
                 f"mean power over {r['n_cases']} cases", path=put(name))
    _spectra(St.freq, {"S_tt from S_ff (CSD form)": St.auto()[:, 0]}, channel=MIC, quantity="mixed",
             reference=orun.targets_csd2.sel([MIC]).auto()[:, 0], reference_label="exact CSD (A + B′)",
             psd=True, title=f"{MIC} on B′: auto-spectrum", path=put("tpa_mic_csd.png"))
    plots.ranking_figure([(n, s) for n, s, _, _ in r["ranking"]], rms=[v for _, _, v, _ in r["ranking"]],
                         target=MIC, quantity="mixed", band=r["ranking_band"],
                         title=f"path ranking at {MIC} on B′ by connection (identified blocked forces)",
                         path=put("tpa_path_ranking.png"), close=True)
    return files


# ---------------------------------------------------------------------- tables and report

def figure_rows(r: dict) -> list[list[str]]:
    """The table of figures: ``[quantity, value]`` rows."""
    fo, fv, v, t = r["forces"], r["free_velocity"], r["validation"], r["transfer"]
    reg = (f"Tikhonov/GCV, median λ/σmax {r['lam_rel_median']:.2e}" if r["method"] == "tikhonov"
           else "pinv")
    rows = [
        ["regularisation", reg],
        ["cond(Y_C[ind, b]) median / max", f"{r['cond_median']:.3g} / {r['cond_max']:.3g}"],
        ["forces in situ vs exact: median / max rel. error", f"{fo['median_rel']:.3e} / {fo['max_rel']:.3e}"],
        ["forces by free velocity vs exact: median / max rel.", f"{fv['median_rel']:.3e} / {fv['max_rel']:.3e}"],
    ]
    if "pinv" in r:
        p = r["pinv"]
        rows.append(["forces by pinv (no regularisation): median / max rel.",
                     f"{p['median_rel']:.3e} / {p['max_rel']:.3e}"])
    rows += [
        ["validation: median / max |level error| dB", f"{v['median_db']:.3e} / {v['max_db']:.3e}"],
        ["validation: median / min consistency", f"{v['median_consistency']:.6f} / {v['min_consistency']:.6f}"],
        ["transfer to B′ at the targets: median / max |dB|", f"{t['median_db']:.3e} / {t['max_db']:.3e}"],
    ]
    if "pinv" in r:
        p = r["pinv"]
        rows.append(["transfer by pinv: median / max |dB|",
                     f"{p['transfer_median_db']:.3e} / {p['transfer_max_db']:.3e}"])
    for k, what in (("spectra", "spectra"), ("csd", "CSD form")):
        b = r["band_rms"][k]
        rows.append([f"RMS at the mic ({what}): predicted / exact, error dB",
                     f"{b['rms']:.5g} / {b['rms_exact']:.5g} Pa ({b['spl_db']:.1f} / {b['spl_exact_db']:.1f} dB re "
                     f"20 µPa), {b['error_db']:.2e}"])
    return rows


BAND_HEAD = ["band Hz", "lines", "validation max |dB|", "transfer max |dB|"]


def band_rows(r: dict) -> list[list[str]]:
    return [[f"{b['lo']:.1f}–{b['hi']:.1f}", str(b["lines"]), f"{b['validation_db']:.3e}",
             f"{b['transfer_db']:.3e}"] for b in r["bands"]]


def _step_times(r: dict) -> str:
    return ", ".join(f"{k} {v:.3f} s" for k, v in r["timings"].items() if k != "total") + \
        f"; total {r['timings']['total']:.2f} s"


def _head(r: dict) -> str:
    return (f"{r['lines']} lines ({r['band'][0]:g}–{r['band'][1]:g} Hz), {len(r['interface'])} blocked forces "
            f"from {len(r['indicators'])} indicators, {len(r['validation_channels'])} validation channels, "
            f"{len(r['targets'])} targets, {r['n_cases']} operating cases, noise {r['noise']:g} on the responses, "
            f"seed {r['seed']}")


def _report(out: Path, r: dict) -> None:
    md = [f"# fbsfast demo --tpa — component TPA on the road-noise dataset {r['size']}", "",
          f"{_head(r)}; fbsfast {r['fbsfast']}.", "",
          f"- check: {r['check']['tolerance']}: {'OK' if r['check']['ok'] else 'NOT MET'}",
          f"- time of each step: {_step_times(r)}", "",
          "## Figures", "", "| quantity | value |", "|---|---|"]
    md += [f"| {a} | {b} |" for a, b in figure_rows(r)]
    md += ["", "Forces: per-line relative error ‖f − f_exact‖ / ‖f_exact‖ over forces and cases. Level error: "
           "10 log10 of predicted over exact (or measured) power, the mean over the cases. The noise is on the "
           "operating responses only; the FRFs, the free motion and the run's CSD are noiseless.", "",
           ("**OK**: " if r["check"]["ok"] else "**Tolerance not met**: ") + r["check"]["text"], "",
           "## Per band", "", "| " + " | ".join(BAND_HEAD) + " |", "|---|" + "---:|" * (len(BAND_HEAD) - 1)]
    md += ["| " + " | ".join(row) + " |" for row in band_rows(r)]
    md += ["", "## Transfer to B′ per target", "", "| target | median |dB| | max |dB| |", "|---|---:|---:|"]
    md += [f"| {c} | {a:.3e} | {b:.3e} |" for c, a, b in r["transfer"]["per_target"]]
    lo, hi = r["ranking_band"]
    md += ["", f"## Path ranking at {MIC} on B′ by connection, {lo:g}–{hi:g} Hz", "",
           "| rank | connection | share | RMS Pa | share with the exact forces |", "|---:|---|---:|---:|---:|"]
    md += [f"| {k} | {n} | {s:.1%} | {v:.3e} | {x:.1%} |" for k, (n, s, v, x) in enumerate(r["ranking"], 1)]
    md += ["", f"Share: of the summed path power over {lo:g}–{hi:g} Hz (below {lo:g} Hz the road's displacement "
           "PSD, ∝ n⁻², puts nearly all of it on the lowest lines, the rigid-body range where single forces are "
           "least certain)."]
    md += [""] + [f"![{f}]({f})" for f in r["files"]]
    _write_text(out / "report.md", "\n".join(md) + "\n")
    e = html.escape
    table = html_table

    page = [
        "<!doctype html><html><head><meta charset='utf-8'><title>fbsfast demo --tpa</title></head><body>",
        f"<h1>{e(md[0][2:])}</h1><p>{e(md[2])}</p>",
        f"<ul><li>{e(md[4][2:])}</li><li>{e(md[5][2:])}</li></ul>",
        "<h2>Figures</h2>", table(["quantity", "value"], figure_rows(r)),
        f"<p>{'<b>OK</b>' if r['check']['ok'] else '<b>Tolerance not met</b>'}: {e(r['check']['text'])}</p>",
        "<h2>Per band</h2>", table(BAND_HEAD, band_rows(r)),
        "<h2>Transfer to B′ per target</h2>",
        table(["target", "median |dB|", "max |dB|"], [[c, f"{a:.3e}", f"{b:.3e}"]
                                                      for c, a, b in r["transfer"]["per_target"]]),
        f"<h2>Path ranking at {e(MIC)} on B′ by connection, {lo:g}–{hi:g} Hz</h2>",
        table(["rank", "connection", "share", "RMS Pa", "share with the exact forces"],
              [[str(k), n, f"{s:.1%}", f"{v:.3e}", f"{x:.1%}"] for k, (n, s, v, x) in enumerate(r["ranking"], 1)]),
        "".join(f"<p><img src='{e(f)}' style='max-width:900px' alt='{e(f)}'></p>" for f in r["files"]),
        "</body></html>",
    ]
    _write_text(out / "report.html", "\n".join(page) + "\n")


def print_table(r: dict) -> None:
    """The demo's tables on stdout: the figures, the bands, the ranking, the times."""
    print(f"fbsfast {r['fbsfast']} demo --tpa — road-noise dataset {r['size']}: {_head(r)}\n")
    print_rows(["quantity", "value"], figure_rows(r), rule=True)
    print()
    print_rows(BAND_HEAD, band_rows(r), rule=True)
    top = ", ".join(f"{n} {s:.0%} (exact {x:.0%})" for n, s, _, x in r["ranking"][:3])
    lo, hi = r["ranking_band"]
    print(f"\npath ranking at {MIC} on B′, {lo:g}–{hi:g} Hz: {top}")
    print(f"time of each step: {_step_times(r)}")
    print(f"\ncheck: {r['check']['tolerance']}")
