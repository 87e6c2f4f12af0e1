"""Command line: ``fbsfast demo``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def demo(args: argparse.Namespace) -> int:
    from fbsfast.demo import print_table, run

    r = run(args.size, args.out, seed=args.seed, noise=args.noise, plots=not args.no_plots,
            progress=not args.quiet)
    print_table(r)
    print(f"report: {Path(args.out) / 'report.md'} (and report.html, {len(r['files'])} PNG files)")
    ok = r["noise"] > 0 or r["max_rel_err"] < 1e-8
    print("OK" if ok else "FAILED: the coupling does not reproduce the exact assembly")
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fbsfast", description="Fast FRF based substructuring.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="couple a generated road-noise vehicle, compare with its exact assembly, "
                                     "write plots and a report")
    p.add_argument("--size", choices=["S", "M", "L"], default="S", help="dataset size (default S)")
    p.add_argument("--out", default="fbsfast-demo", help="output folder (default ./fbsfast-demo)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", type=float, default=0.0, help="measurement-like noise level (default 0)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG files")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=demo)
    args = parser.parse_args(argv)
    if getattr(args, "noise", 0.0) < 0:
        parser.error("--noise must be >= 0")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
