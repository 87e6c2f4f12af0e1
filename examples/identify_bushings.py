"""
Identifying bushings from a validation test
===========================================

Identify the bushing stiffnesses of the generated road-noise vehicle from
its "validation test" (Ch. 7.5), starting 10x off, and write a before/after
plot. Run: ``python examples/identify_bushings.py [--noise 0.02] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import fbsfast
from fbsfast import sensitivity as S
from fbsfast.datasets import road_noise


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--size", default="S", choices=["S", "M"])
    ap.add_argument("--noise", type=float, default=0.0, help="measurement noise of the components' FRFs")
    ap.add_argument("--out", type=Path, default=Path("fbsfast-identify"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    ds = road_noise(args.size, noise=args.noise)
    asm = ds.assembly()
    true = {f"stiffness.{c.name}": float(c.connector.k) for c in asm.connections
            if isinstance(c.connector, fbsfast.Spring)}
    start = {k: v * (10.0 if i % 2 == 0 else 0.1) for i, (k, v) in enumerate(true.items())}

    # how much each bushing matters for the cabin microphone, from one factorisation per line
    sen = asm.sensitivity(["B/mic:reri:S"], ["A/ti_l:INP:+Z"], list(true), log=True)
    for name, d in zip(sen.parameters, sen.d_band_level_db((20.0, 300.0))[:, 0, 0]):
        print(f"  d(mic level 20-300 Hz)/d ln k  {name:<20} {d:+7.2f} dB per neper")

    t0 = time.perf_counter()
    fit = fbsfast.identify(asm, ds.exact, start, band=(5.0, 400.0))
    print(f"identified in {time.perf_counter() - t0:.1f} s ({fit.searched} variants searched, "
          f"misfit {fit.rms_db[0]:.2f} -> {fit.rms_db[1]:.2g} dB RMS)")
    print(f"  {'parameter':<20} {'start':>10} {'identified':>12} {'true':>10} {'95 % interval':>26}")
    for k, v in fit.values.items():
        lo, hi = fit.ci95[k]
        print(f"  {k:<20} {start[k]:10.3g} {v:12.5g} {true[k]:10.3g}   [{lo:.4g}, {hi:.4g}]")
    fit.plot(args.out / "before_after.png", output="B/mic:reri:S", input="A/ti_l:INP:+Z")
    first = next(iter(true))
    sweep = asm.sweep(["B/mic:reri:S"], ["A/ti_l:INP:+Z"], S.grid({first: [1e5, 3e5, 1e6, 3e6, 1e7]}))
    print("mic level (20-300 Hz) vs", f"{first}:",
          " ".join(f"{x:.1f}" for x in sweep.level_db((20.0, 300.0))[:, 0, 0]), "dB")
    print(f"plot: {args.out / 'before_after.png'}")


if __name__ == "__main__":
    main()
