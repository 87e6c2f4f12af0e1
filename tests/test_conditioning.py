"""FRF conditioning (eqs. 4.26–4.33) against straightforward numpy
implementations of the same equations, and its effect on a coupling."""

import numpy as np
import pytest

import fbsfast
from fbsfast.models import two_lattices

TOL = 1e-10


def crandn(rng, *shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


# ---------------------------------------------------------------- numpy references


def symmetrise_ref(H, pairs, bands, method="pca"):
    """Eqs. 4.30–4.33 as written: SVD of the 2 × n_band pair matrix, the
    rank-1 approximation, the mean of its two rows."""
    out = H.copy()
    energy = np.zeros((len(bands), len(pairs)))
    for bi, (a, b) in enumerate(bands):
        for pi, (r1, c1, r2, c2) in enumerate(pairs):
            P = np.stack([H[a:b, r1, c1], H[a:b, r2, c2]])
            U, S, Vh = np.linalg.svd(P, full_matrices=False)
            energy[bi, pi] = S[1] ** 2 / (S @ S) if S[0] > 0 else 0.0
            h = S[0] * np.outer(U[:, 0], Vh[0]).mean(axis=0) if method == "pca" else P.mean(axis=0)
            out[a:b, r1, c1] = h
            out[a:b, r2, c2] = h
    return out, energy


def smooth_ref(H, r, bands, axis="inputs"):
    """Eqs. 4.26–4.29: SVD of the matrix of FRF vectors of the band, keep r."""
    out = H.copy()
    svs = []
    for a, b in bands:
        Hb = H[a:b] if axis == "inputs" else H[a:b].transpose(0, 2, 1)
        O = np.concatenate(list(Hb), axis=1)  # patterns × (observations·lines)
        U, S, _ = np.linalg.svd(O, full_matrices=False)
        P = U[:, :r] @ U[:, :r].conj().T
        sm = P[None] @ Hb
        out[a:b] = sm if axis == "inputs" else sm.transpose(0, 2, 1)
        svs.append(S)
    return out, svs


def all_pairs(n):
    i, j = np.triu_indices(n, 1)
    return [(int(a), int(b), int(b), int(a)) for a, b in zip(i, j)]


# ---------------------------------------------------------------- symmetrise


@pytest.mark.parametrize("method", ["pca", "mean"])
@pytest.mark.parametrize("bands", [None, 3, [(0, 20), (25, 60)]])
def test_symmetrise_matches_numpy(method, bands):
    rng = np.random.default_rng(1)
    nf, n = 60, 5
    H = crandn(rng, nf, n, n)
    H = H + 0.3 * H.transpose(0, 2, 1)  # partly reciprocal
    out, energy = fbsfast.symmetrise(H, bands=bands, method=method, return_energy=True)
    b = fbsfast.coupling.conditioning._bands(bands, nf)
    ref, ref_e = symmetrise_ref(H, all_pairs(n), b, method)
    assert rel(out, ref) < TOL
    assert np.allclose(energy, ref_e, rtol=1e-9, atol=1e-12)
    # lines outside every band are untouched
    covered = np.zeros(nf, bool)
    for a, c in b:
        covered[a:c] = True
    assert np.array_equal(out[~covered], H[~covered])
    # the symmetrised lines are symmetric
    assert np.abs(out[covered] - out[covered].transpose(0, 2, 1)).max() < 1e-12 * np.abs(out).max()


def test_symmetric_input_is_returned_unchanged():
    rng = np.random.default_rng(2)
    H = crandn(rng, 40, 6, 6)
    H = H + H.transpose(0, 2, 1)
    out, energy = fbsfast.symmetrise(H, bands=4, return_energy=True)
    assert rel(out, H) < 1e-14
    assert energy.max() < 1e-14


def test_symmetrise_explicit_pairs_on_a_rectangular_matrix():
    rng = np.random.default_rng(3)
    H = crandn(rng, 30, 3, 5)
    pairs = [((0, 4), (2, 1)), ((1, 3), (0, 0))]
    out = fbsfast.symmetrise(H, pairs=pairs, bands=2)
    flat = [(0, 4, 2, 1), (1, 3, 0, 0)]
    ref, _ = symmetrise_ref(H, flat, fbsfast.coupling.conditioning._bands(2, 30))
    assert rel(out, ref) < TOL
    out2 = fbsfast.symmetrise(H[:, :3, :3], pairs=[(0, 2)])
    ref2, _ = symmetrise_ref(H[:, :3, :3], [(0, 2, 2, 0)], [(0, 30)])
    assert rel(out2, ref2) < TOL


def test_scaled_pair_is_recovered_by_pca():
    # h_ji = 1.2 h_ij: a rank-one pair; the estimate is the mean 1.1 h_ij, and nothing is discarded
    rng = np.random.default_rng(4)
    H = crandn(rng, 50, 2, 2)
    H[:, 1, 0] = 1.2 * H[:, 0, 1]
    out, e = fbsfast.symmetrise(H, return_energy=True)
    assert np.allclose(out[:, 0, 1], 1.1 * H[:, 0, 1], rtol=1e-12)
    assert e[0, 0] < 1e-14


# ---------------------------------------------------------------- smooth


@pytest.mark.parametrize("axis", ["inputs", "outputs"])
@pytest.mark.parametrize("bands", [None, [(0, 16), (16, 40), (44, 64)]])
def test_smooth_matches_numpy(axis, bands):
    rng = np.random.default_rng(5)
    nf, p, q, r = 64, 8, 6, 3
    # low-rank signal plus noise: the leading subspace is well separated
    A = crandn(rng, p, r) if axis == "inputs" else crandn(rng, q, r)
    C = crandn(rng, nf, r, q) if axis == "inputs" else crandn(rng, nf, r, p)
    S = A[None] @ C if axis == "inputs" else (A[None] @ C).transpose(0, 2, 1)
    H = S + 1e-3 * crandn(rng, nf, p, q)
    res = fbsfast.smooth(H, r, bands=bands, axis=axis)
    b = fbsfast.coupling.conditioning._bands(bands, nf)
    ref, svs = smooth_ref(H, r, b, axis)
    assert rel(res.H, ref) < TOL
    for got, want in zip(res.singular_values, svs):
        k = want.size
        # σ from the Gram matrix: relative accuracy ~ eps·(σ₁/σ)², so compare the leading ones tightly
        assert np.allclose(got[:r], want[:r], rtol=1e-10)
        assert np.allclose(got[:k], want, rtol=1e-4, atol=1e-7 * want[0])
    assert list(res.kept) == [r] * len(b)


def test_smoothing_with_all_components_returns_the_input():
    rng = np.random.default_rng(6)
    H = crandn(rng, 20, 5, 4)
    for axis, k in (("inputs", 5), ("outputs", 4)):
        res = fbsfast.smooth(H, k, bands=2, axis=axis)
        assert rel(res.H, H) < 1e-13
        assert res.rejected_energy.max() < 1e-12


def test_smooth_energy_fraction_picks_the_fewest_components():
    rng = np.random.default_rng(7)
    nf, p, q = 40, 6, 2
    H = crandn(rng, p, 2)[None] @ crandn(rng, nf, 2, q) + 1e-4 * crandn(rng, nf, p, q)
    res = fbsfast.smooth(H, energy=0.9999)
    assert list(res.kept) == [2]
    s2 = res.singular_values[0] ** 2
    assert s2[:2].sum() >= 0.9999 * s2.sum() > s2[:1].sum()


# ---------------------------------------------------------------- indicators


def test_reciprocity_indicators_match_their_definitions():
    rng = np.random.default_rng(8)
    H = crandn(rng, 32, 4, 4)
    H = H + 2 * H.transpose(0, 2, 1)
    rec = fbsfast.reciprocity(H, bands=2)
    _, e = symmetrise_ref(H, all_pairs(4), [(0, 16), (16, 32)])
    for bi, (a, b) in enumerate(rec.bands):
        for pi, (r1, c1, r2, c2) in enumerate(rec.pairs):
            x, y = H[a:b, r1, c1], H[a:b, r2, c2]
            coh = np.sum(np.abs(x + y) ** 2) / (2 * np.sum(np.abs(x) ** 2 + np.abs(y) ** 2))
            assert rec.coherence[bi, pi] == pytest.approx(coh, rel=1e-12)
            rd = np.linalg.norm(x - y) / np.linalg.norm((x + y) / 2)
            assert rec.relative_difference[bi, pi] == pytest.approx(rd, rel=1e-10)
    assert np.allclose(rec.discarded_energy, e, rtol=1e-9, atol=1e-13)
    Hs = H + H.transpose(0, 2, 1)
    perfect = fbsfast.reciprocity(Hs)
    assert np.allclose(perfect.coherence, 1.0) and perfect.relative_difference.max() < 1e-14


def test_cmif_is_the_singular_values_per_line():
    rng = np.random.default_rng(9)
    H = crandn(rng, 10, 6, 4)
    assert np.allclose(fbsfast.cmif(H), np.linalg.svd(H, compute_uv=False), rtol=1e-12)


def test_interface_diagnostics_and_truncation_advice():
    ex = two_lattices(nx=3, ny=4, n_lines=256)
    diag = fbsfast.interface_diagnostics([ex.Y_A, ex.Y_B], ex.Bu, freq=ex.freq)
    Y = np.zeros((256, 24, 24), complex)
    Y[:, :12, :12], Y[:, 12:, 12:] = ex.Y_A, ex.Y_B
    Cc = ex.Bu @ Y @ ex.Bu.T
    sv = np.linalg.svd(Cc, compute_uv=False)
    assert np.allclose(diag.singular_values, sv, rtol=1e-10)
    assert np.allclose(diag.cond, sv[:, 0] / sv[:, -1], rtol=1e-10)
    # effective rank = the rank lm_fbs keeps with the same options
    _, info = fbsfast.lm_fbs([ex.Y_A, ex.Y_B], ex.Bu, rows=[0], cols=[0], rtol=1e-3, return_info=True)
    assert np.array_equal(diag.effective_rank(rtol=1e-3), info.rank)
    threshold = np.quantile(diag.ratio, 0.1)
    adv = diag.advice(rtol=1e-3, threshold=threshold)
    assert len(adv) == np.count_nonzero(diag.ratio < threshold) > 0
    assert np.array_equal(adv.kept, diag.effective_rank(rtol=1e-3)[adv.lines])
    assert np.allclose(adv.freq, ex.freq[adv.lines])
    # the assembly's resonances are local minima of σmin/σmax
    res = diag.resonances()
    r = diag.ratio
    assert res.size > 0 and np.all(r[res] <= r[res - 1]) and np.all(r[res] <= r[res + 1])
    assert "line" in adv.table()
    full = fbsfast.diagnostics([ex.Y_A, ex.Y_B], ex.Bu, freq=ex.freq)
    assert np.allclose(full.interface.singular_values, sv, rtol=1e-10)
    assert all(np.allclose(r.coherence, 1.0) for r in full.reciprocity)  # noiseless FE: reciprocal
    assert "interface" in str(full)


# ---------------------------------------------------------------- physics


def test_conditioning_brings_a_noisy_coupling_closer_to_the_exact_one():
    """Measurement-like noise (2 % relative, complex) and a 3 % reciprocity
    error on both components; metric: median over lines and FRFs of the dB
    error of |H| against the exact assembly. Seeds fixed."""
    ex = two_lattices(nx=5, ny=6, n_lines=1024)
    rng = np.random.default_rng(5)

    def measured(Y):
        N = Y * (1 + 0.02 * crandn(rng, *Y.shape) / np.sqrt(2))
        d = np.triu(0.03 * rng.standard_normal(Y.shape[1:]), 1)
        return N * (1 + d - d.T)[None]

    Ya, Yb = measured(ex.Y_A), measured(ex.Y_B)
    rows, cols = [0, 7, 36, 59], [0, 12]
    ref = ex.exact[:, rows][:, :, cols]

    def db_error(Yc):
        return float(np.median(np.abs(20 * np.log10(np.abs(Yc) / np.abs(ref)))))

    raw = db_error(fbsfast.lm_fbs([Ya, Yb], ex.Bu, rows=rows, cols=cols))
    cond = []
    for Y in (Ya, Yb):
        Y = fbsfast.symmetrise(Y, bands=8)
        cond.append(fbsfast.smooth(Y, energy=0.9999, bands=8).H)
    conditioned = db_error(fbsfast.lm_fbs(cond, ex.Bu, rows=rows, cols=cols, rtol=1e-3))
    assert conditioned < 0.6 * raw, (raw, conditioned)


# ---------------------------------------------------------------- bad input


def test_bad_conditioning_input_is_refused_clearly():
    rng = np.random.default_rng(10)
    H = crandn(rng, 16, 3, 4)
    with pytest.raises(ValueError, match="not square"):
        fbsfast.symmetrise(H)
    with pytest.raises(ValueError, match="out of range"):
        fbsfast.symmetrise(H[:, :3, :3], bands=[(0, 17)])
    with pytest.raises(ValueError, match="overlap"):
        fbsfast.symmetrise(H[:, :3, :3], bands=[(0, 10), (8, 16)])
    with pytest.raises(ValueError, match="between 1 and"):
        fbsfast.symmetrise(H[:, :3, :3], bands=17)
    with pytest.raises(ValueError, match="outside"):
        fbsfast.symmetrise(H, pairs=[((0, 4), (1, 0))])
    with pytest.raises(ValueError, match="more than one pair"):
        fbsfast.symmetrise(H[:, :3, :3], pairs=[(0, 1), (1, 0)])
    with pytest.raises(ValueError, match="method"):
        fbsfast.symmetrise(H[:, :3, :3], method="median")
    # n_components larger than the band allows (3 outputs; a 1-line band of 1 input has rank 1)
    with pytest.raises(ValueError, match="n_components"):
        fbsfast.smooth(H, 4)
    with pytest.raises(ValueError, match="n_components"):
        fbsfast.smooth(H[:, :, :1], 2, bands=[(0, 1)])
    with pytest.raises(ValueError, match="exactly one"):
        fbsfast.smooth(H, 2, energy=0.9)
    with pytest.raises(ValueError, match="energy"):
        fbsfast.smooth(H, energy=1.5)
    with pytest.raises(ValueError, match="axis"):
        fbsfast.smooth(H, 2, axis="lines")
    Hn = H.copy()
    Hn[5, 1, 2] = np.nan
    with pytest.raises(ValueError, match=r"H is not finite .* line 5, row 1, column 2"):
        fbsfast.smooth(Hn, 2)
    with pytest.raises(ValueError, match=r"line 5, row 1, column 2"):
        fbsfast.symmetrise(Hn[:, :3, :3])
    with pytest.raises(ValueError, match="bands_from_frequencies|start, stop"):
        fbsfast.smooth(H, 2, bands=[(0.0, 100.0)])


def test_bands_from_frequencies():
    f = np.linspace(0, 100, 101)
    assert fbsfast.bands_from_frequencies(f, [0, 50, 100]) == [(0, 50), (50, 101)]
    with pytest.raises(ValueError, match="holds no frequency line"):
        fbsfast.bands_from_frequencies(f, [0, 0.5, 0.7])


def test_band_sums_are_bit_identical_for_any_thread_count_and_run(rng):
    """The per-band Gram sums are reduced in a fixed order: batch runs,
    resumed runs and dask workers give the same bits."""
    H = rng.standard_normal((300, 12, 12)) + 1j * rng.standard_normal((300, 12, 12))
    ref_sym = fbsfast.symmetrise(H, bands=3, threads=1)
    ref_smooth = fbsfast.smooth(H, 5, bands=3, threads=1).H
    for threads in (2, 2, 3, None, 2):
        assert np.array_equal(fbsfast.symmetrise(H, bands=3, threads=threads), ref_sym)
        assert np.array_equal(fbsfast.smooth(H, 5, bands=3, threads=threads).H, ref_smooth)
