"""fbsfast.tpa against independent numpy references on synthetic data:
the per-line inversions (pinv, Tikhonov by its normal equations, TSVD), the
parameter choices (brute-force GCV, a finite-difference L-curve, the
discrepancy residual), the CSD form, predictions, contributions, virtual
points and bad input."""

import numpy as np
import pytest

import fbsfast
from fbsfast import FRF, Operating, tpa


def _complex(rng, *shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def _problem(seed=0, nl=24, m=18, n=6, c=4, decay=0.0):
    """A labelled transfer stack H (singular values decaying by ``decay``
    decades across each line), exact forces and consistent responses."""
    rng = np.random.default_rng(seed)
    H = _complex(rng, nl, m, n)
    if decay:
        U, s, Vh = np.linalg.svd(H, full_matrices=False)
        H = (U * (s * np.logspace(0, -decay, n))[:, None, :]) @ Vh
    f = _complex(rng, nl, n, c)
    u = H @ f
    freq = np.linspace(10.0, 200.0, nl)
    outs = [f"R{i}:+Z" for i in range(m)]
    ins = [f"B{j}:+{'XYZ'[j % 3]}" for j in range(n)]
    return freq, H, f, u, outs, ins, rng


def _rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


def test_pinv_is_numpys_per_line():
    freq, H, f, u, outs, ins, rng = _problem()
    noisy = u + 0.05 * _complex(rng, *u.shape)
    F = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs))
    assert _rel(F.values, np.linalg.pinv(H) @ noisy) < 1e-12
    assert F.labels == tuple(ins) and F.kind == "blocked" and F.data.quantity == "force"
    assert np.all(F.info.rank == H.shape[2])
    # well-conditioned lines are certified and solved by a QR alone: a 1-norm
    # estimate within the bound ‖·‖₂ ≤ √n ‖·‖₁ of the 2-norm condition
    assert (F.info.solver == "qr").all()
    k2, n = np.linalg.cond(H), H.shape[2]
    assert np.all(F.info.cond >= k2 / n / 10) and np.all(F.info.cond <= k2 * n)
    # TSVD keeping every singular value is the same answer: by the Gram
    # eigen-decomposition here (well-conditioned: certified to 1e-8), with the
    # 2-norm condition
    T = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs), rank=n)
    assert _rel(T.values, F.values) < 1e-8 and (T.info.solver == "evd").all()
    assert np.allclose(T.info.cond, k2, rtol=1e-8)


def test_consistent_data_gives_the_forces_back():
    freq, H, f, u, outs, ins, _ = _problem(decay=3)
    F = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, u, outs))
    assert _rel(F.values, f) < 1e-10


def test_tikhonov_is_the_normal_equations_solution():
    freq, H, f, u, outs, ins, rng = _problem(decay=4)
    noisy = u + 1e-3 * _complex(rng, *u.shape)
    lam = np.linspace(1e-3, 1e-1, freq.size)
    F = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs), lam=lam)
    # min ‖Hf − u‖² + λ²‖f‖² as the least-squares problem [H; λI] f = [u; 0] (the normal
    # equations square the condition number: not a reference to 1e-10)
    n = H.shape[2]
    ref = np.stack([np.linalg.lstsq(np.vstack([H[k], lam[k] * np.eye(n)]),
                                    np.vstack([noisy[k], np.zeros((n, u.shape[2]))]), rcond=None)[0]
                    for k in range(freq.size)])
    assert _rel(F.values, ref) < 1e-10
    assert np.allclose(F.info.parameter, lam)
    # its residual and norm as reported
    assert np.allclose(F.info.residual, np.linalg.norm(H @ ref - noisy, axis=(1, 2)), rtol=1e-8)
    assert np.allclose(F.info.norm, np.linalg.norm(ref, axis=(1, 2)), rtol=1e-8)


def test_tsvd_keeps_the_largest_singular_values():
    freq, H, f, u, outs, ins, rng = _problem(decay=4)
    noisy = u + 1e-3 * _complex(rng, *u.shape)
    F = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs), rank=3)
    U, s, Vh = np.linalg.svd(H, full_matrices=False)
    ref = Vh[:, :3].conj().transpose(0, 2, 1) @ ((U[:, :, :3].conj().transpose(0, 2, 1) @ noisy) / s[:, :3, None])
    assert _rel(F.values, ref) < 1e-10
    assert np.all(F.info.rank == 3)


