"""``fbsfast demo``: couple a generated road-noise vehicle and check it.

Generates the road-noise dataset (:func:`fbsfast.datasets.road_noise`),
couples the suspension (A) to the trim body (B) through the bushings and
mounts with :class:`fbsfast.Assembly`, compares the coupled FRFs with the
exact FRFs of the assembled model, and writes what an NVH engineer looks at:
coupled vs exact FRFs (log magnitude and phase, as in Figs. 7.3–7.8), the
singular values of the interface matrix over frequency, the path
contribution ranking to the cabin microphone — PNG files and a Markdown /
HTML report in the output folder.
"""

from __future__ import annotations

import html
import time
from pathlib import Path
from typing import Any

import numpy as np

PAIRS = [("B/mic:reri:S", "A/ti_l:INP:+Z"), ("A/FRLI1:+X", "A/ti_l:INP:+RX")]


def db(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20 * np.log10(np.abs(x))


def _write_text(path: Path, text: str) -> None:
    from .io import atomic_path

    with atomic_path(path, overwrite=True) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")


def _plots(out: Path, ds: Any, Yc: Any, diag: Any, pc: Any) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    f = ds.freq
    for o, i in PAIRS:
        if o not in Yc.outputs:
            continue
        a, b = Yc.outputs.index(o), Yc.inputs.index(i)
        c, e = Yc.data[:, a, b], ds.exact.data[:, a, b]
        fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5), gridspec_kw={"height_ratios": [2, 1]})
        ax1.plot(f, db(e), color="0.2", lw=2.2, label="exact assembly")
        ax1.plot(f, db(c), color="tab:red", lw=1.0, ls="--", label="fbsfast coupling")
        ax1.set_ylabel("|H| [dB]")
        ax1.set_title(f"{o} / {i}")
        ax1.legend(loc="best")
        ax1.grid(alpha=0.3)
        ax2.plot(f, np.degrees(np.angle(e)), color="0.2", lw=2.2)
        ax2.plot(f, np.degrees(np.angle(c)), color="tab:red", lw=1.0, ls="--")
        ax2.set_ylabel("phase [°]")
        ax2.set_xlabel("frequency [Hz]")
        ax2.set_yticks([-180, -90, 0, 90, 180])
        ax2.grid(alpha=0.3)
        name = f"frf_{o.split('/')[1].replace(':', '_')}__{i.split('/')[1].replace(':', '_')}.png".replace("+", "")
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(name)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.semilogy(f, diag.singular_values, lw=0.8)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("singular values of Cc")
    ax.set_title(f"interface matrix ({diag.size} constraints): min σ marks the assembly's resonances")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(out / "interface_singular_values.png", dpi=110)
    plt.close(fig)
    files.append("interface_singular_values.png")
    names = [r[0] for r in pc.ranking][:15][::-1]
    rms = [r[1] for r in pc.ranking][:15][::-1]
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(names) + 1.5))
    ax.barh(names, rms, color="tab:blue")
    ax.set_xlabel("RMS contribution to |p| over the band [Pa per N at the patch]")
    ax.set_title("path contributions to mic:reri:S (unit force at ti_l:INP:+Z)")
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    fig.savefig(out / "path_contributions.png", dpi=110)
    plt.close(fig)
    files.append("path_contributions.png")
    return files


