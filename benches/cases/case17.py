"""Case 17: SEMM, fully extended (issue 15).

4096 lines, a numerical model of 500 response DoFs x 100 excitation DoFs,
an overlay of 120 channels x 40 impacts: ``fbsfast.hybrid.semm`` (one
fused Rust pass per line) against pyFBS 1.0.7's
``pyfbs.expansion.semm.semm(..., semm_type="fully-extend")`` and the numpy
transcription of eq. 31, ``Y − Y pinv(Y[b_o, :]) (Y_rem − Y_ov)
pinv(Y[:, b_i]) Y``.

The excitation side is 100 DoFs, not 500: a 500 x 500 stack of 4096 lines
is 16 GB per copy and pyFBS holds several (its input copy, the reordered
parent, the 500 x 500 product of its left-to-right chain, the result and
its reordering); this 2-core, 23 GB machine holds none of that. pyFBS and
numpy are timed on the first 256 lines and their rows are scaled to the full
case per line; pyFBS also on the first 64, where its per-line time is
lower (its cost grows faster than the lines: the 500 x 500 product per line
is 1 GB at 256 lines), and the target is against its better per-line time.
fbsfast runs the full case (and the 256-line subset, for the error check),
and the full case once more into one output array allocated before the
timing (``out=``): a fresh 3 GB result costs its page faults, which on
these VMs (about 2.5 s per never-touched GB) are a large part of the call.

The data: a modal model (80 modes, 5 % of the modes' shapes perturbed and
the frequencies shifted up to 3 %) for the "measurement", with 1 % noise; the
numerical model is the unperturbed one. Made with ``ModalModel.frf``
before the timing.
"""

from __future__ import annotations

import numpy as np

import fbsfast
from fbsfast import hybrid
from harness import (
    MB,
    Bench,
    CaseResult,
    Contender,
    ErrorCheck,
    Target,
    Work,
    attach_roofline,
    attach_threads,
    interleave,
    max_rel_err,
    one_blas_thread,
)

NF, N_OUT, N_IN, N_CH, N_IMP, MODES = 4096, 500, 100, 120, 40, 200
SUB = 256                                    # lines pyFBS and numpy are timed on
SMALL = 64                                   # pyFBS also on this many: its best case per line
TARGET = 10.0
NOISE = 0.01
LABELS = [f"n{i}:+Z" for i in range(N_OUT)]

PYFBS = "pyFBS semm fully-extend"
PYFBS_SMALL = f"pyFBS semm fully-extend, {SMALL} lines"
NUMPY, NUMPY1 = "numpy eq. 31", "numpy eq. 31, 1 BLAS thread"
FB, FB1, FB_SUB = "fbsfast hybrid.semm", "fbsfast hybrid.semm, threads=1", "fbsfast hybrid.semm, subset"
FB_OUT = "fbsfast hybrid.semm, out= reused"


def semm_data(nf: int, seed: int = 17):
    """The numerical model and the overlay of this case on ``nf`` lines (also the
    SEMM data of ``benches/paired.py``)."""
    rng = np.random.default_rng(seed)
    f_max = 1000.0
    freq = np.linspace(2.0, f_max, nf)
    fn = np.sort(rng.uniform(10.0, 4.0 * f_max, MODES))   # modes above the band: full-rank blocks
    phi = rng.standard_normal((N_OUT, MODES)) / np.sqrt(N_OUT)
    numerical = fbsfast.ModalModel(fn, phi, LABELS, damping=0.02)
    fn2 = fn * (1.0 + 0.03 * rng.uniform(-1, 1, MODES))
    phi2 = phi * (1.0 + 0.05 * rng.standard_normal(phi.shape))
    truth = fbsfast.ModalModel(fn2, phi2, LABELS, damping=0.025)
    ins = [LABELS[i] for i in np.sort(rng.choice(N_OUT, N_IN, replace=False))]
    ch = [LABELS[i] for i in np.sort(rng.choice(N_OUT, N_CH, replace=False))]
    imp = [ins[i] for i in np.sort(rng.choice(N_IN, N_IMP, replace=False))]
    num = numerical.frf(freq, LABELS, ins)
    ov = truth.frf(freq, ch, imp)
    scale = np.sqrt(np.mean(np.abs(ov.data) ** 2, axis=(1, 2), keepdims=True) / 2)
    noisy = ov.data + NOISE * scale * (rng.standard_normal(ov.data.shape) + 1j * rng.standard_normal(ov.data.shape))
    ov = fbsfast.FRF(freq, noisy, ch, imp)
    return num, ov