def _tikhonov_grid(s):
    """The per-line search grid (documented in fbsfast_core::regularisation)."""
    lo = max(s[-1] * 1e-4, 16 * np.finfo(float).eps * s[0])
    return np.geomspace(lo, s[0], 200)


def _gcv_numpy(Hk, uk, lam):
    """GCV from the influence matrix, formed explicitly."""
    m, n = Hk.shape
    A = Hk @ np.linalg.solve(Hk.conj().T @ Hk + lam**2 * np.eye(n), Hk.conj().T)
    r = (np.eye(m) - A) @ uk
    return np.linalg.norm(r) ** 2 / np.trace(np.eye(m) - A).real ** 2


def test_gcv_chooses_the_brute_force_minimum():
    freq, H, f, u, outs, ins, rng = _problem(decay=5, nl=6)
    noisy = u + 1e-3 * np.abs(u).mean() * _complex(rng, *u.shape)
    F = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs), method="tikhonov", choice="gcv")
    for k in range(freq.size):
        s = np.linalg.svd(H[k], compute_uv=False)
        grid = _tikhonov_grid(s)
        g = [_gcv_numpy(H[k], noisy[k], lam) for lam in grid]
        assert F.info.parameter[k] == pytest.approx(grid[int(np.argmin(g))], rel=1e-9)
    # TSVD: the rank of least GCV, by brute force
    T = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs), method="tsvd")
    m = H.shape[1]
    for k in range(freq.size):
        U, s, Vh = np.linalg.svd(H[k], full_matrices=False)
        g = []
        for r in range(1, H.shape[2] + 1):
            res = noisy[k] - U[:, :r] @ (U[:, :r].conj().T @ noisy[k])
            g.append(np.linalg.norm(res) ** 2 / (m - r) ** 2)
        assert T.info.rank[k] == int(np.argmin(g)) + 1


def test_lcurve_corner_agrees_with_a_finite_difference_curvature():
    freq, H, f, u, outs, ins, rng = _problem(decay=6, nl=4, m=40, n=12, c=3)
    noisy = u + 1e-3 * np.abs(u).mean() * _complex(rng, *u.shape)
    F = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs), method="tikhonov",
                           choice="lcurve")
    for k in range(freq.size):
        U, s, Vh = np.linalg.svd(H[k], full_matrices=False)
        # Hansen's range: below σ_min the curve is flat and its curvature noise
        lam = np.geomspace(s[-1], s[0], 4001)
        beta2 = np.sum(np.abs(U.conj().T @ noisy[k]) ** 2, axis=1)
        out = np.linalg.norm(noisy[k]) ** 2 - beta2.sum()
        phi = s[None] ** 2 / (s[None] ** 2 + lam[:, None] ** 2)
        rho = 0.5 * np.log(out + ((1 - phi) ** 2 * beta2).sum(1))
        eta = 0.5 * np.log((phi**2 * beta2 / s**2).sum(1))
        t = np.log(lam)
        x1, y1 = np.gradient(rho, t), np.gradient(eta, t)
        x2, y2 = np.gradient(x1, t), np.gradient(y1, t)
        kappa = (x1 * y2 - x2 * y1) / (x1**2 + y1**2) ** 1.5
        best = lam[int(np.argmax(kappa[5:-5])) + 5]
        # the core searches 200 points: within a grid step of the fine search
        assert abs(np.log(F.info.parameter[k] / best)) < 2 * np.log(s[0] / (s[-1] * 1e-4)) / 199, (k, best)


def test_discrepancy_meets_the_noise_level():
    freq, H, f, u, outs, ins, rng = _problem(decay=5)
    noise = 1e-3
    noisy = u + noise * _complex(rng, *u.shape) / np.sqrt(2)
    for method in ("tikhonov", "tsvd"):
        F = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs), method=method,
                               choice="discrepancy", noise=noise)
        target = noise * np.sqrt(H.shape[1] * u.shape[2])
        res = np.linalg.norm(np.einsum("kij,kjc->kic", H, F.values) - noisy, axis=(1, 2))
        assert np.allclose(res, F.info.residual, rtol=1e-8)
        if method == "tikhonov":  # residual on the target where the least-squares residual is below it
            # criterion = residual − target; a line whose least-squares residual already
            # exceeds the target gets the least regularisation searched
            reach = F.info.criterion <= 1e-8 * target
            assert reach.sum() >= freq.size // 2
            assert np.allclose(res[reach], target, rtol=1e-6)
            assert np.all(res[~reach] > target)
        else:  # the smallest rank within the target (all of them where none is)
            within = F.info.rank < H.shape[2]
            assert within.sum() >= freq.size // 2
            assert np.all(res[within] <= target * (1 + 1e-9))


