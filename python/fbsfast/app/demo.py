"""``fbsfast demo``: couple a generated road-noise vehicle and check it.

Generates the road-noise dataset (:func:`fbsfast.datasets.road_noise`),
couples the suspension (A) to the trim body (B) through the bushings and
mounts with :class:`fbsfast.Assembly`, compares the coupled FRFs with the
exact FRFs of the assembled model, and writes what an NVH engineer looks at:
coupled vs exact FRFs with their error in dB (Figs. 7.3–7.8), the singular
values of the interface matrix over frequency, the path contribution ranking
to the cabin microphone, a 3-D view of the vehicle — PNG files, an HTML 3-D
view and a Markdown / HTML report in the output folder.

With ``noise > 0`` the demo tells Chapter 4's story: the noisy FRFs are
coupled as measured, then after symmetrisation of the interface blocks
(eqs. 4.30–4.33), then — the default chain, the step the verdict judges —
with the interface matrix's pseudo-inverse truncated at the noise level
(§4.2.1, eq. 4.25). PCA smoothing of the interface blocks (eqs. 4.26–4.29,
the rank per band set by the noise level) is shown beside it, with and
without the truncation, but is not in the default chain: on this vehicle's
dense, nearly full-rank blocks the components it drops hold the bushings'
flexibility as much as noise, and it makes the answer worse than the raw
coupling (§4.2.2.3). Every step is compared with the
exact answer and with the **noise floor**: the coupling of the noisy FRFs
with their interface blocks replaced by the exact (noiseless) ones — what a
perfect conditioning of the interface could reach, since the noise on the
other entries (the direct term and the ``x``, ``y`` rows and columns of
eq. 4.12) is beyond any interface conditioning.

The error measure is the **level error** (:func:`level_error_db`): the
error relative to the exact FRF's RMS level over the third octave around
each line, in dB, ``20 log10(1 + |H − H_exact| / L_⅓oct)`` — the dB
deviation that error causes on a line at the local level, so that an
antiresonance (a tiny exact value) does not make a small error look huge.

The check is stated: :data:`NOISELESS_RTOL` on the relative error without
noise, ``tolerance_db`` (default :data:`TOLERANCE_DB`) on the worst level
error of every compared FRF on every line after the thesis' conditioning
with noise; the result says why when it does not hold.
"""
from __future__ import annotations

import html
import time
from pathlib import Path
from typing import Any

import numpy as np

from .. import plots, uncertainty
from .._core import __version__
from ..coupling.conditioning import line_bands, smooth, symmetrise
from ..data.frf import FRF
from ..datasets import road_noise
from ..io import atomic_path
from . import view3d

PAIRS = [("B/mic:reri:S", "A/ti_l:INP:+Z"), ("A/FRLI1:+X", "A/ti_l:INP:+RX")]
PATH_OUTPUT = "B/mic:reri:S"
PATH_INPUT = "A/ti_l:INP:+Z"
#: the output folder of ``fbsfast demo`` (the TPA demo has its own, :data:`fbsfast.app.demo_tpa.DEFAULT_OUT`)
DEFAULT_OUT = "fbsfast-demo"


