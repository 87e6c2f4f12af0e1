"""Hybrid models (fbsfast.hybrid): SEMM against pyFBS and a numpy
transcription of the published equations, on an FE model with a "measured"
modified model, weights, the leave-one-channel-out check, expansion, SEREP."""

from __future__ import annotations

import numpy as np
import peers
import pytest

import fbsfast
from fbsfast import hybrid, models

NX, NY = 5, 6                      # the lattice: 30 DoFs, DoF i·NY + j
N = NX * NY
LABELS = [f"{i}:+Z" for i in range(N)]
CH = [2, 5, 7, 11, 13, 17, 20, 23, 27]        # overlay channels (outputs)
IMP = [5, 11, 17, 23, 27, 1]                  # overlay impacts (inputs)


def _rel(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.abs(a - ref).max() / np.abs(ref).max())


@pytest.fixture(scope="module")
def fe():
    """The numerical lattice model and a "measured" one: two springs 30 % and
    20 % stiffer (on their diagonal ground terms and couplings) and 5 % more
    mass; 128 lines over its modes (5–300 Hz)."""
    M, C, K = models.lattice(NX, NY, seed=3)
    K2 = K.copy()
    for p, q, f in ((3, 4, 0.3), (14, 20, 0.2)):
        d = f * -K[p, q]
        K2[p, p] += d
        K2[q, q] += d
        K2[p, q] -= d
        K2[q, p] -= d
    K2 += np.diag(np.full(N, 0.004 * K[0, 0]))
    M2 = M * 1.05
    freq = np.linspace(5.0, 300.0, 128)
    Y = models.receptance(M, C, K, freq)
    Yx = models.receptance(M2, C, K2, freq)
    num = fbsfast.FRF(freq, Y, LABELS, LABELS)
    truth = fbsfast.FRF(freq, Yx, LABELS, LABELS)
    ov = truth.sel([LABELS[i] for i in CH], [LABELS[i] for i in IMP])
    model = fbsfast.MCKModel(M, K, C, dofs=LABELS)
    return {"num": num, "truth": truth, "ov": ov, "model": model, "freq": freq}


# ------------------------------------------------------------------ pyFBS
def _pyfbs_semm():
    pytest.importorskip("pandas", reason="pyFBS's semm needs pandas for its channel/impact tables")
    peers.require("pyfbs.expansion.semm", "pip install pyfbs==1.0.7 --no-deps")   # probed in a subprocess first
    try:
        from pyfbs.expansion.semm import semm
    except ImportError as exc:  # pragma: no cover - depends on the environment
        pytest.skip(f"pyFBS is not installed ({exc}): pip install pyfbs==1.0.7 --no-deps")
    return semm


def _table(labels, order):
    """A pyFBS channel/impact table for ``labels``: one position per DoF label
    (its index in ``order``), direction +Z."""
    import pandas as pd

    pos = [float(order.index(x)) for x in labels]
    return pd.DataFrame({"Position_1": pos, "Position_2": 0.0, "Position_3": 0.0,
                         "Direction_1": 0.0, "Direction_2": 0.0, "Direction_3": 1.0})


@pytest.mark.parametrize("kind", ["basic", "fully-extend"])
def test_semm_equals_pyfbs(fe, kind):
    psemm = _pyfbs_semm()
    ins = [x for x in LABELS[::-1] if x not in {LABELS[i] for i in (0, 3, 8, 14, 19, 25)}]
    num = fe["num"].sel(LABELS, ins)                           # inputs a reordered subset
    if kind == "basic":                                        # pyFBS's basic type inverts Y_rem: square
        ch = [LABELS[i] for i in (23, 5, 11, 17, 27, 1)]
        ov = fe["truth"].sel(ch, [LABELS[i] for i in (27, 11, 23, 5, 17, 1)])
    else:
        ov = fe["truth"].sel([LABELS[i] for i in CH[::-1]], [LABELS[i] for i in (27, 23, 17, 11, 29)])
    ref = psemm(num.data, ov.data, _table(num.outputs, LABELS), _table(num.inputs, LABELS),
                _table(ov.outputs, LABELS), _table(ov.inputs, LABELS), semm_type=kind)
    h = hybrid.semm(num, ov, kind=kind)
    assert h.outputs == num.outputs and h.inputs == num.inputs
    assert _rel(h.data, ref) < 1e-10
    assert _rel(hybrid.semm(num, ov, semm_type=kind).data, ref) < 1e-10   # pyFBS's argument name