def test_band_choice_shares_the_parameter_and_minimises_the_band_gcv():
    freq, H, f, u, outs, ins, rng = _problem(decay=5, nl=12)
    noisy = u + 1e-3 * np.abs(u).mean() * _complex(rng, *u.shape)
    F = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs), method="tikhonov", bands=4)
    ratio = F.info.parameter / F.info.sigma_max
    assert np.array_equal(F.info.bands, np.arange(12) // 4)
    grid = np.geomspace(1e-10, 1.0, 200)
    for b in range(3):
        lines = range(4 * b, 4 * b + 4)
        assert np.ptp(ratio[list(lines)]) < 1e-12 * ratio[4 * b]
        total = [sum(_gcv_numpy(H[k], noisy[k], t * np.linalg.norm(H[k], 2)) for k in lines) for t in grid]
        assert ratio[4 * b] == pytest.approx(grid[int(np.argmin(total))], rel=1e-9)
    T = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs), method="tsvd",
                           bands=[0.0, 100.0, 300.0])
    b = F.info.bands if False else (freq > 100.0).astype(int)
    for j in (0, 1):
        assert np.ptp(T.info.rank[b == j]) == 0


def test_csd_form_is_x_s_xh_and_hermitian():
    freq, H, f, u, outs, ins, rng = _problem()
    S = Operating(freq, u + 0.1 * _complex(rng, *u.shape), outs).to_csd()
    F = tpa.blocked_forces(FRF(freq, H, outs, ins), S)
    P = np.linalg.pinv(H)
    ref = P @ S.data @ P.conj().transpose(0, 2, 1)
    assert F.data.is_csd and _rel(F.values, ref) < 1e-10
    assert np.array_equal(F.values, F.values.conj().transpose(0, 2, 1))
    assert np.linalg.eigvalsh(F.values).min() > -1e-12 * np.abs(F.values).max()
    lam = 0.3
    T = tpa.blocked_forces(FRF(freq, H, outs, ins), S, lam=lam)
    Hh = H.conj().transpose(0, 2, 1)
    X = np.linalg.solve(Hh @ H + lam**2 * np.eye(H.shape[2]), Hh)
    assert _rel(T.values, X @ S.data @ X.conj().transpose(0, 2, 1)) < 1e-10
    # prediction S_tt = Y S_ff Yᴴ
    Yt = _complex(rng, freq.size, 3, H.shape[2])
    tgt = FRF(freq, Yt, ["T0:+X", "T1:+X", "T2:+X"], ins)
    St = F.predict(tgt)
    assert _rel(St.data, Yt @ F.values @ Yt.conj().transpose(0, 2, 1)) < 1e-12 and St.is_csd
    assert np.linalg.eigvalsh(St.data).min() > -1e-12 * np.abs(St.data).max()


def test_prediction_validation_and_contributions():
    freq, H, f, u, outs, ins, rng = _problem(m=22)
    Y = FRF(freq, H, outs, ins)
    op = Operating(freq, u, outs)
    F = tpa.blocked_forces(Y, op, validation=outs[-4:])
    assert F.indicators == tuple(outs[:-4])
    v = F.validation
    assert v.channels == tuple(outs[-4:])
    assert np.abs(v.error_db).max() < 1e-8 and np.all(v.consistency > 1 - 1e-12) and v.relative_error.max() < 1e-10
    err, centres = v.band_error_db([10.0, 100.0, 200.0])
    assert err.shape == (2, 4) and np.abs(err).max() < 1e-8
    # a wrong force set fails the validation visibly
    bad = tpa.blocked_forces(Y, Operating(freq, u * np.exp(1j * rng.uniform(0, 6, u.shape)), outs),
                             validation=outs[-4:])
    assert np.median(bad.validation.consistency) < 0.9
    c = F.contributions(Y, outs[:2])
    assert np.allclose(c.total(), u[:, :2], rtol=1e-10, atol=1e-12 * np.abs(u).max())
    rank = c.ranking(outs[0])
    assert len(rank) == len(ins) and abs(sum(x[1] for x in rank) - 1) < 1e-12
    assert [x[1] for x in rank] == sorted((x[1] for x in rank), reverse=True)
    by_node = c.ranking(0, by="group", band=(10.0, 100.0))
    assert {x[0] for x in by_node} == {x.rsplit(":", 1)[0] for x in ins}
    # CSD contributions: partial auto-spectra summing to the target's
    Fs = tpa.blocked_forces(Y, op.to_csd())
    cs = Fs.contributions(Y, outs[:3])
    pred = Fs.predict(Y, outs[:3])
    assert np.allclose(cs.total(), pred.auto(), rtol=1e-10)


