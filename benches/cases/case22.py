"""Case 22: experimental modal analysis, FRFs to modes (issue 33).

200 responses x 4 references x 4,096 lines (0.24–1000 Hz), 1 % noise, from
a modal model of 24 modes between 60 and 940 Hz (one pair 1 % apart, one
nearly repeated pair told apart only by the references): poles of every
order 1–64 (companion matrices up to 256 x 256), the stabilisation diagram,
the automatic selection and LSFD with residual terms —
``fbsfast.ema.identify`` (indicators included) — against

- sdypy-EMA 0.31 (``sdypy.EMA.Model``: single-reference LSCF, so run per
  reference, 4 times; ``pol_order_high=64``; its selection needs the
  frequencies, so it is told the true ones, ``select_closest_poles``; then
  its LSFD, ``get_constants``): its best setting;
- pyFBS 1.0.7's poly-reference LSCF and LSFD (``pyfbs.modal_id.ModalID``:
  ``p_lscf(max_order=64, step_order=2)``, which also runs its own stability
  checks; it has no automatic selection — a GUI — so it is given, at its
  highest order, the stable pole nearest each true frequency; then
  ``p_lsfd``): all lines, its best setting (its z-domain basis
  ``exp(iπf/(f_max − f_min))`` needs the lines to start near 0 Hz).

Each contender's modes are matched to the truth (the nearest distinct pole
within 1e-3 in frequency): the notes give the modes found and the largest
frequency and damping errors, and the check column is the relative
difference of the matched frequencies against fbsfast's (a missing mode
counts as 0 Hz).

The floor (limit row): the normal-equation assembly — ``s_o[d] = Σ_k ξ_k^d
H_o(ω_k)`` for ``d = −64..64`` over every output (a complex GEMM, 8 flops
per complex multiply-add) and the real ``Σ_r Y_rᵀY_r`` of the reduced
equations (half of it: it is symmetric, 2 flops per multiply-add) — at the
zgemm rate, and the FRFs read once. The companion eigenvalue problems (about
``10 (4n)³`` flops per order) are outside the floor.

Measured (2026-12-25, AMD EPYC, 2 cores shared with other work: load 2–4):
fbsfast 1.05 s on 2 threads, 1.22 s on 1 (the lscf part ~0.75 s, of which
the 64 companion eigenvalue problems ~0.5 s; the Python steps ~0.45 s, the
per-channel FRAC the largest); sdypy-EMA 7.8–77 s (best of 2, very
variable under the load), pyFBS 38–63 s; peak 53 MB beyond the FRFs on one
thread, 73 MB on the first call with two (per-thread allocator arenas);
the floor ~0.045–0.06 s.

pyFBS's ``ModalID`` starts a ``QApplication`` for its GUI, which dies
without a display: it is handed a stand-in application (nothing is drawn).
Its ``p_lscf`` runs every other order (``step_order=2``, its default: with
step 1 its last order indexes past its system and fails), so it estimates
orders 1, 3, …, 63 where fbsfast estimates 1–64: half the eigenvalue
problems.
"""

from __future__ import annotations

import io
import os
import warnings
from contextlib import redirect_stdout
from types import SimpleNamespace

import numpy as np

import fbsfast
from fbsfast import ema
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
    one_blas_thread,
)

N_OUT, N_REF, NF, MODES, ORDER = 200, 4, 4096, 24, 64
F_MAX = 1000.0
NOISE = 0.01
TARGET_CORE, TARGET_2 = 10.0, 20.0
FB, FB1 = "fbsfast ema.identify", "fbsfast ema.identify, threads=1"
SDYPY, PYFBS = "sdypy-EMA per reference (told the frequencies)", "pyFBS ModalID p_lscf + p_lsfd"
SDYPY1, PYFBS1 = f"{SDYPY}, one BLAS thread", f"{PYFBS}, one BLAS thread"
EIG_N = 256  # the largest companion matrix (4 references x order 64): the eigenvalue rate of the floor