def test_pyfbs_svd_type_is_plain_fully_extend(fe):
    """pyFBS 1.0.7: ``elif semm_type == "fully-extend" or "extended":`` is always true, so its
    'fully-extend-svd' ignores red_comp/red_eq (why the SVD type is tested against numpy below)."""
    psemm = _pyfbs_semm()
    num, ov = fe["num"], fe["ov"]
    args = (num.data, ov.data, _table(num.outputs, LABELS), _table(num.inputs, LABELS),
            _table(ov.outputs, LABELS), _table(ov.inputs, LABELS))
    plain = psemm(*args, semm_type="fully-extend")
    svd = psemm(*args, semm_type="fully-extend-svd", red_comp=3, red_eq=2)
    assert np.array_equal(plain, svd)
    ours = hybrid.semm(num, ov, kind="fully-extend-svd", red_comp=3, red_eq=2).data
    assert _rel(ours, plain) > 1e-3                                # fbsfast truncates


# ------------------------------------------------------------------ SVD type vs numpy
def _tpinv(a: np.ndarray, drop: int) -> np.ndarray:
    """Truncated pseudo-inverse per line: the ``drop`` smallest singular values left out."""
    u, s, vh = np.linalg.svd(a, full_matrices=False)
    k = s.shape[-1] - drop
    u, s, vh = u[..., :k], s[..., :k], vh[..., :k, :]
    return np.conj(np.swapaxes(vh, -1, -2)) @ (np.conj(np.swapaxes(u, -1, -2)) / s[..., :, None])


def _semm_svd_numpy(Y: np.ndarray, ob: list[int], ib: list[int], Yov: np.ndarray, rc: int, re: int) -> np.ndarray:
    """Klaassen et al. 2018, fully extended SEMM (eq. 31) with the compatibility
    operator Y_par[b_o, :] and the equilibrium operator Y_par[:, b_i] inverted by
    truncated SVDs: Y_par − Y_par C⁺ (Y_rem − Y_ov) E⁺ Y_par."""
    rem = Y[:, ob][:, :, ib]
    return Y - Y @ _tpinv(Y[:, ob, :], rc) @ (rem - Yov) @ _tpinv(Y[:, :, ib], re) @ Y


@pytest.mark.parametrize("rc,re", [(0, 0), (2, 0), (0, 3), (3, 2)])
def test_svd_type_equals_numpy_transcription(fe, rc, re):
    num, ov = fe["num"], fe["ov"]
    ref = _semm_svd_numpy(num.data, CH, IMP, ov.data, rc, re)
    h = hybrid.semm(num, ov, kind="fully-extend-svd", red_comp=rc, red_eq=re)
    assert _rel(h.data, ref) < 1e-10
    if rc == re == 0:
        assert _rel(h.data, hybrid.semm(num, ov).data) < 1e-12


def test_svd_truncation_bounds_are_checked(fe):
    with pytest.raises(ValueError, match="red_comp=10"):
        hybrid.semm(fe["num"], fe["ov"], kind="fully-extend-svd", red_comp=10)
    with pytest.raises(ValueError, match="red_eq=7"):
        hybrid.semm(fe["num"], fe["ov"], kind="fully-extend-svd", red_eq=7)
    with pytest.raises(ValueError, match="fully-extend-svd"):
        hybrid.semm(fe["num"], fe["ov"], kind="basic", red_comp=1)
    with pytest.raises(ValueError, match=">= 0"):
        hybrid.semm(fe["num"], fe["ov"], kind="fully-extend-svd", red_comp=-1)