def test_forces_at_virtual_points():
    """Forces identified at virtual points whose translations span each
    connection point (rotated axes): the rotated exact forces."""
    freq, H, f, u, outs, ins, rng = _problem(n=6)
    ins = ["P0:+X", "P0:+Y", "P0:+Z", "P1:+X", "P1:+Y", "P1:+Z"]
    Y = FRF(freq, H, outs, ins)
    pos = {"P0": (0.0, 0.0, 0.0), "P1": (1.0, 0.2, 0.0)}
    table = []
    for lab in ins:
        d = np.eye(3)["XYZ".index(lab[-1])]
        row = {"Name": lab, "Grouping": lab[:2]}
        row.update({f"Position_{i + 1}": pos[lab[:2]][i] for i in range(3)})
        row.update({f"Direction_{i + 1}": d[i] for i in range(3)})
        table.append(row)
    c, s = np.cos(0.4), np.sin(0.4)
    axes = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    points = [fbsfast.VirtualPoint(p, pos[p], axes=axes, group=p, dofs=("X", "Y", "Z")) for p in pos]
    vpt = fbsfast.VPT(table, table, points)
    F = tpa.blocked_forces(Y, Operating(freq, u, outs), vpt=vpt)
    assert F.labels == tuple(vpt.input_labels)
    # f_b = T_fᵀ... the VP forces map back onto the channel forces exactly
    Tf = np.zeros((6, 6))
    for j, p in enumerate(pos):
        Tf[3 * j:3 * j + 3, 3 * j:3 * j + 3] = vpt.Tf[p]
    back = np.einsum("ij,kjc->kic", Tf, F.values)
    assert _rel(back, f) < 1e-10


def test_free_velocity_is_the_square_solve():
    freq, H, f, u, outs, ins, rng = _problem(m=6, n=6)
    Ys = FRF(freq, H, ins, ins)
    ufree = Operating(freq, H @ f, ins)
    F = tpa.free_velocity(Ys, ufree)
    assert _rel(F.values, np.linalg.solve(H, H @ f)) < 1e-10


def test_interface_and_pseudo_forces_are_the_same_kernel():
    freq, H, f, u, outs, ins, rng = _problem()
    Y = FRF(freq, H, outs, ins)
    g = tpa.interface_forces(Y, Operating(freq, u, outs))
    p = tpa.pseudo_forces(Y, Operating(freq, u, outs), points=ins[:4], method="tsvd", rank=4)
    assert g.kind == "interface" and p.kind == "pseudo" and p.labels == tuple(ins[:4])
    assert _rel(g.values, f) < 1e-10


@pytest.mark.parametrize("case, match", [
    ("few", "under-determined"),
    ("label", r"unknown output 'nope:\+X'"),
    ("lines", "frequency lines differ"),
    ("both", "not both"),
    ("fixed", "choice='fixed' needs lam"),
    ("noise", "needs the noise level"),
    ("quantity", "the responses are velocity but the FRF is a receptance"),
    ("overlap", "left out of the inversion"),
    ("pinv-choice", "no parameter to choose"),
])
def test_bad_input_is_named(case, match):
    freq, H, f, u, outs, ins, rng = _problem()
    Y = FRF(freq, H, outs, ins)
    op = Operating(freq, u, outs)
    with pytest.raises(ValueError, match=match):
        if case == "few":
            tpa.blocked_forces(Y, op, indicators=outs[:4])
        elif case == "label":
            tpa.blocked_forces(Y, op, indicators=outs[:10] + ["nope:+X"])
        elif case == "lines":
            tpa.blocked_forces(Y, Operating(freq[:-1], u[:-1], outs))
        elif case == "both":
            tpa.blocked_forces(Y, op, lam=1.0, rank=2)
        elif case == "fixed":
            tpa.blocked_forces(Y, op, method="tikhonov", choice="fixed")
        elif case == "noise":
            tpa.blocked_forces(Y, op, method="tikhonov", choice="discrepancy")
        elif case == "quantity":
            tpa.blocked_forces(Y, Operating(freq, u, outs, quantity="velocity"))
        elif case == "overlap":
            tpa.blocked_forces(Y, op, indicators=outs, validation=outs[:2])
        elif case == "pinv-choice":
            tpa.blocked_forces(Y, op, choice="gcv")


