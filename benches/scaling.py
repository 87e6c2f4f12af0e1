"""Scaling curves of a targeted coupling: time against lines, interface DoFs, channels.

One problem shape throughout: substructure A (the source: ``cols`` inputs
plus ``m`` interface DoFs, a square receptance) coupled rigidly to B (a
receiver: ``m`` interface inputs, ``m + channels`` outputs), and the coupled
FRFs from A's inputs to every B channel are wanted — the road-noise shape.
Each series varies one of nf (lines), m (interface DoFs) and channels around
the base point, times ``fbsfast.Assembly.couple`` (svd) and the
hand-optimised numpy expression (signed gathers, ``pinv(Cc)``, two matmuls)
on the same data, and fits ``t = c · x^p`` by least squares on log-log axes.
``p`` is the measured exponent: about 1 in lines, between 1 (the kernel
products) and 3 (the m × m SVD) in m, below 1 in channels while the SVD
dominates and tending to 1.

Used by ``benches/run.py`` (case 9); the figure goes to
``benches/scaling.png``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import fbsfast

BASE = {"nf": 1024, "m": 60, "channels": 200, "cols": 6}
SERIES = {
    "nf": [256, 512, 1024, 2048, 4096, 8192],
    "m": [12, 24, 48, 96, 144, 192],
    "channels": [50, 100, 200, 500, 1000, 2000],
}
LABELS = {"nf": "lines (nf)", "m": "interface DoFs (m)", "channels": "body channels"}


def problem(nf: int, m: int, channels: int, cols: int, seed: int = 0) -> dict[str, Any]:
    """A (nf, cols+m, cols+m) symmetric source and a (nf, m+channels, m) receiver."""
    rng = np.random.default_rng(seed)
    nA = cols + m
    ya = rng.standard_normal((nf, nA, nA)) + 1j * rng.standard_normal((nf, nA, nA))
    ya += ya.transpose(0, 2, 1)
    yb = rng.standard_normal((nf, m + channels, m)) + 1j * rng.standard_normal((nf, m + channels, m))
    yb[:, :m] += yb[:, :m].transpose(0, 2, 1)
    freq = np.arange(1, nf + 1, dtype=float)
    a_lab = [f"s{i}:+Z" for i in range(cols)] + [f"a{i}:+Z" for i in range(m)]
    b_out = [f"b{i}:+Z" for i in range(m)] + [f"c{i}:+Z" for i in range(channels)]
    A = fbsfast.FRF(freq, ya, a_lab, a_lab)
    B = fbsfast.FRF(freq, yb, b_out, b_out[:m])
    del ya, yb
    asm = (fbsfast.Assembly().add("A", A).add("B", B)
           .connect("A", a_lab[cols:], "B", b_out[:m], fbsfast.Rigid()))
    outs = [f"B/{x}" for x in b_out[m:]]
    ins = [f"A/{x}" for x in a_lab[:cols]]
    return dict(asm=asm, A=A.data, B=B.data, outs=outs, ins=ins, m=m, cols=cols)


def hand(p: dict[str, Any]) -> np.ndarray:
    """Y_C[B channels, A inputs] = Y_B[c, b] Cc⁺ Y_A[a, s], Cc = Y_A[a, a] + Y_B[b, b]."""
    ya, yb, m, c = p["A"], p["B"], p["m"], p["cols"]
    Cc = ya[:, c:, c:] + yb[:, :m, :]
    return yb[:, m:, :] @ (np.linalg.pinv(Cc) @ ya[:, c:, :c])


def fit_exponent(x: list[float], t: list[float]) -> tuple[float, float]:
    """``(p, c)`` of the least-squares fit ``log t = log c + p log x``."""
    p, logc = np.polyfit(np.log(np.asarray(x, float)), np.log(np.asarray(t, float)), 1)
    return float(p), float(np.exp(logc))


def run(run_once: Callable[[Callable[[], Any]], tuple[float, float, Any]], repeat: int, threads: int | None,
        quick: bool, release: Callable[[], None], log: Callable[[str], None] = print) -> dict[str, Any]:
    """Every series; ``run_once(fn) -> (seconds, peak MB, result)`` is the suite's timer."""
    div = 16 if quick else 1
    out: dict[str, Any] = {"base": dict(BASE), "repeat": repeat, "quick": quick, "series": {}}
    for key, values in SERIES.items():
        rows = []
        for v in values:
            shape = dict(BASE, **{key: v})
            if key == "nf":
                shape["nf"] = max(8, v // div)
            else:
                shape["nf"] = max(8, BASE["nf"] // div)
            p = problem(shape["nf"], shape["m"], shape["channels"], shape["cols"])
            fns = {"fbsfast": lambda p=p: p["asm"].couple(p["outs"], p["ins"], threads=threads).data,
                   "numpy": lambda p=p: hand(p)}
            best = {k: float("inf") for k in fns}
            err = None
            for _ in range(repeat):
                for name, fn in fns.items():
                    t, _, r = run_once(fn)
                    best[name] = min(best[name], t)
                    if name == "fbsfast":
                        ref = r
                    elif err is None:
                        err = float(np.max(np.abs(ref - r)) / np.max(np.abs(r)))
                    del r
            rows.append({**shape, "fbsfast_s": best["fbsfast"], "numpy_s": best["numpy"], "max_abs_rel_err": err})
            log(f"  [scaling {key}] {key}={shape[key]:>5}  fbsfast {best['fbsfast']:.4f} s  "
                f"numpy {best['numpy']:.4f} s  err {err:.1e}")
            del p, fns, ref
            release()
        xs = [r[key] for r in rows]
        fits = {name: fit_exponent(xs, [r[f"{name}_s"] for r in rows])[0] for name in ("fbsfast", "numpy")}
        out["series"][key] = {"points": rows, "exponent": fits}
    return out


def plot(doc: dict[str, Any], path: Path) -> None:
    """Three log-log panels, points and fitted lines, the exponents in the legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fbsfast.io import atomic_path

    series = doc["series"]
    fig, axes = plt.subplots(1, len(series), figsize=(4.2 * len(series), 3.8))
    for ax, (key, s) in zip(np.atleast_1d(axes), series.items()):
        x = np.array([r[key] for r in s["points"]], float)
        for name, style in (("fbsfast", dict(color="tab:red", marker="o")),
                            ("numpy", dict(color="0.3", marker="s"))):
            t = np.array([r[f"{name}_s"] for r in s["points"]])
            p, c = fit_exponent(list(x), list(t))
            ax.loglog(x, t, ls="none", **style)
            ax.loglog(x, c * x ** p, color=style["color"], lw=1,
                      label=f"{'fbsfast' if name == 'fbsfast' else 'hand numpy'}: t ~ x^{p:.2f}")
        from matplotlib.ticker import NullFormatter

        ax.set_xticks(x)
        ax.set_xticklabels([f"{int(v)}" for v in x], fontsize=8)
        ax.xaxis.set_minor_formatter(NullFormatter())
        base = {k: v for k, v in doc["base"].items() if k != key}
        ax.set_title(", ".join(f"{k}={v}" for k, v in base.items()), fontsize=9)
        ax.set_xlabel(LABELS[key])
        ax.set_ylabel("time (s)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle("targeted coupling, B channels x A inputs: time against size" +
                 (" (quick mode)" if doc.get("quick") else ""), fontsize=10)
    fig.tight_layout()
    with atomic_path(path, overwrite=True) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def markdown(doc: dict[str, Any], image: str) -> list[str]:
    """The scaling section of BENCHMARKS.md."""
    b = doc["base"]
    run = doc.get("run", {})
    out = ["### Case 9: scaling of a targeted coupling", ""]
    if doc.get("quick"):
        out += ["**Quick mode (nf / 16): smoke test, figures not representative.**", ""]
    out += [f"Measured {run.get('date')} at commit `{run.get('git_commit')}`. A (6 inputs + m interface DoFs) "
            f"coupled rigidly to B (m interface inputs, m + channels outputs); the FRFs from A's inputs to every "
            f"B channel. Base point: {b['nf']} lines, m = {b['m']}, {b['channels']} channels; each series varies "
            f"one. Best of {doc['repeat']} runs; `t ~ x^p` fitted on log-log axes. ![scaling curves]({image})", "",
            "| series | values | fbsfast time (s) | hand numpy time (s) | numpy / fbsfast | p fbsfast | p numpy |",
            "|---|---|---|---|---|---:|---:|"]
    for key, s in doc["series"].items():
        pts = s["points"]
        vals = ", ".join(str(r[key]) for r in pts)
        tf = ", ".join(f"{r['fbsfast_s']:.3g}" for r in pts)
        tn = ", ".join(f"{r['numpy_s']:.3g}" for r in pts)
        ratio = ", ".join(f"{r['numpy_s'] / r['fbsfast_s']:.1f}" for r in pts)
        out.append(f"| {LABELS[key]} | {vals} | {tf} | {tn} | {ratio} | {s['exponent']['fbsfast']:.2f} | "
                   f"{s['exponent']['numpy']:.2f} |")
    worst = max((r["max_abs_rel_err"] or 0.0) for s in doc["series"].values() for r in s["points"])
    out += ["", f"- largest difference between fbsfast and the numpy result over all points: {worst:.1e} "
                f"(max abs / max abs).", ""]
    return out