# ------------------------------------------------------------------ FE: the hybrid is the better model
def test_fe_hybrid_reproduces_the_measurement_and_improves_elsewhere(fe):
    """The numerical lattice mixed with the modified one measured at 9 channels x 6
    impacts (fully extended). Measured on this fixture: at the overlay DoFs the
    hybrid equals the measurement to ~1e-14; at the 21 unmeasured outputs x the 6
    impacts the relative (Frobenius, over all lines) error against the modified
    model falls from 1.97 (numerical model: its resonances are shifted) to 0.022
    (hybrid), and over all 30 x 30 from 2.02 to 0.043. Basic SEMM on a square 6 x 6 overlay also reproduces it."""
    num, truth, ov = fe["num"], fe["truth"], fe["ov"]
    h = hybrid.semm(num, ov)
    assert _rel(h.sel(ov.outputs, ov.inputs).data, ov.data) < 1e-8
    other = [x for x in LABELS if x not in ov.outputs]

    def err(a: fbsfast.FRF, outs, ins) -> float:
        t = truth.sel(outs, ins).data
        return float(np.linalg.norm(a.sel(outs, ins).data - t) / np.linalg.norm(t))

    e_num, e_hyb = err(num, other, ov.inputs), err(h, other, ov.inputs)
    assert e_num > 1.5 and e_hyb < 0.05, (e_num, e_hyb)
    e_num_all, e_hyb_all = err(num, LABELS, LABELS), err(h, LABELS, LABELS)
    assert e_num_all > 1.5 and e_hyb_all < 0.1, (e_num_all, e_hyb_all)
    sq = truth.sel(ov.inputs, ov.inputs)
    hb = hybrid.semm(num, sq, kind="basic")
    assert _rel(hb.sel(sq.outputs, sq.inputs).data, sq.data) < 1e-8


def test_a_model_is_synthesised_on_the_overlay_lines(fe):
    model, ov = fe["model"], fe["ov"]
    h = hybrid.semm(model, ov)
    ref = hybrid.semm(model.frf(ov.freq), ov)
    assert h.outputs == tuple(LABELS) and _rel(h.data, ref.data) < 1e-12
    part = hybrid.semm(model, ov, outputs=LABELS[:4], inputs=[LABELS[0]])    # overlay DoFs are added
    assert part.outputs[:4] == tuple(LABELS[:4]) and set(ov.outputs) <= set(part.outputs)
    assert set(ov.inputs) <= set(part.inputs)


def test_the_hybrid_couples_in_an_assembly(fe):
    h = hybrid.semm(fe["num"], fe["ov"])
    Mb, Cb, Kb = models.chain(3)
    B = fbsfast.FRF(fe["freq"], models.receptance(Mb, Cb, Kb, fe["freq"]), ["b0:+Z", "b1:+Z", "b2:+Z"],
                    ["b0:+Z", "b1:+Z", "b2:+Z"])
    asm = fbsfast.Assembly().add("H", h).add("B", B).connect("H", ["7:+Z"], "B", ["b0:+Z"])
    out = asm.couple(["H/7:+Z", "B/b2:+Z"], ["H/7:+Z"], rtol=1e-14).data
    Bu = np.zeros((1, N + 3))
    Bu[0, 7], Bu[0, N] = 1.0, -1.0
    ref = fbsfast.lm_fbs([h.data, B.data], Bu, rtol=1e-14)[:, [7, N + 2]][:, :, [7]]
    assert _rel(out, ref) < 1e-10


# ------------------------------------------------------------------ weights
@pytest.mark.parametrize("kind", ["basic", "fully-extend", "fully-extend-svd"])
def test_constant_weights_are_the_unweighted_result_exactly(fe, kind):
    ov = fe["ov"] if kind != "basic" else fe["truth"].sel(fe["ov"].inputs, fe["ov"].inputs)
    kw = {"red_comp": 1} if kind == "fully-extend-svd" else {}
    plain = hybrid.semm(fe["num"], ov, kind=kind, **kw).data
    nf, nc = ov.n_lines, len(ov.outputs)
    per_line = np.repeat(np.linspace(0.5, 3.0, nf)[:, None], nc, axis=1)    # constant across channels
    for w in (np.full((nf, nc), 2.5), per_line, np.full(nc, 0.3)):
        assert np.array_equal(hybrid.semm(fe["num"], ov, kind=kind, weights=w, **kw).data, plain)