def test_nonfinite_and_non_hermitian_input_are_refused():
    freq, H, f, u, outs, ins, rng = _problem()
    bad = u.copy()
    bad[3, 5, 1] = np.nan
    with pytest.raises(ValueError, match=r"line 3 .*channel 'R5:\+Z'"):
        Operating(freq, bad, outs)
    S = Operating(freq, u, outs).to_csd().data.copy()
    S[2, 0, 1] += 1.0
    with pytest.raises(ValueError, match="not Hermitian at line 2"):
        Operating.csd(freq, S, outs)
    # arrays that bypass the checks still meet the core's
    raw = Operating.from_validated(freq, bad, tuple(outs), ("a", "b", "c", "d"), "spectra", "displacement")
    with pytest.raises(fbsfast.NonFiniteError, match="responses"):
        tpa.blocked_forces(FRF(freq, H, outs, ins), raw)
    Hn = H.copy()
    Hn[4, 0, 0] = np.inf
    with pytest.raises(ValueError, match="not finite|NaN or Inf|non-finite"):
        tpa.blocked_forces(FRF(freq, Hn, outs, ins), Operating(freq, u, outs))


def test_regularisation_options_are_validated_once():
    with pytest.raises(ValueError, match="method must be one of"):
        tpa.Regularisation(method="ridge")
    with pytest.raises(ValueError, match="grid_points"):
        tpa.Regularisation(method="tikhonov", grid_points=1)
    with pytest.raises(ValueError, match="bands"):
        tpa.Regularisation(method="tikhonov", bands=[3.0, 1.0])
    with pytest.raises(ValueError, match="options must be an fbsfast.tpa.Regularisation"):
        fbsfast._core.identify_forces(np.zeros((1, 2, 1), complex), np.zeros((1, 2, 1), complex), False, object())


def test_inputs_are_not_modified():
    freq, H, f, u, outs, ins, rng = _problem(decay=3)
    H0, u0 = H.copy(), u.copy()
    Y, op = FRF(freq, H, outs, ins), Operating(freq, u, outs)
    tpa.blocked_forces(Y, op, method="tikhonov", validation=outs[-2:])
    tpa.blocked_forces(Y, op.to_csd(), method="tsvd", bands=6)
    assert np.array_equal(Y.data, H0) and np.array_equal(op.data, u0)


def test_automatic_choice_is_no_worse_than_the_best_fixed_rank():
    """With 1 % noise, GCV and the L-curve per line predict validation
    channels no worse than the best single rank over all lines (exhaustive)."""
    freq, H, f, u, outs, ins, rng = _problem(seed=3, nl=64, m=40, n=12, c=6, decay=6)
    noisy = u * (1 + 0.01 * _complex(rng, *u.shape) / np.sqrt(2))
    Y = FRF(freq, H, outs, ins)
    op = Operating(freq, noisy, outs)
    truth = Operating(freq, u, outs)
    val = outs[-6:]

    def err_db(F):
        p = F.predict(Y, val).auto()
        return float(np.median(np.abs(10 * np.log10(p / truth.sel(val).auto()))))

    fixed = [err_db(tpa.blocked_forces(Y, op, validation=val, rank=r)) for r in range(1, 13)]
    auto = {c: err_db(tpa.blocked_forces(Y, op, validation=val, method="tikhonov", choice=c))
            for c in ("gcv", "lcurve")}
    best = min(fixed)
    for c, e in auto.items():
        assert e <= best * 1.05 + 1e-3, (c, e, best, fixed)


def test_gram_form_is_certified_against_the_svd_form():
    """Tikhonov over a range of λ: each line by the Gram eigen-decomposition
    where its bound allows, by SVD elsewhere; every line within 1e-8 of the
    stable reference (augmented least squares)."""
    freq, H, f, u, outs, ins, rng = _problem(seed=5, nl=40, decay=7)
    noisy = u + 1e-4 * _complex(rng, *u.shape)
    s1 = np.linalg.norm(H, 2, axis=(1, 2))
    lam = s1 * np.geomspace(1e-6, 1e-1, freq.size)
    F = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs), lam=lam)
    assert {"evd", "svd"} <= set(F.info.solver)
    n = H.shape[2]
    for k in range(freq.size):
        ref = np.linalg.lstsq(np.vstack([H[k], lam[k] * np.eye(n)]), np.vstack([noisy[k], np.zeros((n, u.shape[2]))]),
                              rcond=None)[0]
        assert _rel(F.values[k], ref) < 1e-8, (k, F.info.solver[k])