def db(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20 * np.log10(np.abs(x))


def _write_text(path: Path, text: str) -> None:

    with atomic_path(path, overwrite=True) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")


#: the check without noise: the coupling reproduces the exact assembly to rounding
NOISELESS_RTOL = 1e-8
#: the check with noise: the worst level error (:func:`level_error_db`) of every
#: compared FRF on every line after conditioning (3 dB: an error of 41 % of the
#: local level, a road-noise target's resolution)
TOLERANCE_DB = 3.0
#: lines per conditioning band (symmetrisation and smoothing)
BAND_LINES = 64
#: the relative FRF error of the confidence bands of a noiseless demo (a
#: noisy one uses its own noise level: the generator's error model)
BAND_ERROR = 0.01
#: connections drawn with their spread in the path-contribution bands
BAND_PATHS = 5


def _name(o: str, i: str) -> str:
    return f"frf_{o.split('/')[1].replace(':', '_')}__{i.split('/')[1].replace(':', '_')}.png".replace("+", "")


def _bands(asm: Any, outs: list[str], ins: list[str], level: float) -> tuple[Any, Any] | None:
    """First-order ±2σ bands of the coupled FRFs and of the path contributions for a relative
    error ``level`` of every substructure's FRF (:mod:`fbsfast.uncertainty`); None (with a note)
    where a line's interface matrix is singular: there is no first-order band."""

    unc = {n: uncertainty.FRFUncertainty.relative(asm.substructure(n), level) for n in asm.substructures}
    try:
        lin = uncertainty.propagate(asm, outs, ins, unc)
        spread = uncertainty.propagate_contributions(asm, PATH_OUTPUT, [PATH_INPUT],
                                                     np.ones((asm.freq.size, 1)), unc)
    except (ValueError, np.linalg.LinAlgError) as exc:
        print(f"fbsfast demo: no confidence bands ({exc})")
        return None
    return lin, spread


def _plots(out: Path, ds: Any, Yc: Any, diag: Any, pc: Any, rtol: float | None, steps: dict | None,
           tolerance_db: float | None, floor: Any = None, bands: tuple[Any, Any] | None = None) -> list[str]:

    files = []
    f = ds.freq
    for o, i in PAIRS:
        if o not in Yc.outputs:
            continue
        a, b = Yc.outputs.index(o), Yc.inputs.index(i)
        curves = {"fbsfast coupling": Yc.data[:, a, b]}
        if steps:
            curves = {f"coupled: {k}": v.data[:, a, b] for k, v in steps.items()}
        # the ±2σ band of the raw coupling (the first curve)
        std = None if bands is None else {next(iter(curves)): bands[0].std[:, a, b]}
        name = _name(o, i)
        plots.frf_figure(f, curves, quantity=Yc.quantity, output=o, input=i, reference=ds.exact.data[:, a, b],
                         reference_label="exact assembly", path=out / name, close=True, std=std)
        files.append(name)
    plots.singular_values_figure(f, diag.singular_values, rtol=rtol, unit_label=interface_unit(ds.assembly()),
                                 path=out / "interface_singular_values.png", close=True)
    files.append("interface_singular_values.png")
    plots.path_figure(pc.ranking, band=(float(f[0]), float(f[-1])), output=pc.output, input=PATH_INPUT,
                      quantity=Yc.quantity, path=out / "path_contributions.png", close=True)
    files.append("path_contributions.png")
    if bands is not None:
        sp = bands[1]
        c = sp.contributions
        top = [nm for nm, _, _ in c.ranking[:BAND_PATHS]]
        curves = {"total": c.total, **{nm: c.by_connection[:, c.connection_names.index(nm)] for nm in top}}
        stds = {"total": sp.total_std,
                **{nm: sp.by_connection_std[:, c.connection_names.index(nm)] for nm in top}}
        plots.contributions_figure(f, curves, std=stds, quantity=Yc.quantity, output=pc.output,
                                   title=f"path contributions to {pc.output} with ±2σ spread",
                                   path=out / "path_contributions_bands.png", close=True)
        files.append("path_contributions_bands.png")
    if steps:
        errors = {k: np.max(level_error_db(v.data, ds.exact.data, f), axis=(1, 2))
                  for k, v in {**steps, **({FLOOR_STEP: floor} if floor is not None else {})}.items()}
        plots.conditioning_figure(f, errors, tolerance_db=tolerance_db, ratio=diag.ratio, rtol=rtol,
                                  path=out / "conditioning_errors.png", close=True)
        files.append("conditioning_errors.png")
    try:
        view3d.roadnoise_view(ds.geometry, out / "model_3d.html", outputs=list(Yc.outputs), inputs=list(Yc.inputs),
                              ranking=pc.ranking, title=f"road-noise vehicle {ds.size}: channels, impacts, "
                              f"connections by path contribution to {pc.output}")
        files.append("model_3d.html")
    except ImportError as e:  # plotly is the optional extra plot3d
        print(f"fbsfast demo: no 3-D view ({e})")
    return files


def interface_unit(asm: Any) -> str:
    """The unit of the interface matrix ``Cc = Bu Y Bfᵀ + Γ`` (receptances between the interface DoFs):
    one unit (``m/N``) where every pair is translational, else the units it mixes, named — a singular
    value of a matrix of mixed units (m/N, rad/N, m/(N·m), rad/(N·m)) has no single unit."""
    labels = [x for c in asm.connections for x in c.a_dofs]
    units = sorted({plots.unit("receptance", o, i) for o in labels for i in labels})
    return units[0] if len(units) == 1 else "mixed units: " + ", ".join(units)


def _err_db(Y: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """``|20 log10|Y| − 20 log10|exact||`` per line and FRF."""
    return np.abs(db(Y) - db(exact))


def third_octave_level(exact: np.ndarray, freq: np.ndarray) -> np.ndarray:
    """The RMS of ``|exact|`` over the third octave ``[f·2^(−1/6), f·2^(1/6)]``
    around every line, per FRF (same shape as ``exact``)."""
    f = np.asarray(freq, dtype=float)
    lo = np.searchsorted(f, f * 2 ** (-1 / 6), side="left")
    hi = np.searchsorted(f, f * 2 ** (1 / 6), side="right")
    a = np.abs(exact) ** 2
    # each window summed on its own (np.add.reduceat over the (lo, hi) pairs), not as a
    # difference of cumulative sums: the levels span many decades (1/ω² at the lowest lines)
    a = np.concatenate([a, np.zeros((1,) + a.shape[1:])])       # hi may be the line count
    idx = np.empty(2 * lo.size, dtype=np.intp)
    idx[0::2], idx[1::2] = lo, hi
    sums = np.add.reduceat(a, idx, axis=0)[0::2]
    return np.sqrt(sums / (hi - lo).reshape((-1,) + (1,) * (a.ndim - 1)))


def level_error_db(Y: np.ndarray, exact: np.ndarray, freq: np.ndarray) -> np.ndarray:
    """The level error ``20 log10(1 + |Y − exact| / L)`` per line and FRF, with
    ``L`` the exact FRF's third-octave RMS level (:func:`third_octave_level`):
    0 dB for no error, 3 dB for an error of 41 % of the local level, 6 dB for
    one as large as the level; an antiresonance does not inflate it."""
    return 20 * np.log10(1 + np.abs(Y - exact) / third_octave_level(exact, freq))


def error_summary(Y: np.ndarray, exact: np.ndarray, freq: np.ndarray,
                  tolerance_db: float = TOLERANCE_DB) -> dict[str, float]:
    """The errors of coupled FRFs ``Y`` against the exact ones, over every
    line and compared FRF: max, median and 95th percentile of the level
    error (:func:`level_error_db`), the fraction of lines whose every FRF is
    within ``tolerance_db``, and the largest per-line relative (Frobenius)
    error."""
    e = level_error_db(Y, exact, freq)
    rel = np.linalg.norm(Y - exact, axis=(1, 2)) / np.linalg.norm(exact, axis=(1, 2))
    worst = e.max(axis=(1, 2))
    return {"max_db": float(e.max()), "median_db": float(np.median(e)), "p95_db": float(np.percentile(e, 95)),
            "within": float(np.mean(worst <= tolerance_db)), "worst_freq": float(freq[int(np.argmax(worst))]),
            "max_rel": float(rel.max())}


def _interface_blocks(ds: Any, sub: str) -> tuple[list[int], list[int]]:
    side = 1 if sub == "A" else 3
    labels = [d for c in ds.connections for d in c[side]]
    frf = ds.A if sub == "A" else ds.B
    return [frf.outputs.index(x) for x in labels], [frf.inputs.index(x) for x in labels]


def noise_rank(block: np.ndarray, noise: float) -> int:
    """The PCA components of a band's FRF block ``(lines, rows, cols)`` above
    the noise: the observation matrix ``[… {H_j(ω_k)} …]`` (eq. 4.26, rows ×
    lines·cols) perturbed entry by entry by a relative ``ε`` has a noise
    matrix of spectral norm at most about ``ε (max row norm + max column
    norm)``; the singular values above it are kept (at least one)."""
    M = np.transpose(block, (1, 0, 2)).reshape(block.shape[1], -1)
    s = np.linalg.svd(M, compute_uv=False)
    a2 = np.abs(M) ** 2
    thr = noise * (np.sqrt(a2.sum(axis=1)).max() + np.sqrt(a2.sum(axis=0)).max())
    return max(1, int(np.count_nonzero(s > thr)))


def conditioned(ds: Any, *, smooth_noise: float | None, bands: int) -> tuple[Any, Any, dict]:
    """A and B with their interface blocks (the square blocks the interface
    matrix is built from) symmetrised (PCA per band, eqs. 4.30–4.33) and,
    with ``smooth_noise`` (the relative noise ``ε``), PCA-smoothed
    (eqs. 4.26–4.29): per band, the components above the noise
    (:func:`noise_rank`) kept. Returns (A, B, info)."""

    out, info = [], {}
    for sub, frf in (("A", ds.A), ("B", ds.B)):
        oi, ii = _interface_blocks(ds, sub)
        d = frf.data.copy()
        ix = np.ix_(np.arange(d.shape[0]), oi, ii)
        block, energy = symmetrise(d[ix], bands=bands, return_energy=True)
        info[f"{sub} discarded reciprocity energy (median)"] = float(np.median(energy))
        if smooth_noise is not None:
            kept = []
            for a, b in line_bands(bands, d.shape[0]):
                k = noise_rank(block[a:b], smooth_noise)
                block[a:b] = smooth(block[a:b], k).H
                kept.append(k)
            info[f"{sub} PCA components kept per band (min, median, max of)"] = (
                int(min(kept)), int(np.median(kept)), int(max(kept)), len(oi))
        d[ix] = block
        out.append(FRF.from_validated(frf.freq, d, frf.outputs, frf.inputs, frf.quantity))
    return out[0], out[1], info


def with_exact_interface(ds: Any, ds0: Any) -> tuple[Any, Any]:
    """The noisy A and B of ``ds`` with their interface blocks taken from the
    noiseless ``ds0`` (the same model): the noise floor's substructures."""

    out = []
    for sub, frf, frf0 in (("A", ds.A, ds0.A), ("B", ds.B, ds0.B)):
        oi, ii = _interface_blocks(ds, sub)
        d = frf.data.copy()
        ix = np.ix_(np.arange(d.shape[0]), oi, ii)
        d[ix] = frf0.data[ix]
        out.append(FRF.from_validated(frf.freq, d, frf.outputs, frf.inputs, frf.quantity))
    return out[0], out[1]


def truncation_rtol(noise: float, n_constraints: int) -> float:
    """The truncation of the interface matrix at the noise level: with the
    entries of an ``m × m`` interface matrix perturbed by a relative ``ε``,
    the perturbation's spectral norm is about ``ε ‖Cc‖_F / √m ≈ ε σ₁ / √m``
    (the entries of similar size), so singular values below ``ε σ₁ / √m``
    are noise: ``rtol = ε / √m``."""
    return float(noise) / np.sqrt(n_constraints)


def run(size: str = "S", out: Any = DEFAULT_OUT, seed: int = 0, noise: float = 0.0, plots: bool = True,
        progress: bool = True, tolerance_db: float = TOLERANCE_DB) -> dict:
    """Run the demo; returns the figures (errors, times, the conditioning
    steps with noise, the verdict) and writes the report.

    The verdict ``result["check"]``: ``{"ok", "tolerance", "text", …}``;
    without noise ``ok`` is the largest per-line relative error below
    :data:`NOISELESS_RTOL`, with noise the worst dB error of the final
    (conditioned and truncated) coupling at most ``tolerance_db``.
    ``result["coupled"]`` holds each step's coupled FRF.
    """

    if not (np.isfinite(tolerance_db) and tolerance_db > 0):
        raise ValueError(f"tolerance_db must be > 0, got {tolerance_db!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = ["generate dataset", "couple", "conditioning", "diagnostics", "path contributions", "plots and report"]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(names), desc="fbsfast demo", unit="step", leave=False)

    def step(name: str) -> None:
        if bar is not None:
            bar.set_postfix_str(name)
            bar.update(1)

    t0 = time.perf_counter()
    ds = road_noise(size, seed=seed, noise=noise)
    t_gen = time.perf_counter() - t0
    step(names[0])
    asm = ds.assembly()
    t1 = time.perf_counter()
    Yc = asm.couple(ds.compared_outputs, ds.compared_inputs)
    t_couple = time.perf_counter() - t1
    step(names[1])
    outs, ins = ds.compared_outputs, ds.compared_inputs
    coupled = {"raw": Yc}
    rtol = None
    cond_info: dict[str, Any] = {}
    final_asm = asm
    floor = None
    if noise > 0:
        bands = max(1, ds.freq.size // BAND_LINES)
        # the noise floor: the same noisy FRFs with exact interface blocks (the same model without noise)
        ds0 = road_noise(size, seed=seed, noise=0.0)
        floor = ds.assembly(*with_exact_interface(ds, ds0)).couple(outs, ins)
        rtol = truncation_rtol(noise, asm.n_pairs)
        As, Bs, _ = conditioned(ds, smooth_noise=None, bands=bands)
        symmetrised = ds.assembly(As, Bs)
        coupled["symmetrised"] = symmetrised.couple(outs, ins)
        # the default chain: symmetrisation and the truncation at the noise level. PCA smoothing is shown
        # beside it, not applied: on this vehicle it drops signal (the bushings' flexibility, below the
        # noise of the rigid-body part at the lowest lines) and makes the answer worse than the raw coupling
        coupled[f"{DEFAULT_CHAIN} rtol={rtol:.2g}"] = symmetrised.couple(outs, ins, rtol=rtol)
        Am, Bm, cond_info = conditioned(ds, smooth_noise=noise, bands=bands)
        smoothed = ds.assembly(Am, Bm)
        coupled[SMOOTHED_STEP] = smoothed.couple(outs, ins)
        coupled[f"{SMOOTHED_STEP} + truncation rtol={rtol:.2g}"] = smoothed.couple(outs, ins, rtol=rtol)
        cond_info["bands"] = f"{bands} bands of {BAND_LINES} lines"
        final_asm = symmetrised
    step(names[2])
    diag = final_asm.diagnostics()
    advice = diag.advice(threshold=rtol, rtol=rtol) if rtol is not None else None
    step(names[3])
    pc = asm.path_contributions(PATH_OUTPUT, [PATH_INPUT], np.ones((ds.freq.size, 1)))
    band_level = noise if noise > 0 else BAND_ERROR
    bands = _bands(asm, list(outs), list(ins), band_level) if plots else None
    step(names[4])
    err_db = _err_db(Yc.data, ds.exact.data)
    rows = []
    for a, o in enumerate(Yc.outputs):
        for b, i in enumerate(Yc.inputs):
            e = err_db[:, a, b]
            rows.append((o, i, float(e.max()), float(np.median(e))))
    steps = [{"step": k, **error_summary(v.data, ds.exact.data, ds.freq, tolerance_db)} for k, v in coupled.items()]
    floor_summary = None
    if floor is not None:
        floor_summary = {"step": FLOOR_STEP, **error_summary(floor.data, ds.exact.data, ds.freq, tolerance_db)}
    check = _check(ds, coupled, steps, floor_summary, diag, advice, noise, rtol, tolerance_db)
    files = _plots(out, ds, Yc, diag, pc, rtol, coupled if noise > 0 else None,
                   tolerance_db if noise > 0 else None, floor, bands) if plots else []
    n = ds.freq.size
    result = {
        "size": size, "lines": n, "body_channels": len(ds.body_channels), "interface_dofs": ds.interface_dofs,
        "noise": noise, "generate_s": t_gen, "couple_s": t_couple, "lines_per_s": n / t_couple,
        "max_rel_err": steps[0]["max_rel"], "rows": rows, "ranking": pc.ranking, "timings": ds.timings,
        "files": files, "fbsfast": __version__, "steps": steps, "check": check, "rtol": rtol,
        "conditioning": cond_info, "coupled": coupled, "seed": seed, "floor": floor_summary,
        "floor_coupled": floor, "tolerance_db": tolerance_db,
        "band": (float(ds.freq[0]), float(ds.freq[-1])),
        "band_level": band_level if bands is not None else None,
    }
    _report(out, result)
    step(names[5])
    if bar is not None:
        bar.close()
    return result


#: the noise floor's row in the table
FLOOR_STEP = "noise floor (interface blocks exact)"
#: the default conditioning chain with noise, the step the verdict judges (its row adds the rtol)
DEFAULT_CHAIN = "symmetrised + truncation"
#: PCA smoothing after the symmetrisation: a row for comparison, not in the default chain
SMOOTHED_STEP = "symmetrised + PCA smoothing (not default)"


def final_step(steps: list[dict]) -> dict:
    """The step the verdict judges: the default chain (symmetrised and
    truncated at the noise level; no PCA smoothing)."""
    return next(st for st in steps if st["step"].startswith(DEFAULT_CHAIN + " rtol="))


def _check(ds: Any, coupled: dict, steps: list[dict], floor: dict | None, diag: Any, advice: Any, noise: float,
           rtol: float | None, tolerance_db: float) -> dict[str, Any]:
    """The verdict, with the reason and the remedy when it fails."""
    if noise == 0:
        worst = steps[0]["max_rel"]
        ok = worst < NOISELESS_RTOL
        tol = f"largest per-line relative error against the exact assembly < {NOISELESS_RTOL:g} (no noise)"
        text = (f"the coupling reproduces the exact assembly: {worst:.1e} < {NOISELESS_RTOL:g}" if ok else
                f"the coupling does not reproduce the exact assembly: {worst:.1e} >= {NOISELESS_RTOL:g}")
        return {"ok": ok, "tolerance": tol, "text": text}
    final = final_step(steps)
    raw = steps[0]
    tol = (f"worst level error (error / exact third-octave level, in dB) of every compared FRF on every line "
           f"after conditioning <= {tolerance_db:g} dB (noise {noise:g} relative)")
    Y = coupled[final["step"]]
    e = level_error_db(Y.data, ds.exact.data, ds.freq)
    k, a, b = np.unravel_index(int(np.argmax(e)), e.shape)
    if final["max_db"] <= tolerance_db:
        return {"ok": True, "tolerance": tol, "within": final["within"],
                "text": f"after conditioning the worst level error is {final['max_db']:.2f} dB <= {tolerance_db:g} dB"}
    ratio = diag.ratio
    n_flag = len(advice) if advice is not None else 0
    n_trunc = int(np.count_nonzero(advice.kept < advice.size)) if advice is not None else 0
    by = {st["step"]: st for st in steps}
    sym = by["symmetrised"]
    smo = by[SMOOTHED_STEP]
    smo_trunc = next(st for st in steps if st["step"].startswith(SMOOTHED_STEP + " + truncation"))
    lines = [
        f"the worst level error after conditioning ({DEFAULT_CHAIN}) is {final['max_db']:.1f} dB > "
        f"{tolerance_db:g} dB ({Y.outputs[a]} / {Y.inputs[b]} at {ds.freq[k]:.2f} Hz; raw {raw['max_db']:.1f} dB); "
        f"{final['within']:.1%} of the lines are within the tolerance (raw {raw['within']:.1%}), the 95th "
        f"percentile is {final['p95_db']:.2f} dB (raw {raw['p95_db']:.2f} dB).",
        f"Why: the noise floor — the noisy FRFs coupled with exact interface blocks, the best any conditioning "
        f"of the interface can do — already reaches {floor['max_db']:.1f} dB (at {floor['worst_freq']:.2f} Hz) with "
        f"{floor['within']:.1%} of the lines within the tolerance (a reference, not a bound on single lines): "
        f"the relative noise {noise:g} on the direct "
        f"term and on the x, y rows and columns of eq. 4.12 stays in the result. "
        f"At the lowest lines the coupled response is the small difference of the free-free substructures' "
        f"large rigid-body terms, so {noise:g} of those terms exceeds the result itself; "
        f"at the lowest line σmin/σmax of the "
        f"interface matrix Cc = Bu Y Bf^T + Γ is {ratio[0]:.1e} (median {np.median(ratio):.1e} over the band), its "
        f"small singular values are the bushings' flexibility Γ, physics below the noise of the rigid-body part.",
        f"Step by step: symmetrisation (eqs. 4.30–4.33): 95th percentile "
        f"{raw['p95_db']:.2f} → {sym['p95_db']:.2f} dB, {raw['within']:.1%} → {sym['within']:.1%} of the lines; "
        f"the truncation at rtol = {rtol:.2g} (the noise level over √m; {n_flag} lines flagged, singular values "
        f"dropped on {n_trunc}) then gives {final['p95_db']:.2f} dB, worst {final['max_db']:.1f} dB. "
        f"PCA smoothing (eqs. 4.26–4.29, the rank per band above the noise) is not in the default chain: it "
        f"gives {smo['p95_db']:.2f} dB, worst {smo['max_db']:.1f} dB ({smo_trunc['p95_db']:.2f} dB, worst "
        f"{smo_trunc['max_db']:.1f} dB with the truncation) — within a band of {BAND_LINES} lines the interface "
        f"blocks are of (nearly) full rank, the body's dense modes and the residuals of the others, and the "
        f"components under the noise hold the bushings' flexibility, so a component dropped is signal as much as "
        f"noise (the thesis, §4.2.2.3: smoothing helps little without explicit modal behaviour).",
        "What to do: lower the noise on the FRFs (more averages, better coherence), above all at the lowest "
        "lines and on the transfer FRFs to the outputs (no conditioning of the interface removes it there); "
        "measure the interface FRFs reciprocally so the symmetrisation has something to average; smooth only "
        "where the band's blocks are of low rank; judge the lines below the noise floor with their error bars "
        "(see conditioning_errors.png and interface_singular_values.png).",
    ]
    return {"ok": False, "tolerance": tol, "within": final["within"], "text": "\n".join(lines),
            "worst_line": int(k), "worst_freq": float(ds.freq[k])}


def step_rows(r: dict) -> list[list[str]]:
    """The conditioning table: one row per step (its errors against the exact
    answer), the noise floor last."""
    rows = r["steps"] + ([r["floor"]] if r.get("floor") else [])
    return [[st["step"], f"{st['max_db']:.2f}", f"{st['p95_db']:.3f}", f"{st['median_db']:.3f}",
             f"{st['within']:.1%}", f"{st['max_rel']:.2e}"] for st in rows]


STEP_HEAD = ["step", "max level error dB", "95th pct dB", "median dB", "lines within tol.", "max rel. error"]


def _report(out: Path, r: dict) -> None:
    band = f"{r['band'][0]:g}–{r['band'][1]:g} Hz"
    md = [
        f"# fbsfast demo — road-noise dataset {r['size']}",
        "",
        f"{r['lines']} lines ({band}), {r['body_channels']} body channels, {r['interface_dofs']} interface DoFs, "
        f"noise {r['noise']:g}, seed {r['seed']}; fbsfast {r['fbsfast']}.",
        "",
        f"- dataset generated in {r['generate_s']:.2f} s ("
        + ", ".join(f"{k} {v:.2f} s" for k, v in r["timings"].items() if k != "total") + ")",
        f"- coupled in {r['couple_s'] * 1e3:.1f} ms: {r['lines_per_s']:,.0f} lines/s",
        f"- largest per-line relative error against the exact assembly: {r['max_rel_err']:.2e}",
        f"- check: {r['check']['tolerance']}: {'OK' if r['check']['ok'] else 'NOT MET'}",
        "",
    ]
    if r["noise"] > 0:
        md += ["## Conditioning steps against the exact answer", "",
               "| " + " | ".join(STEP_HEAD) + " |", "|---|" + "---:|" * (len(STEP_HEAD) - 1)]
        md += ["| " + " | ".join(row) + " |" for row in step_rows(r)]
        md += ["", f"Level error: |H − H_exact| relative to the exact FRF's third-octave RMS level, in dB "
               f"(20 log10(1 + error/level)); lines within tol.: the lines where every compared FRF is within "
               f"{r['tolerance_db']:g} dB. The noise floor couples the noisy FRFs with exact interface blocks.", ""]
        md += [f"- {k}: {v}" for k, v in r["conditioning"].items()] + [""]
        md += [("**OK**: " if r["check"]["ok"] else "**Tolerance not met**: ")
               + r["check"]["text"].replace("\n", "\n\n"), ""]
    md += ["## Raw coupling against the exact assembly", "",
           "| output | input | max dB error | median dB error |", "|---|---|---:|---:|"]
    md += [f"| {o} | {i} | {mx:.2e} | {med:.2e} |" for o, i, mx, med in r["rows"]]
    md += ["", f"## Path contributions to {PATH_OUTPUT} (unit force at {PATH_INPUT}), band {band}", "",
           "| rank | connection | RMS | share |", "|---:|---|---:|---:|"]
    md += [f"| {k} | {nm} | {rms:.3e} | {share:.1%} |" for k, (nm, rms, share) in enumerate(r["ranking"][:10], 1)]
    if r.get("band_level") is not None:
        md += ["", f"Confidence bands: ±2σ (first order, `fbsfast.uncertainty`) of the raw coupling and of the path "
               f"contributions for a {r['band_level']:.1%} relative random error of every FRF"
               + (" (the generator's noise model)." if r["noise"] > 0 else " (assumed: the data are noiseless).")]
    md += [""] + [f"![{f}]({f})" if f.endswith(".png") else f"[3-D view of the model]({f})" for f in r["files"]]
    _write_text(out / "report.md", "\n".join(md) + "\n")
    e = html.escape
    table = html_table

    items = "".join(f"<li>{e(x[2:])}</li>" for x in md[:12] if x.startswith("- "))
    page = [
        "<!doctype html><html><head><meta charset='utf-8'><title>fbsfast demo</title></head><body>",
        f"<h1>{e(md[0][2:])}</h1><p>{e(md[2])}</p><ul>{items}</ul>",
    ]
    if r["noise"] > 0:
        page += ["<h2>Conditioning steps against the exact answer</h2>", table(STEP_HEAD, step_rows(r)),
                 "".join(f"<p>{e(x)}</p>" for x in r["check"]["text"].split("\n"))]
    page += [
        "<h2>Raw coupling against the exact assembly</h2>",
        table(["output", "input", "max dB error", "median dB error"],
              [[o, i, f"{mx:.2e}", f"{med:.2e}"] for o, i, mx, med in r["rows"]]),
        f"<h2>Path contributions to {e(PATH_OUTPUT)} (unit force at {e(PATH_INPUT)}), band {e(band)}</h2>",
        table(["rank", "connection", "RMS", "share"],
              [[str(k), nm, f"{rms:.3e}", f"{share:.1%}"] for k, (nm, rms, share) in enumerate(r["ranking"][:10], 1)]),
        "".join(f"<p><img src='{e(f)}' style='max-width:900px' alt='{e(f)}'></p>" if f.endswith(".png") else
                f"<p><a href='{e(f)}'>3-D view of the model</a></p>" for f in r["files"]),
        "</body></html>",
    ]
    _write_text(out / "report.html", "\n".join(page) + "\n")


def print_table(r: dict) -> None:
    print(f"fbsfast {r['fbsfast']} demo — road-noise dataset {r['size']}: {r['lines']} lines, "
          f"{r['body_channels']} body channels, {r['interface_dofs']} interface DoFs\n")
    head = f"{'output':<22} {'input':<18} {'max dB err':>11} {'median dB err':>14}"
    print(head)
    print("-" * len(head))
    for o, i, mx, med in r["rows"]:
        print(f"{o:<22} {i:<18} {mx:>11.2e} {med:>14.2e}")
    print(f"\ngenerated in {r['generate_s']:.2f} s, coupled in {r['couple_s'] * 1e3:.1f} ms "
          f"({r['lines_per_s']:,.0f} lines/s); top path: {r['ranking'][0][0]} ({r['ranking'][0][2]:.0%})")
    print(f"largest per-line relative error against the exact assembly: {r['max_rel_err']:.1e}")
    if r["noise"] > 0:
        print(f"\nnoise {r['noise']:g}: each conditioning step against the exact answer")
        print_rows(STEP_HEAD, step_rows(r))
    print(f"\ncheck: {r['check']['tolerance']}")


def html_table(head: list[str], rows: list[list[str]]) -> str:
    """An HTML table of text cells (escaped), the reports' one table style."""
    e = html.escape
    th = "".join(f"<th>{e(h)}</th>" for h in head)
    tr = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table border='1' cellpadding='4' style='border-collapse:collapse'><tr>{th}</tr>{tr}</table>"


def print_rows(head: list[str], rows: list[list[str]], rule: bool = False) -> None:
    """A text table: the first column left-aligned, the others right-aligned;
    ``rule``: a line of dashes under the head."""
    widths = [max(len(h), *(len(row[c]) for row in rows)) for c, h in enumerate(head)]
    line = "  ".join(h.ljust(w) if c == 0 else h.rjust(w) for c, (h, w) in enumerate(zip(head, widths)))
    print(line)
    if rule:
        print("-" * len(line))
    for row in rows:
        print("  ".join(x.ljust(w) if c == 0 else x.rjust(w) for c, (x, w) in enumerate(zip(row, widths))))


def verdict(r: dict) -> str:
    """``"OK: …"`` when the stated tolerance holds, else what failed, why
    and what to do (never the word OK)."""
    c = r["check"]
    if c["ok"]:
        return f"OK: {c['text']}"
    if r["noise"] == 0:
        return f"FAILED: {c['text']}"
    return "TOLERANCE NOT MET: " + c["text"]