def _tables(num: fbsfast.FRF, ov: fbsfast.FRF):
    """pyFBS's channel/impact tables: one position per label (its index), direction +Z."""
    import pandas as pd

    def table(labels):
        pos = [float(LABELS.index(x)) for x in labels]
        return pd.DataFrame({"Position_1": pos, "Position_2": 0.0, "Position_3": 0.0,
                             "Direction_1": 0.0, "Direction_2": 0.0, "Direction_3": 1.0})

    return table(num.outputs), table(num.inputs), table(ov.outputs), table(ov.inputs)


def _numpy(Y: np.ndarray, ob: np.ndarray, ib: np.ndarray, Yov: np.ndarray) -> np.ndarray:
    D = Y[:, ob][:, :, ib] - Yov
    return Y - Y @ np.linalg.pinv(Y[:, ob, :]) @ D @ np.linalg.pinv(Y[:, :, ib]) @ Y


class _Check(ErrorCheck):
    """The error against the reference on the lines a row computed (a smaller subset: its first lines)."""

    def __call__(self, c: Contender, result) -> None:
        arr = c.to_lines(result) if c.to_lines else result
        if self.ref is not None and arr.shape[0] < self.ref.shape[0]:
            self.errors[c.name] = max_rel_err(arr, self.ref[:arr.shape[0]])
            return
        super().__call__(c, result)