@pytest.mark.parametrize("power", [-400, 400])
def test_lines_far_from_one_are_scaled_not_lost(power):
    """FRFs of 2^±400 (≈ 1e±120, outside 1e±100 where the core scales a
    line; their fourth powers leave the double range): every solver
    (QR, Gram, SVD) gives the scaled answer of the unscaled problem."""
    freq, H, f, u, outs, ins, rng = _problem(decay=3)
    noisy = u + 1e-3 * _complex(rng, *u.shape)
    g = 2.0**power
    Y, Ys = FRF(freq, H, outs, ins), FRF(freq, H * g, outs, ins)
    for op in (Operating(freq, noisy, outs), Operating(freq, noisy, outs).to_csd()):
        for kw, kws in (({}, {}), ({"lam": 0.05}, {"lam": 0.05 * g}), ({"lam": 1e-5}, {"lam": 1e-5 * g}),
                        ({"method": "tikhonov"}, {"method": "tikhonov"})):
            a = tpa.blocked_forces(Y, op, **kw)
            b = tpa.blocked_forces(Ys, op, **kws)
            assert np.all(np.isfinite(b.values))
            assert _rel(b.values * 2.0 ** (2 * power if op.is_csd else power), a.values) < 1e-9, (kw, op.kind, set(b.info.solver))
            if "method" in kw:  # the chosen λ scales with H
                assert np.allclose(b.info.parameter / g, a.info.parameter, rtol=1e-6)


@pytest.mark.parametrize("decay", [2, 6, 9, 14])
def test_pinv_across_conditioning_follows_numpy(decay):
    """CholeskyQR2 (κ ≲ 1e4), Householder QR (up to ~1e11) and the SVD (beyond,
    or where numpy's rcond cuts) all give numpy's pinv answer to its own
    rounding, κ ε."""
    freq, H, f, u, outs, ins, rng = _problem(seed=decay, decay=decay)
    noisy = u + 1e-6 * _complex(rng, *u.shape)
    F = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs))
    ref = np.linalg.pinv(H) @ noisy
    kappa = 10.0**decay
    assert _rel(F.values, ref) < max(1e-12, 1e3 * kappa * np.finfo(float).eps), set(F.info.solver)
    assert set(F.info.solver) == ({"qr"} if decay < 11 else {"svd"})


def test_the_core_refuses_a_non_finite_parameter():
    """A direct `_core` caller cannot pass a NaN λ (the API checks it first)."""
    freq, H, f, u, outs, ins, rng = _problem()
    reg = tpa.Regularisation(method="tikhonov", choice="fixed")
    lam = np.full(freq.size, 0.1)
    lam[3] = np.nan
    with pytest.raises(ValueError, match="line 3"):
        fbsfast._core.identify_forces(H, u, False, reg, lam)


# ---------------------------------------------------------------------------
# one home for the regularisation choice: per line and per band in the core
# ---------------------------------------------------------------------------

