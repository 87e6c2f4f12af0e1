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
(eqs. 4.30–4.33), PCA smoothing (eqs. 4.26–4.29) and a truncation of the
interface matrix's pseudo-inverse at the noise level (§4.1), and the error
of every step against the exact answer is tabulated. The check is stated:
:data:`NOISELESS_RTOL` on the relative error without noise,
``tolerance_db`` (default :data:`TOLERANCE_DB`) on the worst dB error of
the final step with noise; the result says why when it does not hold.
"""
from __future__ import annotations

import html
import time
from pathlib import Path
from typing import Any

import numpy as np

PAIRS = [("B/mic:reri:S", "A/ti_l:INP:+Z"), ("A/FRLI1:+X", "A/ti_l:INP:+RX")]
PATH_OUTPUT = "B/mic:reri:S"
PATH_INPUT = "A/ti_l:INP:+Z"


def db(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20 * np.log10(np.abs(x))


def _write_text(path: Path, text: str) -> None:
    from .io import atomic_path

    with atomic_path(path, overwrite=True) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")


#: the check without noise: the coupling reproduces the exact assembly to rounding
NOISELESS_RTOL = 1e-8
#: the check with noise: the worst dB error of every compared FRF on every line
#: after conditioning (3 dB: a factor √2 in magnitude, a road-noise target's resolution)
TOLERANCE_DB = 3.0
#: lines per conditioning band (symmetrisation and smoothing)
BAND_LINES = 64


def _name(o: str, i: str) -> str:
    return f"frf_{o.split('/')[1].replace(':', '_')}__{i.split('/')[1].replace(':', '_')}.png".replace("+", "")


def _plots(out: Path, ds: Any, Yc: Any, diag: Any, pc: Any, rtol: float | None, steps: dict | None,
           tolerance_db: float | None) -> list[str]:
    from . import plots, view3d

    files = []
    f = ds.freq
    for o, i in PAIRS:
        if o not in Yc.outputs:
            continue
        a, b = Yc.outputs.index(o), Yc.inputs.index(i)
        curves = {"fbsfast coupling": Yc.data[:, a, b]}
        if steps:
            curves = {f"coupled: {k}": v.data[:, a, b] for k, v in steps.items()}
        name = _name(o, i)
        plots.frf_figure(f, curves, quantity=Yc.quantity, output=o, input=i, reference=ds.exact.data[:, a, b],
                         reference_label="exact assembly", path=out / name, close=True)
        files.append(name)
    plots.singular_values_figure(f, diag.singular_values, rtol=rtol, path=out / "interface_singular_values.png",
                                 close=True)
    files.append("interface_singular_values.png")
    plots.path_figure(pc.ranking, band=(float(f[0]), float(f[-1])), output=pc.output, input=PATH_INPUT,
                      quantity=Yc.quantity, path=out / "path_contributions.png", close=True)
    files.append("path_contributions.png")
    if steps:
        errors = {k: np.max(_err_db(v.data, ds.exact.data), axis=(1, 2)) for k, v in steps.items()}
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


def _err_db(Y: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """``|20 log10|Y| − 20 log10|exact||`` per line and FRF."""
    return np.abs(db(Y) - db(exact))


def error_summary(Y: np.ndarray, exact: np.ndarray) -> dict[str, float]:
    """The errors of coupled FRFs ``Y`` against the exact ones, over every
    line and compared FRF: max, median and 95th percentile of the dB error,
    and the largest per-line relative (Frobenius) error."""
    e = _err_db(Y, exact)
    rel = np.linalg.norm(Y - exact, axis=(1, 2)) / np.linalg.norm(exact, axis=(1, 2))
    return {"max_db": float(e.max()), "median_db": float(np.median(e)), "p95_db": float(np.percentile(e, 95)),
            "max_rel": float(rel.max())}


def _interface_blocks(ds: Any, sub: str) -> tuple[list[int], list[int]]:
    side = 1 if sub == "A" else 3
    labels = [d for c in ds.connections for d in c[side]]
    frf = ds.A if sub == "A" else ds.B
    return [frf.outputs.index(x) for x in labels], [frf.inputs.index(x) for x in labels]


def conditioned(ds: Any, *, smooth_energy: float | None, bands: int) -> tuple[Any, Any, dict]:
    """A and B with their interface blocks (the square blocks the interface
    matrix is built from) symmetrised (PCA per band, eqs. 4.30–4.33) and,
    with ``smooth_energy``, PCA-smoothed (eqs. 4.26–4.29, the components
    reaching that energy fraction kept per band). Returns (A, B, info)."""
    from .conditioning import smooth, symmetrise
    from .frf import FRF

    out, info = [], {}
    for sub, frf in (("A", ds.A), ("B", ds.B)):
        oi, ii = _interface_blocks(ds, sub)
        d = frf.data.copy()
        ix = np.ix_(np.arange(d.shape[0]), oi, ii)
        block, energy = symmetrise(d[ix], bands=bands, return_energy=True)
        info[f"{sub} discarded reciprocity energy (median)"] = float(np.median(energy))
        if smooth_energy is not None:
            r = smooth(block, energy=smooth_energy, bands=bands)
            block = r.H
            info[f"{sub} components kept per band"] = (int(r.kept.min()), int(r.kept.max()), len(oi))
        d[ix] = block
        out.append(FRF.from_validated(frf.freq, d, frf.outputs, frf.inputs, frf.quantity))
    return out[0], out[1], info


def truncation_rtol(noise: float, n_constraints: int) -> float:
    """The truncation of the interface matrix at the noise level: with the
    entries of an ``m × m`` interface matrix perturbed by a relative ``ε``,
    the perturbation's spectral norm is about ``ε ‖Cc‖_F / √m ≈ ε σ₁ / √m``
    (the entries of similar size), so singular values below ``ε σ₁ / √m``
    are noise: ``rtol = ε / √m``."""
    return float(noise) / np.sqrt(n_constraints)


def run(size: str = "S", out: Any = "fbsfast-demo", seed: int = 0, noise: float = 0.0, plots: bool = True,
        progress: bool = True, tolerance_db: float = TOLERANCE_DB) -> dict:
    """Run the demo; returns the figures (errors, times, the conditioning
    steps with noise, the verdict) and writes the report.

    The verdict ``result["check"]``: ``{"ok", "tolerance", "text", …}``;
    without noise ``ok`` is the largest per-line relative error below
    :data:`NOISELESS_RTOL`, with noise the worst dB error of the final
    (conditioned and truncated) coupling at most ``tolerance_db``.
    ``result["coupled"]`` holds each step's coupled FRF.
    """
    import fbsfast
    from fbsfast.datasets import road_noise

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
    if noise > 0:
        bands = max(1, ds.freq.size // BAND_LINES)
        As, Bs, _ = conditioned(ds, smooth_energy=None, bands=bands)
        coupled["symmetrised"] = ds.assembly(As, Bs).couple(outs, ins)
        energy = 1.0 - 0.1 * noise**2  # relative noise ε carries about ε² of the energy: keep 1 − ε²/10
        Am, Bm, cond_info = conditioned(ds, smooth_energy=energy, bands=bands)
        smoothed = ds.assembly(Am, Bm)
        coupled["+ PCA smoothing"] = smoothed.couple(outs, ins)
        rtol = truncation_rtol(noise, asm.n_pairs)
        coupled[f"+ truncation rtol={rtol:.2g}"] = smoothed.couple(outs, ins, rtol=rtol)
        cond_info["smoothing energy kept"] = energy
        cond_info["bands"] = f"{bands} bands of {BAND_LINES} lines"
        final_asm = smoothed
    step(names[2])
    diag = final_asm.diagnostics()
    advice = diag.advice(threshold=rtol, rtol=rtol) if rtol is not None else None
    step(names[3])
    pc = asm.path_contributions(PATH_OUTPUT, [PATH_INPUT], np.ones((ds.freq.size, 1)))
    step(names[4])
    err_db = _err_db(Yc.data, ds.exact.data)
    rows = []
    for a, o in enumerate(Yc.outputs):
        for b, i in enumerate(Yc.inputs):
            e = err_db[:, a, b]
            rows.append((o, i, float(e.max()), float(np.median(e))))
    steps = [{"step": k, **error_summary(v.data, ds.exact.data)} for k, v in coupled.items()]
    check = _check(ds, coupled, steps, diag, advice, noise, rtol, tolerance_db)
    files = _plots(out, ds, Yc, diag, pc, rtol, coupled if noise > 0 else None,
                   tolerance_db if noise > 0 else None) if plots else []
    n = ds.freq.size
    result = {
        "size": size, "lines": n, "body_channels": len(ds.body_channels), "interface_dofs": ds.interface_dofs,
        "noise": noise, "generate_s": t_gen, "couple_s": t_couple, "lines_per_s": n / t_couple,
        "max_rel_err": steps[0]["max_rel"], "rows": rows, "ranking": pc.ranking, "timings": ds.timings,
        "files": files, "fbsfast": fbsfast.__version__, "steps": steps, "check": check, "rtol": rtol,
        "conditioning": cond_info, "coupled": coupled, "seed": seed,
        "band": (float(ds.freq[0]), float(ds.freq[-1])),
    }
    _report(out, result)
    step(names[5])
    if bar is not None:
        bar.close()
    return result


def _check(ds: Any, coupled: dict, steps: list[dict], diag: Any, advice: Any, noise: float, rtol: float | None,
           tolerance_db: float) -> dict[str, Any]:
    """The verdict, with the reason and the remedy when it fails."""
    if noise == 0:
        worst = steps[0]["max_rel"]
        ok = worst < NOISELESS_RTOL
        tol = f"largest per-line relative error against the exact assembly < {NOISELESS_RTOL:g} (no noise)"
        text = (f"the coupling reproduces the exact assembly: {worst:.1e} < {NOISELESS_RTOL:g}" if ok else
                f"the coupling does not reproduce the exact assembly: {worst:.1e} >= {NOISELESS_RTOL:g}")
        return {"ok": ok, "tolerance": tol, "text": text}
    final = steps[-1]
    tol = (f"worst dB error of every compared FRF on every line after conditioning <= {tolerance_db:g} dB "
           f"(noise {noise:g} relative)")
    name, Y = list(coupled.items())[-1]
    e = _err_db(Y.data, ds.exact.data)
    k, a, b = np.unravel_index(int(np.argmax(e)), e.shape)
    within = float(np.mean(np.max(e, axis=(1, 2)) <= tolerance_db))
    if final["max_db"] <= tolerance_db:
        return {"ok": True, "tolerance": tol, "within": within,
                "text": f"after conditioning the worst error is {final['max_db']:.2f} dB <= {tolerance_db:g} dB"}
    ratio = diag.ratio
    res = diag.resonances()
    near = res[np.argmin(np.abs(res - k))] if res.size else k
    n_flag = len(advice) if advice is not None else 0
    n_trunc = int(np.count_nonzero(advice.kept < advice.size)) if advice is not None else 0
    text = (
        f"the worst error after conditioning is {final['max_db']:.1f} dB > {tolerance_db:g} dB "
        f"({Y.outputs[a]} / {Y.inputs[b]} at {ds.freq[k]:.2f} Hz; raw {steps[0]['max_db']:.1f} dB); "
        f"{within:.0%} of the lines are within the tolerance, the median error is {final['median_db']:.2f} dB.\n"
        f"Why: the coupled FRFs invert the interface matrix Cc = Bu Y Bf^T + Γ (eq. 4.12), which is "
        f"ill-conditioned near the assembly's resonances: there σmin/σmax = {ratio[k]:.1e} "
        f"(median {np.median(ratio):.1e} over the band; nearest local minimum at {ds.freq[near]:.2f} Hz), "
        f"so a relative noise of {noise:g} in the substructure FRFs is amplified by up to "
        f"1/(σmin/σmax) ≈ {1 / max(ratio[k], 1e-300):.0e}. Symmetrisation and PCA smoothing remove the "
        f"non-reciprocal and the uncorrelated part of the noise, not the part inside the signal subspace; "
        f"the truncation at rtol = {rtol:.2g} (the noise level over √m) flagged {n_flag} lines and dropped "
        f"singular values on {n_trunc} of them.\n"
        "What to do: lower the noise where Cc is ill-conditioned (more averages, better coherence at the "
        "interface driving points), measure the interface FRFs reciprocally (both directions) so the "
        "symmetrisation has something to average, smooth in narrower bands around those resonances, "
        "truncate harder there (a larger rtol, or a rank), or judge those lines with their error bars "
        "(see conditioning_errors.png and interface_singular_values.png)."
    )
    return {"ok": False, "tolerance": tol, "within": within, "text": text, "worst_line": int(k),
            "worst_freq": float(ds.freq[k])}


def step_rows(r: dict) -> list[list[str]]:
    """The conditioning table: one row per step (its errors against the exact answer)."""
    return [[st["step"], f"{st['max_db']:.2f}", f"{st['median_db']:.3f}", f"{st['p95_db']:.3f}",
             f"{st['max_rel']:.2e}"] for st in r["steps"]]


STEP_HEAD = ["step", "max dB error", "median dB error", "95th pct dB error", "max rel. error"]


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
        md += [""] + [f"- {k}: {v}" for k, v in r["conditioning"].items()] + [""]
        md += [("**OK**: " if r["check"]["ok"] else "**Tolerance not met**: ")
               + r["check"]["text"].replace("\n", "\n\n"), ""]
    md += ["## Raw coupling against the exact assembly", "",
           "| output | input | max dB error | median dB error |", "|---|---|---:|---:|"]
    md += [f"| {o} | {i} | {mx:.2e} | {med:.2e} |" for o, i, mx, med in r["rows"]]
    md += ["", f"## Path contributions to {PATH_OUTPUT} (unit force at {PATH_INPUT}), band {band}", "",
           "| rank | connection | RMS | share |", "|---:|---|---:|---:|"]
    md += [f"| {k} | {nm} | {rms:.3e} | {share:.1%} |" for k, (nm, rms, share) in enumerate(r["ranking"][:10], 1)]
    md += [""] + [f"![{f}]({f})" if f.endswith(".png") else f"[3-D view of the model]({f})" for f in r["files"]]
    _write_text(out / "report.md", "\n".join(md) + "\n")
    e = html.escape

    def table(head: list[str], rows: list[list[str]]) -> str:
        th = "".join(f"<th>{e(h)}</th>" for h in head)
        tr = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in rows)
        return f"<table border='1' cellpadding='4' style='border-collapse:collapse'><tr>{th}</tr>{tr}</table>"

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
        widths = [max(len(h), *(len(row[c]) for row in step_rows(r))) for c, h in enumerate(STEP_HEAD)]
        print("  ".join(h.ljust(w) if c == 0 else h.rjust(w) for c, (h, w) in enumerate(zip(STEP_HEAD, widths))))
        for row in step_rows(r):
            print("  ".join(x.ljust(w) if c == 0 else x.rjust(w) for c, (x, w) in enumerate(zip(row, widths))))
    print(f"\ncheck: {r['check']['tolerance']}")


def verdict(r: dict) -> str:
    """``"OK: …"`` when the stated tolerance holds, else what failed, why
    and what to do (never the word OK)."""
    c = r["check"]
    if c["ok"]:
        return f"OK: {c['text']}"
    if r["noise"] == 0:
        return f"FAILED: {c['text']}"
    return "TOLERANCE NOT MET: " + c["text"]