@pytest.mark.parametrize("kind", ["basic", "fully-extend"])
def test_a_zero_weight_removes_the_channel_on_its_lines(fe, kind):
    num = fe["num"]
    ov = fe["ov"] if kind != "basic" else fe["truth"].sel([LABELS[i] for i in (5, 11, 17, 23, 27, 1, 2)],
                                                          fe["ov"].inputs)
    j = 3
    bad = ov.data.copy()
    bad[:, j, :] *= 3.0                                             # a corrupted channel
    bad_ov = fbsfast.FRF(ov.freq, bad, ov.outputs, ov.inputs)
    lines = np.arange(ov.n_lines) % 3 == 0
    w = np.ones((ov.n_lines, len(ov.outputs)))
    w[lines, j] = 0.0
    hw = hybrid.semm(num, bad_ov, kind=kind, weights=w).data
    without = hybrid.semm(num, bad_ov.sel([c for k, c in enumerate(ov.outputs) if k != j]), kind=kind).data
    plain = hybrid.semm(num, bad_ov, kind=kind).data
    assert _rel(hw[lines], without[lines]) < 1e-10
    assert np.array_equal(hw[~lines], plain[~lines])              # uniform lines: exactly unweighted
    assert _rel(plain[lines], without[lines]) > 1e-2              # the channel did matter
    w[:] = 1.0
    w[5] = 0.0                                                      # no trust on line 5: the numerical model
    hz = hybrid.semm(num, bad_ov, kind=kind, weights=w).data
    assert np.array_equal(hz[5], num.data[5]) and np.array_equal(np.delete(hz, 5, 0), np.delete(plain, 5, 0))


def test_weights_of_every_line_scale_the_channel_fit(fe):
    """Non-uniform weights: the weighted least-squares compatibility (√W C)⁺ √W D."""
    num, ov = fe["num"], fe["ov"]
    rng = np.random.default_rng(0)
    w = rng.uniform(0.1, 2.0, (ov.n_lines, len(ov.outputs)))
    Y = num.data
    sw = np.sqrt(w)[:, :, None]
    rem = Y[:, CH][:, :, IMP]
    ref = Y - Y @ np.linalg.pinv(sw * Y[:, CH, :]) @ (sw * (rem - ov.data)) @ np.linalg.pinv(Y[:, :, IMP]) @ Y
    assert _rel(hybrid.semm(num, ov, weights=w).data, ref) < 1e-10