def run(bench: Bench) -> CaseResult:
    nf = max(SUB, NF // bench.div)
    th = bench.threads
    num, ov = semm_data(nf)
    nl = min(SUB, nf)
    num_s, ov_s = num.lines(slice(0, nl)), ov.lines(slice(0, nl))
    Ys, Yovs = np.ascontiguousarray(num_s.data), np.ascontiguousarray(ov_s.data)
    ob = num.output_index(ov.outputs)
    ib = num.input_index(ov.inputs)
    work = nl / nf
    def head(r):                                     # the first nl lines of a full row, for the check
        return r.data[:nl]

    # out='s buffer, its pages faulted in before the timing
    buf = np.ones((nf, N_OUT, N_IN), dtype=complex)
    cs: list[Contender] = []
    why = ""
    try:
        from pyfbs.expansion.semm import semm as pyfbs_semm

        tables = _tables(num, ov)
        cs.append(Contender(PYFBS, lambda: pyfbs_semm(Ys, Yovs, *tables, semm_type="fully-extend"), "pyfbs",
                            f"pyfbs.expansion.semm.semm on the first {nl} lines (tables from the labels); "
                            "scaled per line", work=work))
        ns = min(SMALL, nl)
        Yss, Yovss = np.ascontiguousarray(Ys[:ns]), np.ascontiguousarray(Yovs[:ns])
        cs.append(Contender(PYFBS_SMALL, lambda: pyfbs_semm(Yss, Yovss, *tables, semm_type="fully-extend"),
                            "pyfbs", f"the same on the first {ns} lines (its stack of 500 x 500 products is "
                            f"{ns * N_OUT * N_OUT * 16 / MB:.0f} MB there)", work=ns / nf))
    except ImportError as exc:
        why = f"pyFBS not installed ({exc}): the numpy row is the reference"
    cs += [
        Contender(NUMPY, lambda: _numpy(Ys, ob, ib, Yovs), "numpy",
                  f"the same expression in numpy (np.linalg.pinv, left-to-right products) on the first {nl} lines; "
                  "scaled per line", work=work),
        Contender(NUMPY1, one_blas_thread(lambda: _numpy(Ys, ob, ib, Yovs)), "numpy",
                  "the same on one BLAS thread (threadpoolctl limits=1): the per-core reference", work=work),
        Contender(FB_SUB, lambda: hybrid.semm(num_s, ov_s, threads=th), "fbsfast",
                  f"the first {nl} lines", to_lines=lambda r: r.data, work=work),
        Contender(FB, lambda: hybrid.semm(num, ov, threads=th), "fbsfast",
                  "every line: one fused pass, certified QR of the compatibility and equilibrium operators "
                  "(SVD where refused)",
                  to_lines=head),
        Contender(FB1, lambda: hybrid.semm(num, ov, threads=1), "fbsfast", "one core", to_lines=head),
        Contender(FB_OUT, lambda: hybrid.semm(num, ov, threads=th, out=buf), "fbsfast",
                  "every line into one output array allocated and touched before the timing (out=): the "
                  "same call without a fresh 3 GB result (its page faults)", to_lines=head),
    ]
    check = _Check(cs[0].name)
    interleave("17", cs, bench.repeat, check)
    ref = cs[0].name
    res = CaseResult("17", f"SEMM fully extended: {nf} lines, numerical {N_OUT} x {N_IN} DoFs, overlay {N_CH} "
                     f"channels x {N_IMP} impacts", nf,
                     {"nf": nf, "outputs": N_OUT, "inputs": N_IN, "channels": N_CH, "impacts": N_IMP,
                      "modes": MODES, "subset": nl, "noise": NOISE},
                     nf * N_OUT * N_IN * 16, cs, ref, FB)
    best = {c.name: c.measured.best for c in cs}
    per_line = {k: v / (nl if k in (PYFBS, NUMPY, NUMPY1, FB_SUB) else min(SMALL, nl) if k == PYFBS_SMALL else nf)
                for k, v in best.items()}
    # the target against the peer's best time per line: pyFBS's per-line cost grows with the stack it is
    # given (its 500 x 500 intermediate per line), so its small subset is its best case
    peer = min((k for k in (PYFBS, PYFBS_SMALL) if k in per_line), key=lambda k: per_line[k], default=ref)
    out_gb = nf * N_OUT * N_IN * 16 / 1e9
    extra = best[FB] - best[FB_OUT]
    res_note_out = (f"{FB_OUT}: {per_line[FB_OUT] * 1e6:,.0f} us per line, "
                    f"{per_line[peer] / per_line[FB_OUT]:.2f}x {peer} per line, against "
                    f"{per_line[FB] * 1e6:,.0f} us for {FB}: the fresh {out_gb:.1f} GB result costs "
                    f"{extra:.2f} s more ({extra / out_gb:.2f} s per GB on {bench.cores()} threads), its first "
                    "touch (page faults)")
    res.targets.append(Target(f"{FB} (every line) vs {peer} (per line)", per_line[peer] / per_line[FB], TARGET,
                              "x"))
    res.targets.append(Target(f"{FB_OUT} (every line, no fresh result) vs {peer} (per line)",
                              per_line[peer] / per_line[FB_OUT], TARGET, "x"))
    if PYFBS in best:
        # the same data: pyFBS and fbsfast on the same first lines (pyFBS cannot hold the full case)
        res.targets.append(Target(f"{FB_SUB} vs {PYFBS} (the same {nl} lines)", best[PYFBS] / best[FB_SUB], TARGET,
                                  "x"))
    out_mb = res.output_bytes / MB
    peak = res.get(FB).measured.peak_mb
    gathers = nf * 16 * (N_CH * N_IN + N_OUT * N_IMP + N_CH * N_IMP + N_CH * N_IN) / MB
    res.targets.append(Target(f"peak memory of {FB} (output {out_mb:.0f} MB + gathered blocks {gathers:.0f} MB "
                              "+ 64 MB)", peak, out_mb + gathers + 64.0, "MB"))
    res.notes.append(
        "peak memory above the inputs: " + "; ".join(
            f"{c.name} {c.measured.peak_mb:,.0f} MB" for c in cs)
        + f" (pyFBS and numpy on their subsets: their peaks grow with the lines, x{NF / nl:g} at the full "
          f"{NF} lines).")
    res.notes.append("us per line: " + "; ".join(f"{k} {v * 1e6:,.0f}" for k, v in per_line.items()))
    res.notes.append(res_note_out)
    if PYFBS in best:
        res.notes.append(f"per line {FB} is {per_line[PYFBS] / per_line[FB]:.1f}x pyFBS and "
                         f"{per_line[NUMPY] / per_line[FB]:.1f}x numpy; pyFBS over numpy (its copies and the "
                         f"reordering): {per_line[PYFBS] / per_line[NUMPY]:.2f}x. Per core: {FB1} is "
                         f"{per_line[NUMPY1] / per_line[FB1]:.1f}x numpy on one BLAS thread.")
    else:
        res.notes.append(why)
    # the floor: read the parent and the overlay, write the result; per line (complex multiply-adds, x8 flops) a
    # Householder QR of the compatibility operator (N_CH x N_IN) and of the equilibrium operator (N_OUT x N_IMP),
    # X = Y[b_o, :]⁺ D, P = Y X, and E⁺ Y and P (E⁺ Y) on the columns that are not impacts
    def qr(m, n):
        return m * n * n - n**3 / 3

    rest = N_IN - N_IMP
    cmacs = (qr(N_CH, N_IN) + qr(N_OUT, N_IMP) + N_CH * N_IN * N_IMP + N_OUT * N_IN * N_IMP
             + 2 * N_OUT * N_IMP * rest)
    attach_roofline(res, bench, Work(nf * 16 * (2 * N_OUT * N_IN + N_CH * N_IMP), nf * 8 * cmacs,
                                     "read Y and Y_ov, write Y_SEMM; per line the QRs of Y[b_o, :] and Y[:, b_i], "
                                     "Y[b_o, :]⁺ D, Y X, and E⁺ Y and P E⁺ Y off the impacts' columns"))
    attach_threads(res, FB, FB1, bench)
    return res