def run(size: str = "S", out: Any = "fbsfast-demo", seed: int = 0, noise: float = 0.0, plots: bool = True,
        progress: bool = True) -> dict:
    """Run the demo; returns the figures (errors, times) and writes the report."""
    import fbsfast
    from fbsfast.datasets import road_noise

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    steps = ["generate dataset", "couple", "diagnostics", "path contributions", "plots and report"]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(steps), desc="fbsfast demo", unit="step", leave=False)

    def step(name: str) -> None:
        if bar is not None:
            bar.set_postfix_str(name)
            bar.update(1)

    t0 = time.perf_counter()
    ds = road_noise(size, seed=seed, noise=noise)
    t_gen = time.perf_counter() - t0
    step(steps[0])
    asm = ds.assembly()
    t1 = time.perf_counter()
    Yc = asm.couple(ds.compared_outputs, ds.compared_inputs)
    t_couple = time.perf_counter() - t1
    step(steps[1])
    diag = asm.diagnostics()
    step(steps[2])
    pc = asm.path_contributions("B/mic:reri:S", ["A/ti_l:INP:+Z"], np.ones((ds.freq.size, 1)))
    step(steps[3])
    err_db = np.abs(db(Yc.data) - db(ds.exact.data))
    frob = float(np.max(np.linalg.norm(Yc.data - ds.exact.data, axis=(1, 2))
                        / np.linalg.norm(ds.exact.data, axis=(1, 2))))
    rows = []
    for a, o in enumerate(Yc.outputs):
        for b, i in enumerate(Yc.inputs):
            e = err_db[:, a, b]
            rows.append((o, i, float(e.max()), float(np.median(e))))
    files = _plots(out, ds, Yc, diag, pc) if plots else []
    n = ds.freq.size
    result = {
        "size": size, "lines": n, "body_channels": len(ds.body_channels), "interface_dofs": ds.interface_dofs,
        "noise": noise, "generate_s": t_gen, "couple_s": t_couple, "lines_per_s": n / t_couple,
        "max_rel_err": frob, "rows": rows, "ranking": pc.ranking, "timings": ds.timings, "files": files,
        "fbsfast": fbsfast.__version__,
    }
    _report(out, result)
    step(steps[4])
    if bar is not None:
        bar.close()
    return result


def _report(out: Path, r: dict) -> None:
    md = [
        f"# fbsfast demo — road-noise dataset {r['size']}",
        "",
        f"{r['lines']} lines (0–500 Hz), {r['body_channels']} body channels, {r['interface_dofs']} interface DoFs, "
        f"noise {r['noise']:g}; fbsfast {r['fbsfast']}.",
        "",
        f"- dataset generated in {r['generate_s']:.2f} s ("
        + ", ".join(f"{k} {v:.2f} s" for k, v in r["timings"].items() if k != "total") + ")",
        f"- coupled in {r['couple_s'] * 1e3:.1f} ms: {r['lines_per_s']:,.0f} lines/s",
        f"- largest per-line relative error against the exact assembly: {r['max_rel_err']:.2e}",
        "",
        "| output | input | max dB error | median dB error |",
        "|---|---|---:|---:|",
    ]
    md += [f"| {o} | {i} | {mx:.2e} | {med:.2e} |" for o, i, mx, med in r["rows"]]
    md += ["", "## Path contributions to mic:reri:S (unit force at ti_l:INP:+Z)", "",
           "| rank | connection | RMS | share |", "|---:|---|---:|---:|"]
    md += [f"| {k} | {nm} | {rms:.3e} | {share:.1%} |" for k, (nm, rms, share) in enumerate(r["ranking"][:10], 1)]
    md += [""] + [f"![{f}]({f})" for f in r["files"]]
    _write_text(out / "report.md", "\n".join(md) + "\n")
    e = html.escape

    def table(head: list[str], rows: list[list[str]]) -> str:
        th = "".join(f"<th>{e(h)}</th>" for h in head)
        tr = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in rows)
        return f"<table border='1' cellpadding='4' style='border-collapse:collapse'><tr>{th}</tr>{tr}</table>"

    items = "".join(f"<li>{e(x[2:])}</li>" for x in md if x.startswith("- "))
    page = [
        "<!doctype html><html><head><meta charset='utf-8'><title>fbsfast demo</title></head><body>",
        f"<h1>{e(md[0][2:])}</h1><p>{e(md[2])}</p><ul>{items}</ul>",
        table(["output", "input", "max dB error", "median dB error"],
              [[o, i, f"{mx:.2e}", f"{med:.2e}"] for o, i, mx, med in r["rows"]]),
        "<h2>Path contributions to mic:reri:S (unit force at ti_l:INP:+Z)</h2>",
        table(["rank", "connection", "RMS", "share"],
              [[str(k), nm, f"{rms:.3e}", f"{share:.1%}"] for k, (nm, rms, share) in enumerate(r["ranking"][:10], 1)]),
        "".join(f"<p><img src='{e(f)}' style='max-width:900px' alt='{e(f)}'></p>" for f in r["files"]),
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