def ema_data(n_out: int, nf: int, seed: int = 22):
    """The FRFs of this case (``(nf, n_out, 4)`` receptances with 1 % noise)
    and the true natural frequencies and damping ratios."""
    rng = np.random.default_rng(seed)
    fn = np.sort(rng.uniform(60.0, 940.0, MODES))
    fn[5] = fn[4] * 1.01                       # two modes 1 % apart
    fn[13] = fn[12] * 1.0005                   # a nearly repeated pair
    order = np.argsort(fn)
    fn = fn[order]
    zeta = rng.uniform(0.005, 0.02, MODES)[order]
    labels = [f"{i}:+Z" for i in range(n_out)]
    phi = rng.standard_normal((n_out, MODES))
    freq = np.arange(1, nf + 1) * (F_MAX / nf)
    frf = fbsfast.ModalModel(fn, phi, labels, damping=zeta).frf(freq, outputs=labels, inputs=labels[:N_REF])
    e = rng.standard_normal(frf.data.shape) + 1j * rng.standard_normal(frf.data.shape)
    data = frf.data + NOISE * np.abs(frf.data) * e / np.sqrt(2)
    return fbsfast.FRF(freq, data, frf.outputs, frf.inputs), fn, zeta


def matched(fn_true: np.ndarray, freqs, damping, zeta_true: np.ndarray):
    """Per true mode: (frequency, damping) of the nearest distinct pole
    within 1e-3, NaN where none is."""
    out = np.full((fn_true.size, 2), np.nan)
    used: set[int] = set()
    freqs, damping = np.asarray(freqs, float), np.asarray(damping, float)
    for k, f in enumerate(fn_true):
        err = np.abs(freqs / f - 1)
        for i in np.argsort(err):
            if err[i] <= 1e-3 and int(i) not in used:
                used.add(int(i))
                out[k] = freqs[i], damping[i]
                break
    return out