def _band_reference(H, u, band, method, choice, target=None, n_grid=200, t_min=1e-10):
    """The band choice in numpy (Hansen's formulas on each line's SVD): the
    per-line parameter each band's criterion picks — GCV summed over the
    band's lines, the discrepancy and the L-curve (largest Menger curvature)
    of the band's summed curves; a TSVD's L-curve is the rank above the
    Tikhonov corner's λ."""
    U, s, Vh = np.linalg.svd(H, full_matrices=False)
    beta = np.conj(np.swapaxes(U, 1, 2)) @ u
    p = np.sum(np.abs(beta) ** 2, axis=2)                         # (nl, k)
    outside = np.maximum(np.sum(np.abs(u) ** 2, axis=(1, 2)) - p.sum(axis=1), 0.0)
    nl, m, k = H.shape[0], H.shape[1], s.shape[1]
    tikh = method == "tikhonov" or choice == "lcurve"
    if tikh:
        t = np.geomspace(t_min, 1.0, n_grid)
        lam = t[None, :, None] * s[:, :1, None]                     # (nl, g, 1)
        phi = s[:, None, :] ** 2 / (s[:, None, :] ** 2 + lam ** 2)  # (nl, g, k)
    else:
        phi = (np.arange(k)[None, None, :] < np.arange(1, k + 1)[None, :, None]).astype(float)
        phi = np.broadcast_to(phi, (nl, k, k))
    rho2 = outside[:, None] + np.sum((1 - phi) ** 2 * p[:, None, :], axis=2)
    eta2 = np.sum(phi ** 2 * (p / s ** 2)[:, None, :], axis=2)
    dof = phi.sum(axis=2)
    nb = band.max() + 1

    def total(a):
        return np.array([a[band == b].sum(axis=0) for b in range(nb)])

    if choice == "gcv":
        j = np.argmin(total(rho2 / (m - dof) ** 2), axis=1)
    elif choice == "discrepancy":
        ok = total(rho2) <= total(target[:, None] ** 2)
        j = np.array([(np.flatnonzero(o)[-1] if tikh else np.flatnonzero(o)[0]) if o.any() else (0 if tikh else ok.shape[1] - 1)
                      for o in ok])
    else:
        x, y = 0.5 * np.log(total(rho2)), 0.5 * np.log(total(eta2))
        j = []
        for xb, yb in zip(x, y):
            a, b_, c = np.s_[:-2], np.s_[1:-1], np.s_[2:]
            cross = (xb[b_] - xb[a]) * (yb[c] - yb[b_]) - (yb[b_] - yb[a]) * (xb[c] - xb[b_])
            l0, l1 = np.hypot(xb[b_] - xb[a], yb[b_] - yb[a]), np.hypot(xb[c] - xb[b_], yb[c] - yb[b_])
            d = l0 * l1 * np.hypot(xb[c] - xb[a], yb[c] - yb[a])
            floor = 1e-6 * max(np.ptp(xb), np.ptp(yb))      # nearly coinciding points: rounding, not a corner
            kappa = np.where((l0 > floor) & (l1 > floor) & (d > 0), 2 * cross / np.where(d > 0, d, 1), -np.inf)
            j.append(int(np.argmax(kappa)) + 1)
        j = np.array(j)
    if tikh:
        lam_line = t[j[band]] * s[:, 0]
        if method == "tikhonov":
            return lam_line
        return np.clip(np.sum(s > lam_line[:, None], axis=1), 1, k)   # the rank above the corner's λ
    return (j[band] + 1).astype(float)


@pytest.mark.parametrize("method, choice", [("tikhonov", "gcv"), ("tikhonov", "lcurve"), ("tikhonov", "discrepancy"),
                                            ("tsvd", "gcv"), ("tsvd", "lcurve"), ("tsvd", "discrepancy")])
def test_a_band_choice_is_made_in_the_core_as_numpy_makes_it(method, choice):
    """``bands=`` in one core call: each band's parameter equals the numpy
    reduction of its lines' curves, and the forces equal a fixed-parameter
    solve with it. A TSVD's L-curve takes the rank above the Tikhonov
    corner's λ per band as it does per line (it took the corner of the
    discrete TSVD curve per band before)."""
    freq, H, f, u, outs, ins, rng = _problem(nl=24, m=12, n=6, c=3, decay=5)
    noisy = u + 1e-3 * _complex(rng, *u.shape)
    band = np.arange(freq.size) // 6
    kw = {}
    target = None
    if choice == "discrepancy":
        kw["noise"] = 1e-3 * np.sqrt(2)        # the std of each complex entry: 1e-3 per part
        target = np.sqrt(u.shape[2] * u.shape[1] * kw["noise"] ** 2) * np.ones(freq.size)   # τ ‖e‖ per line (τ = 1)
    F = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs), method=method, choice=choice,
                           bands=6, **kw)
    want = _band_reference(H, noisy, band, method, choice, target)
    got = F.info.parameter if method == "tikhonov" else F.info.rank
    assert np.array_equal(F.info.bands, band)
    if method == "tikhonov":
        assert np.allclose(got, want, rtol=1e-9, atol=0), (got, want)
        fixed = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs), lam=want)
    else:
        assert np.array_equal(got, want.astype(int)), (got, want)
        fixed = tpa.blocked_forces(FRF(freq, H, outs, ins), Operating(freq, noisy, outs), rank=want)
    assert np.allclose(F.values, fixed.values, rtol=1e-10, atol=1e-12 * np.abs(fixed.values).max())


