"""Command line: ``fbsfast demo``."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def _rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """Largest per-line relative Frobenius error."""
    num = np.linalg.norm(a - b, axis=(-2, -1))
    den = np.linalg.norm(b, axis=(-2, -1))
    return float(np.max(num / den))


def _timed(f, repeat: int = 3):
    best = np.inf
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return out, best


def demo(args: argparse.Namespace) -> int:
    import fbsfast
    from fbsfast.examples import two_chains

    rows = []
    # 1. rigid and flexible coupling of two chains against the assembled model
    for label, k in [("rigid joint", None), ("spring joint k=2e4(1+0.05i)", 2e4 * (1 + 0.05j))]:
        ex = two_chains(n_a=6, n_b=8, n_lines=args.lines, joint_stiffness=k)
        Yc, t = _timed(lambda: fbsfast.lm_fbs([ex.Y_A, ex.Y_B], ex.Bu, interface_flexibility=ex.flexibility))
        rows.append((label, args.lines, ex.n_dofs, _rel_err(Yc, ex.exact), t, None))
    # 2. decoupling: remove B (negated admittance) from the coupled model
    ex = two_chains(n_a=6, n_b=8, n_lines=args.lines)
    Yc = fbsfast.lm_fbs([ex.Y_A, ex.Y_B], ex.Bu)
    na = ex.Y_A.shape[1]
    nb = ex.Y_B.shape[1]
    n = ex.n_dofs
    Bd = np.zeros((nb, n + nb))
    Bd[np.arange(nb), na + np.arange(nb)] = 1.0
    Bd[np.arange(nb), n + np.arange(nb)] = -1.0
    Ya, t = _timed(lambda: fbsfast.lm_fbs([Yc, -ex.Y_B], Bd, rows=range(na), cols=range(na)))
    rows.append(("decouple B from A+B", args.lines, n + nb, _rel_err(Ya, ex.Y_A), t, None))
    # 3. speed: a random symmetric interface problem vs the numpy (pyFBS) expression
    rng = np.random.default_rng(0)
    nf, n_a, n_b, m = args.lines, 40, 80, 20

    def sym(k):
        x = rng.standard_normal((nf, k, k)) + 1j * rng.standard_normal((nf, k, k))
        return x + x.transpose(0, 2, 1)

    Y_A, Y_B = sym(n_a), sym(n_b)
    Bu = np.zeros((m, n_a + n_b))
    Bu[np.arange(m), n_a - m + np.arange(m)] = 1.0
    Bu[np.arange(m), n_a + np.arange(m)] = -1.0
    Y = np.zeros((nf, n_a + n_b, n_a + n_b), dtype=complex)
    Y[:, :n_a, :n_a], Y[:, n_a:, n_a:] = Y_A, Y_B
    ref, t_np = _timed(lambda: Y - Y @ Bu.T @ np.linalg.pinv(Bu @ Y @ Bu.T) @ Bu @ Y)
    out, t_fb = _timed(lambda: fbsfast.lm_fbs([Y_A, Y_B], Bu))
    rows.append((f"random n={n_a}+{n_b}, m={m}", nf, n_a + n_b, _rel_err(out, ref), t_fb, t_np))

    print(f"fbsfast {fbsfast.__version__} demo — LM-FBS against exact assembled models\n")
    head = f"{'case':<30} {'lines':>6} {'DoFs':>5} {'max rel err':>12} {'fbsfast':>10} {'numpy':>10} {'speed-up':>9}"
    print(head)
    print("-" * len(head))
    for label, nl, nd, err, t, tn in rows:
        tn_s = f"{tn * 1e3:8.1f}ms" if tn else f"{'—':>10}"
        su = f"{tn / t:8.1f}x" if tn else f"{'—':>9}"
        print(f"{label:<30} {nl:>6} {nd:>5} {err:>12.2e} {t * 1e3:8.1f}ms {tn_s} {su}")
    worst = max(r[3] for r in rows)
    ok = worst < 1e-8
    print(f"\n{'OK' if ok else 'FAILED'}: every coupling matches its reference to {worst:.1e} (relative, per line)")
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fbsfast", description="Fast FRF based substructuring.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="couple built-in examples, compare with exact answers, print a table")
    p.add_argument("--lines", type=int, default=400, help="frequency lines (default 400)")
    p.set_defaults(func=demo)
    args = parser.parse_args(argv)
    if getattr(args, "lines", 1) < 2:
        parser.error("--lines must be at least 2")
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