def run(bench: Bench) -> CaseResult:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    # --quick: 25 responses x 512 lines, orders to 32 (the peers' cost grows with the outputs and the
    # fourth power of the order: under a minute in all)
    n_out, nf, order = (N_OUT // 8, NF // 8, ORDER // 2) if bench.quick else (N_OUT, NF, ORDER)
    frf, fn, zeta = ema_data(n_out, nf)
    found: dict[str, np.ndarray] = {}

    def fbsfast_identify(threads=None):
        def call():
            res = ema.identify(frf, max_order=order, threads=threads)
            found.setdefault(FB if threads is None else FB1, matched(fn, res.frequencies, res.damping, zeta))
            return res
        return call

    def sdypy():
        import sdypy.EMA as EMA

        out = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for j in range(N_REF):
                m = EMA.Model(frf=np.ascontiguousarray(frf.data[:, :, j].T), freq=frf.freq, lower=float(frf.freq[0]),
                              upper=float(frf.freq[-1]), pol_order_high=order, frf_form="receptance")
                m.get_poles(show_progress=False)
                m.select_closest_poles(list(fn), f_window=2)
                m.get_constants(method="lsfd")
                out.append((np.asarray(m.nat_freq, float), np.asarray(m.nat_xi, float)))
        # per true mode the best of the references (each reference may see a mode differently)
        best = [matched(fn, f, z, zeta) for f, z in out]
        err = np.array([np.abs(b[:, 0] / fn - 1) for b in best])
        pick = np.nanargmin(np.where(np.isnan(err), np.inf, err), axis=0)
        found.setdefault(SDYPY, np.array([best[p][k] for k, p in enumerate(pick)]))
        return out

    def pyfbs():
        import pyfbs.modal_id.modal_id as mid

        # ModalID() starts a QApplication for its GUI, which segfaults without a display (offscreen too,
        # on this machine); nothing here is drawn, so it gets a stand-in application
        mid.QtCore = SimpleNamespace(QCoreApplication=SimpleNamespace(instance=lambda: object()))
        ModalID = mid.ModalID
        with redirect_stdout(io.StringIO()):
            m = ModalID(frf.freq, frf.data)
            m.p_lscf(max_order=order, step_order=2)
            poles, mpf = m.poles[-1][0], m.mpf[-1][0]
            pos = np.where(poles.imag < 0, poles.conj(), poles)
            f = np.abs(pos) / (2 * np.pi)
            pick, used = [], set()
            for ft in fn:
                i = next((int(i) for i in np.argsort(np.abs(f - ft)) if int(i) not in used), None)
                if i is not None and abs(f[i] / ft - 1) <= 1e-3:
                    used.add(i)
                    pick.append(i)
            m.selected_poles = poles[pick]
            m.selected_mpf = mpf[:, pick]
            m.p_lsfd(frf_type="receptance")
        found.setdefault(PYFBS, matched(fn, f[pick], -pos[pick].real / np.abs(pos[pick]), zeta))
        return m

    def freqs(key):
        return lambda _: np.nan_to_num(found[key][:, 0])[:, None, None]

    def once(key, fn):
        # the one-BLAS-thread rows find what the all-core rows find: the check column compares them too
        def call():
            out = fn()
            found.setdefault(key, found[key.rsplit(", one BLAS thread", 1)[0]])
            return out
        return call

    # the numpy rows: once with numpy's BLAS on every core (their default, the 2-core figure takes the
    # better of the two rows) and once with one BLAS thread (the per-core figure; on a shared machine
    # the BLAS threads also spin and oversubscribe, which is what made sdypy-EMA's times vary 10x).
    # fbsfast's numpy steps (LSFD, the indicators) likewise run on one BLAS thread in its one-thread row
    cs = [Contender(FB, fbsfast_identify(), "fbsfast", f"poles of orders 1-{order}, stabilisation, automatic "
                    "selection, LSFD with residuals, indicators; all cores", to_lines=freqs(FB)),
          Contender(FB1, one_blas_thread(fbsfast_identify(1)), "fbsfast", "one thread, one BLAS thread",
                    to_lines=freqs(FB1)),
          Contender(SDYPY, sdypy, "numpy", f"{N_REF} single-reference runs, pol_order_high={order}; BLAS all "
                    "cores", max_repeat=2, to_lines=freqs(SDYPY)),
          Contender(SDYPY1, one_blas_thread(once(SDYPY1, sdypy)), "numpy", "one BLAS thread", max_repeat=2,
                    to_lines=freqs(SDYPY1)),
          Contender(PYFBS, pyfbs, "numpy", f"p_lscf(max_order={order}, step_order=2): orders 1, 3, …, "
                    f"{order - 1}; p_lsfd; poles picked at its top order; BLAS all cores",
                    max_repeat=2, to_lines=freqs(PYFBS)),
          Contender(PYFBS1, one_blas_thread(once(PYFBS1, pyfbs)), "numpy", "one BLAS thread", max_repeat=2,
                    to_lines=freqs(PYFBS1))]
    check = ErrorCheck(FB)
    interleave("22", cs, bench.repeat, check)

    res = CaseResult("22", f"EMA: {n_out} responses x {N_REF} references x {nf} lines, orders 1-{order}, "
                     f"{MODES} modes, 1 % noise", nf,
                     {"n_out": n_out, "n_ref": N_REF, "nf": nf, "modes": MODES, "max_order": order, "noise": NOISE},
                     frf.data.nbytes, cs, FB, FB)
    cores = bench.cores()
    fb, fb1 = res.get(FB).measured.best, res.get(FB1).measured.best
    for peer, peer1 in ((SDYPY, SDYPY1), (PYFBS, PYFBS1)):
        t1 = res.get(peer1).measured.best
        t = min(res.get(peer).measured.best, t1)  # its best setting on these cores
        res.targets.append(Target(f"{peer} over fbsfast, per core (both on one thread)", t1 / fb1, TARGET_CORE,
                                  "x"))
        res.targets.append(Target(f"{peer} (its best BLAS setting) over fbsfast on {cores} cores", t / fb,
                                  TARGET_2 if cores >= 2 else TARGET_CORE, "x"))
    # the FRFs exist before the call: its peak extra memory is what must stay within 64 MB
    res.targets.append(Target(f"fbsfast peak memory beyond the FRFs ({frf.data.nbytes / MB:.0f} MB)",
                              res.get(FB).measured.peak_mb, 64.0, "MB"))
    for name, m in found.items():
        ok = ~np.isnan(m[:, 0])
        fe = np.abs(m[ok, 0] / fn[ok] - 1)
        ze = np.abs(m[ok, 1] / zeta[ok] - 1)
        res.notes.append(f"{name}: {int(ok.sum())} of {MODES} modes, max frequency error {fe.max():.2e}, "
                         f"max damping error {ze.max():.2e} (relative, against the truth)")
    attach_threads(res, FB, FB1, bench)
    w = (order + 1) * N_REF
    flops = 8.0 * (2 * order + 1) * nf * N_REF * n_out + 2.0 * (order + 1) * n_out * w * w / 2
    attach_roofline(res, bench, Work(frf.data.nbytes, flops, f"the FRFs read once; s_o = Eᵀ H_o for {2 * order + 1} "
                                     "powers of ξ (complex GEMM) and the symmetric Σ_r Y_rᵀ Y_r of the reduced "
                                     "normal equations; the companion eigenvalues not counted"))
    attach_complete_floor(res, order, cores)
    return res


def eigen_rate() -> float:
    """Flop/s of faer's real eigenvalues (the companion step of ``lscf``,
    ``fbsfast._core.eigenvalues``) on one random ``EIG_N × EIG_N`` matrix,
    counted as ``10 n³`` (Hessenberg reduction and QR iteration, no
    vectors); best of 5 on one thread."""
    import time

    from fbsfast import _core

    a = np.random.default_rng(0).standard_normal((EIG_N, EIG_N))
    _core.eigenvalues(a)
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        _core.eigenvalues(a)
        best = min(best, time.perf_counter() - t0)
    return 10.0 * EIG_N**3 / best


def attach_complete_floor(res: CaseResult, order: int, cores: int) -> None:
    """The second, complete floor: the issue's floor (assembly at the GEMM
    rate, the FRFs read once) plus the companion eigenvalue problems of
    orders 1..``order`` (``Σ_n 10 (n m)³`` flops) at faer's rate on one
    ``EIG_N²`` matrix, spread over the cores (the orders run in parallel)."""
    rate = eigen_rate()
    eig_flops = sum(10.0 * (n * N_REF) ** 3 for n in range(1, order + 1))
    t_eig = eig_flops / rate / cores
    floor = res.limit["floor_seconds"] + t_eig
    fb = res.get(res.fbsfast_ref).measured.best
    res.limit.update({"eig_flops": eig_flops, "eig_Gflops": rate / 1e9, "eig_seconds": t_eig,
                      "complete_floor_seconds": floor, "fbsfast_over_complete_floor": fb / floor})
    res.targets.append(Target("fbsfast over the issue's floor (no eigenvalues)", res.limit["fbsfast_over_floor"], 2.0,
                              "x_max"))
    res.targets.append(Target("fbsfast over the complete floor (with the companion eigenvalues)", fb / floor, 2.0,
                              "x_max"))
    res.notes.append(f"complete floor: the floor above + {eig_flops / 1e9:.2f} Gflop of companion eigenvalues "
                     f"(orders 1-{order}, 10 (4n)³ each) at {rate / 1e9:.1f} Gflop/s (faer, one {EIG_N}x{EIG_N} "
                     f"matrix, one thread) on {cores} cores = {t_eig:.4f} s; in all {floor:.4f} s, fbsfast "
                     f"{fb / floor:.2f}x of it.")