def test_the_tsvd_lcurve_is_one_rule_per_line_and_per_band():
    """Per line and per band a TSVD's L-curve keeps the singular values above
    the Tikhonov corner's λ: the band's rank is what the Tikhonov band
    choice's λ leaves of each line."""
    freq, H, f, u, outs, ins, rng = _problem(nl=24, m=12, n=6, c=3, decay=6)
    noisy = u + 1e-4 * _complex(rng, *u.shape)
    sys_, op = FRF(freq, H, outs, ins), Operating(freq, noisy, outs)
    tik = tpa.blocked_forces(sys_, op, method="tikhonov", choice="lcurve", bands=4)
    tsvd = tpa.blocked_forces(sys_, op, method="tsvd", choice="lcurve", bands=4)
    s = np.linalg.svd(H, compute_uv=False)
    above = np.clip(np.sum(s > tik.info.parameter[:, None], axis=1), 1, H.shape[2])
    assert np.array_equal(tsvd.info.rank, above)
    # per line: the same rule at each line's own corner
    one = tpa.blocked_forces(sys_, op, method="tikhonov", choice="lcurve")
    per_line = tpa.blocked_forces(sys_, op, method="tsvd", choice="lcurve")
    assert np.array_equal(per_line.info.rank, np.clip(np.sum(s > one.info.parameter[:, None], axis=1), 1, H.shape[2]))


def test_the_regularisation_carries_its_parameter_and_noise():
    freq, H, f, u, outs, ins, rng = _problem()
    noisy = u + 0.01 * _complex(rng, *u.shape)
    sys_, op = FRF(freq, H, outs, ins), Operating(freq, noisy, outs)
    lam = np.linspace(0.01, 0.1, freq.size)
    opts = tpa.Regularisation(method="tikhonov", choice="fixed", lam=lam)
    assert isinstance(opts.lam, tuple) and hash(opts) == hash(tpa.Regularisation(method="tikhonov", choice="fixed",
                                                                                  lam=tuple(lam)))
    a = tpa.blocked_forces(sys_, op, options=opts)
    b = tpa.blocked_forces(sys_, op, lam=lam)
    assert np.array_equal(a.values, b.values) and np.allclose(a.info.parameter, lam, rtol=1e-12)
    assert tpa.regularisation(method="tsvd", rank=3).rank == 3
    d = tpa.regularisation(method="tikhonov", choice="discrepancy", noise=0.01)
    assert d.noise == 0.01 and d.relative_noise is None
    assert np.array_equal(tpa.blocked_forces(sys_, op, options=d).values,
                          tpa.blocked_forces(sys_, op, method="tikhonov", choice="discrepancy", noise=0.01).values)
    with pytest.raises(ValueError, match="lam must be a number >= 0"):
        tpa.Regularisation(method="tikhonov", choice="fixed", lam=-1.0)
    per_channel = tpa.regularisation(method="tikhonov", choice="discrepancy", noise=np.full((freq.size, len(outs)), 0.01))
    hash(per_channel)                                          # a (lines, channels) noise level stays hashable
    assert np.allclose(tpa.blocked_forces(sys_, op, options=per_channel).values,
                       tpa.blocked_forces(sys_, op, options=d).values, rtol=1e-12, atol=0)   # the same level per channel


def test_the_core_report_is_a_named_record():
    freq, H, f, u, outs, ins, rng = _problem()
    reg = tpa.Regularisation(method="tikhonov", choice="fixed")
    forces, rep = fbsfast._core.identify_forces(H, u, False, reg, np.zeros(freq.size))
    assert tuple(rep) == tpa.REPORT and all(v.shape == (freq.size,) for v in rep.values())
    assert np.allclose(rep["sigma_max"], np.linalg.svd(H, compute_uv=False)[:, 0], rtol=1e-12)
    assert np.allclose(forces, np.linalg.pinv(H) @ u, rtol=1e-9, atol=0)
    with pytest.raises(ValueError, match="band"):
        fbsfast._core.identify_forces(H, u, False, tpa.Regularisation(method="tsvd", choice="gcv"), None,
                                      np.zeros(3, np.int64))
    with pytest.raises(ValueError, match="index 99 at line 1 is not a band"):
        fbsfast._core.identify_forces(H, u, False, tpa.Regularisation(method="tsvd", choice="gcv"), None,
                                      np.array([0, 99] + [0] * (freq.size - 2), np.int64))