# ------------------------------------------------------------------ bad input
def test_bad_input_is_refused_naming_it(fe):
    num, ov = fe["num"], fe["ov"]
    stranger = fbsfast.FRF(ov.freq, ov.data, ["99:+Z", *ov.outputs[1:]], ov.inputs)
    with pytest.raises(ValueError, match=r"overlay output '99:\+Z'"):
        hybrid.semm(num, stranger)
    with pytest.raises(ValueError, match=r"overlay output '99:\+Z'"):
        hybrid.semm(fe["model"], stranger)
    imp_out = fbsfast.FRF(ov.freq, ov.data, ov.outputs, ["98:+Z", *ov.inputs[1:]])
    with pytest.raises(ValueError, match=r"overlay input '98:\+Z'"):
        hybrid.semm(num.sel(LABELS, LABELS[:20]), imp_out)
    nf, nc = ov.n_lines, len(ov.outputs)
    with pytest.raises(ValueError, match=r"weights must have shape .*\(128, 9\).*got \(128, 8\)"):
        hybrid.semm(num, ov, weights=np.ones((nf, nc - 1)))
    w = np.ones((nf, nc))
    w[4, 2] = -0.5
    with pytest.raises(ValueError, match=r"weights must be >= 0: line 4, channel '7:\+Z'"):
        hybrid.semm(num, ov, weights=w)
    w[4, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        hybrid.semm(num, ov, weights=w)
    with pytest.raises(ValueError, match="kind must be one of"):
        hybrid.semm(num, ov, kind="extend")
    other = fbsfast.FRF(ov.freq + 1.0, ov.data, ov.outputs, ov.inputs)
    with pytest.raises(ValueError):
        hybrid.semm(num, other)
    with pytest.raises(ValueError, match="mobility"):
        hybrid.semm(num, ov.to("mobility"))


# ------------------------------------------------------------------ consistency
def test_leave_one_channel_out_flags_the_bad_channel(fe):
    num, ov = fe["num"], fe["ov"]
    good = hybrid.consistency(num, ov)
    assert good.ok and good.coherence.shape == (len(ov.outputs),)
    assert np.all(good.coherence > 0.9) and np.all(good.frac > 0.9)
    bad = ov.data.copy()
    j = 4
    bad[:, j, :] *= -1.0                                               # a sensor mounted the wrong way round
    wrong = fbsfast.FRF(ov.freq, bad, ov.outputs, ov.inputs)
    rep = hybrid.consistency(num, wrong, threshold=0.9)
    # measured: 0.02 for the flipped channel; it spoils its neighbours' predictions too (0.49, 0.60, 0.84)
    assert rep.flagged[0] == ov.outputs[j] and rep.coherence[j] < 0.1 < 0.4 < np.delete(rep.coherence, j).min()
    assert rep.removed is None and "BAD" in rep.table() and ov.outputs[j] in repr(rep)
    it = hybrid.consistency(num, wrong, threshold=0.9, iterate=True)     # leave the worst out, check again
    assert it.flagged == it.removed == (ov.outputs[j],)
    assert np.array_equal(it.coherence, rep.coherence)                  # the values of the pass with all
    bad[:, j, :] *= -3.0                                                # 3x too sensitive
    it = hybrid.consistency(num, fbsfast.FRF(ov.freq, bad, ov.outputs, ov.inputs), iterate=True)
    assert it.flagged == (ov.outputs[j],)
    assert hybrid.consistency(num, ov, criterion="frac").ok


def test_leave_one_out_prediction_is_semm_without_the_channel(fe):
    num, ov = fe["num"], fe["ov"]
    for kind, kw in (("fully-extend", {}), ("fully-extend-svd", {"red_comp": 1, "red_eq": 1}), ("basic", {})):
        rep = hybrid.consistency(num, ov, kind=kind, **kw)
        for j in (0, 5):
            rest = ov.sel([c for k, c in enumerate(ov.outputs) if k != j])
            h = hybrid.semm(num, rest, kind=kind, **kw)
            assert _rel(rep.predicted.data[:, j, :], h.sel([ov.outputs[j]], ov.inputs).data[:, 0, :]) < 1e-10


# ------------------------------------------------------------------ expansion
def test_expand_is_the_hybrid_at_the_wanted_dofs(fe):
    num, ov = fe["num"], fe["ov"]
    want = [LABELS[i] for i in (0, 3, 9)]
    e = hybrid.expand(num, ov, want)
    assert e.outputs == tuple(want) and e.inputs == ov.inputs
    assert np.array_equal(e.data, hybrid.semm(num, ov).sel(want, ov.inputs).data)
    # computed on those rows only (by the core), basic SEMM too, a reversed label naming the same DoF
    flipped = [w.replace("+", "-") for w in want[:1]] + want[1:]
    b = hybrid.expand(num, ov, flipped, kind="basic")
    assert b.outputs == tuple(want)
    ref = hybrid.semm(num, ov, kind="basic").sel(want, ov.inputs).data
    assert np.max(np.abs(b.data - ref)) <= 1e-12 * np.max(np.abs(ref))
    with pytest.raises(TypeError, match="unexpected keyword"):
        hybrid.expand(num, ov, want, bogus=1)


def test_serep_recovers_shapes_in_the_model_space_and_equals_pyfbs(fe):
    M, C, K = models.lattice(NX, NY, seed=3)
    model = fbsfast.MCKModel(M, K, C, dofs=LABELS)
    modal = model.modal(4)
    phi = modal.shapes
    meas = [LABELS[i] for i in CH]
    rng = np.random.default_rng(1)
    coef = rng.standard_normal((4, 3))
    x = phi[CH] @ coef                                    # measured shapes inside the model space
    out, T = hybrid.serep(modal, meas, x, return_transform=True)
    assert out.dtype == float and T.shape == (N, len(CH))
    assert np.abs(out - phi @ coef).max() < 1e-10 * np.abs(phi).max()
    assert np.abs(T @ x - out).max() < 1e-12 * np.abs(out).max()
    same = hybrid.serep(phi, CH, x)                       # indices instead of labels
    assert np.abs(same - out).max() < 1e-14 * np.abs(out).max()
    pytest.importorskip("pandas", reason="pyFBS's serep needs pandas for its channel tables")
    peers.require("pyfbs.expansion.serep", "pip install pyfbs==1.0.7 --no-deps")   # probed in a subprocess first
    try:
        from pyfbs.expansion.serep import serep as pserep
    except ImportError as exc:  # pragma: no cover
        pytest.skip(f"pyFBS is not installed ({exc})")
    noisy = x + 0.05 * rng.standard_normal(x.shape)
    ref = pserep(phi, noisy, _table(LABELS, LABELS), _table(meas, LABELS))
    assert np.abs(hybrid.serep(modal, meas, noisy) - ref).max() < 1e-10 * np.abs(ref).max()
    with pytest.raises(ValueError, match="measured_shapes has 8 rows for 9"):
        hybrid.serep(modal, meas, x[:8])
    with pytest.raises(ValueError, match=r"unknown measured DoF '77:\+Z'"):
        hybrid.serep(modal, ["77:+Z"], x[:1])


def test_basic_semm_is_the_lm_fbs_coupling_of_parent_removed_and_overlay(fe):
    """Basic SEMM = LM-FBS of blockdiag(Y_par, −Y_rem, Y_ov) with u_par[b] = u_rem = u_ov (the paper's
    derivation), the parent's block of the coupled model."""
    num = fe["num"]
    b = IMP
    ov = fe["truth"].sel([LABELS[i] for i in b], [LABELS[i] for i in b])
    rem = num.data[:, b][:, :, b]
    nb = len(b)
    P = np.zeros((nb, N))
    P[np.arange(nb), b] = 1.0
    eye, zero = np.eye(nb), np.zeros((nb, nb))
    Bu = np.block([[P, -eye, zero], [np.zeros((nb, N)), eye, -eye]])
    coupled = fbsfast.lm_fbs([num.data, -rem, ov.data], Bu, rtol=1e-13)[:, :N, :N]
    assert _rel(hybrid.semm(num, ov, kind="basic").data, coupled) < 1e-10


def test_the_core_semm_names_bad_positions_and_weights():
    """A direct ``_core.semm`` caller gets errors naming the argument, never a panic."""
    from fbsfast import _core
    from fbsfast.data.options import SolveOptions

    rng = np.random.default_rng(3)
    Y = rng.standard_normal((4, 6, 5)) + 1j * rng.standard_normal((4, 6, 5))
    ov = Y[:, :3, :2].copy()
    idx = np.arange
    opts = SolveOptions()
    with pytest.raises(ValueError, match="channels"):
        _core.semm(Y, ov, np.array([0, 1, 9]), idx(2), idx(6), idx(5), "fully-extend", None, opts, opts)
    with pytest.raises(ValueError, match="overlay"):
        _core.semm(Y, ov[:, :2], idx(3), idx(2), idx(6), idx(5), "fully-extend", None, opts, opts)
    with pytest.raises(ValueError, match="weights"):
        _core.semm(Y, ov, idx(3), idx(2), idx(6), idx(5), "basic", -np.ones((4, 3)), opts, opts)
    with pytest.raises(ValueError, match="kind"):
        _core.semm(Y, ov, idx(3), idx(2), idx(6), idx(5), "extended", None, opts, opts)
    with pytest.raises(ValueError, match="root_weights must be C-contiguous"):
        _core.semm(Y, ov, idx(3), idx(2), idx(6), idx(5), "basic", np.ones((3, 4)).T, opts, opts)
    with pytest.raises(ValueError, match="out has shape"):
        _core.semm(Y, ov, idx(3), idx(2), idx(6), idx(5), "basic", None, opts, opts, np.zeros((4, 6, 4), complex))
    with pytest.raises(ValueError, match="C-contiguous"):
        _core.semm(Y, ov, idx(3), idx(2), idx(6), idx(5), "basic", None, opts, opts,
                   np.zeros((5, 6, 4), complex).transpose(2, 1, 0))
    bad = Y.copy()
    bad[2, 1, 1] = np.nan
    with pytest.raises(ValueError, match="line 2"):
        _core.semm(bad, ov, idx(3), idx(2), idx(6), idx(5), "fully-extend", None, opts, opts)
    # a NaN or Inf anywhere in Y names Y and its position, whichever part of the
    # model it feeds: the output covers Y (checked only where a line fails) or not
    for kind in ("fully-extend", "basic"):
        for pos, value in (((2, 1, 1), np.nan), ((3, 5, 4), np.inf), ((0, 4, 0), complex(0, -np.inf))):
            bad = Y.copy()
            bad[pos] = value
            for rows, cols in ((idx(6), idx(5)), (np.array([0, 2]), np.array([1])), (idx(6), np.array([4, 0]))):
                with pytest.raises(ValueError, match=rf"numerical.*line {pos[0]}.*row {pos[1]}.*col(umn)? {pos[2]}"):
                    _core.semm(bad, ov, idx(3), idx(2), rows, cols, kind, None, opts, opts)


@pytest.mark.parametrize("kind", ["basic", "fully-extend"])
def test_out_is_written_in_place_and_checked(fe, kind):
    """``out=`` gives the same hybrid model written into the caller's array (held by the result, no
    copy), for the whole model and for a subset (``expand``'s path); a wrong array is a clear error."""
    num, ov = fe["num"], fe["ov"]
    want = hybrid.semm(num, ov, kind=kind)
    out = np.full(want.data.shape, np.nan + 0j)
    got = hybrid.semm(num, ov, kind=kind, out=out)
    assert got.data is out and np.array_equal(out, want.data)
    again = hybrid.semm(num, ov, kind=kind, weights=np.full(len(ov.outputs), 2.0), out=out)
    assert np.array_equal(again.data, want.data)            # constant weights: the same, reused buffer
    for bad, err, match in ((np.zeros(want.data.shape), ValueError, "complex128"),
                            (np.zeros(want.data.shape[:2] + (3,), complex), ValueError, "shape"),
                            (np.zeros(want.data.shape[::-1], complex).transpose(2, 1, 0), ValueError,
                             "C-contiguous"),
                            (list(out), TypeError, "numpy array")):
        with pytest.raises(err, match=match):
            hybrid.semm(num, ov, kind=kind, out=bad)
    ro = np.zeros_like(out)
    ro.flags.writeable = False
    with pytest.raises(ValueError, match="writeable"):
        hybrid.semm(num, ov, kind=kind, out=ro)
    with pytest.raises(ValueError, match="shares memory"):
        hybrid.semm(num, ov, kind=kind, out=num.data)


# ------------------------------------------------------------------ issue 31 C3: scale
def _np_semm(Y, ov, ob, ib, kind):
    """numpy's SEMM (eqs. 21, 31) with LAPACK's pseudo-inverses."""
    D = Y[:, ob][:, :, ib] - ov
    if kind == "basic":
        R = np.linalg.pinv(Y[:, ob][:, :, ib])
        return Y - Y[:, :, ib] @ R @ D @ R @ Y[:, ob, :]
    return Y - Y @ np.linalg.pinv(Y[:, ob, :]) @ D @ np.linalg.pinv(Y[:, :, ib]) @ Y


def _graded(seed, shape):
    """Random FRFs with rows and columns graded over 6 decades and lines over 3 (an FRF's dynamic range)."""
    g = np.random.default_rng(seed)
    nf, no, ni = shape
    grade = (10.0 ** g.uniform(-6, 0, (1, no, 1)) * 10.0 ** g.uniform(-6, 0, (1, 1, ni))
             * 10.0 ** g.uniform(-3, 0, (nf, 1, 1)))
    return (g.standard_normal(shape) + 1j * g.standard_normal(shape)) * grade, g


@pytest.mark.parametrize("kind", ["fully-extend", "basic"])
@pytest.mark.parametrize("seed,shape,nbo,nbi", [(0, (8, 2, 2), 1, 1), (1, (8, 6, 3), 2, 2), (2, (8, 9, 12), 7, 5),
                                                (3, (8, 11, 9), 9, 1), (4, (8, 6, 5), 3, 2)])
def test_semm_is_invariant_under_scaling_the_data(kind, seed, shape, nbo, nbi):
    """Issue 31 C3: the core formed the operators as they are, so a line of
    entries around 1e-305 lost digits in the QR's squares or overflowed in
    the scaled-back 1/σ ("the SEMM correction overflowed"); each operator is
    now formed times a power of two near 1 with its right-hand side:
    ``semm(s·Y, s·Y_ov) = s·semm(Y, Y_ov)`` to rounding for s = 1e-300 … 1e300,
    as numpy gets it."""
    Y, g = _graded(seed, shape)
    ob, ib = np.arange(nbo), np.arange(nbi)
    ov = Y[:, :nbo, :nbi] * (1 + 0.1 * (g.standard_normal((8, nbo, nbi)) + 1j * g.standard_normal((8, nbo, nbi))))
    freq = np.arange(1, 9) * 10.0
    outs, ins = [f"o{i}:+Z" for i in range(shape[1])], [f"i{i}:+Z" for i in range(shape[2])]
    ref = _np_semm(Y, ov, ob, ib, kind)
    at_one = hybrid.semm(fbsfast.FRF(freq, Y, outs, ins, layout="pyfbs"),
                         fbsfast.FRF(freq, ov, outs[:nbo], ins[:nbi], layout="pyfbs"), kind=kind).data
    tol = max(100 * _rel(at_one, ref), 1e-12)       # the conditioning of the graded operators, as at scale 1
    for s in (1e-300, 1e-295, 1e-200, 1e-120, 1e120, 1e200, 1e290, 1e300):
        got = hybrid.semm(fbsfast.FRF(freq, Y * s, outs, ins, layout="pyfbs"),
                          fbsfast.FRF(freq, ov * s, outs[:nbo], ins[:nbi], layout="pyfbs"), kind=kind).data
        assert np.all(np.isfinite(got))
        assert _rel(got / s, ref) < tol, (s, _rel(got / s, ref), tol)
        # numpy on the same scaled data agrees where it is finite (its products of subnormals are not always)
        with np.errstate(all="ignore"):
            npx = _np_semm(Y * s, ov * s, ob, ib, kind)
        if np.all(np.isfinite(npx)):
            assert _rel(got, npx) < tol


def test_serep_and_consistency_are_invariant_under_scaling(fe):
    """Issue 31 C3: the consistency criteria are ratios of squares (the
    coherence was NaN at 1e300 and 1 — "consistent" — where the squares
    underflowed at 1e-300): formed on scaled values; SEREP through the kernel."""
    ov = fe["ov"].data.copy()
    ov[:, 2] *= -1.0                               # a channel mounted the wrong way round
    labels_o = [LABELS[i] for i in CH]
    labels_i = [LABELS[i] for i in IMP]
    freq = fe["freq"]
    Y = fe["num"].data
    phi = np.linalg.svd(Y[40])[0][:, :4]
    base = hybrid.consistency(fe["num"], fbsfast.FRF(freq, ov, labels_o, labels_i))
    sh = hybrid.serep(phi, CH, phi[CH])
    for s in (1e-300, 1e-150, 1e150, 1e300):
        r = hybrid.consistency(fbsfast.FRF(freq, Y * s, LABELS, LABELS), fbsfast.FRF(freq, ov * s, labels_o, labels_i))
        assert np.all(np.isfinite(r.coherence)) and np.all(np.isfinite(r.frac))
        assert _rel(r.coherence, base.coherence) < 1e-10 and _rel(r.frac, base.frac) < 1e-10
        assert r.flagged == base.flagged
        assert _rel(r.predicted.data / s, base.predicted.data) < 1e-9
        assert _rel(hybrid.serep(phi * s, CH, phi[CH] * s) / s, sh) < 1e-12
    with pytest.raises(ValueError, match="threshold must be in"):
        hybrid.consistency(fe["num"], fe["ov"], threshold=0.5j)
    # shapes and measurement at different scales (found by the fuzz suite: Φ_m⁺ Φ_x underflowed to 0)
    assert _rel(hybrid.serep(phi * 1e40, CH, phi[CH] * 1e-300) / 1e-300, sh) < 1e-12
    with pytest.raises(ValueError, match="weights must be a real array"):
        hybrid.semm(fe["num"], fe["ov"], weights=np.full(len(CH), 1j))
