"""Property tests (hypothesis) of coupling, decoupling, pinv and kernel."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import fbsfast
from conftest import (
    blockdiag,
    kept_count,
    lm_fbs_ref,
    random_sym,
    random_stack,
    rel_err,
    with_singular_values,
)

SETTINGS = settings(max_examples=25, deadline=None, database=None)
seeds = st.integers(0, 2**32 - 1)


@st.composite
def coupled_problem(draw):
    """A random symmetric block-diagonal Y and a signed Boolean Bu joining
    distinct DoFs of two substructures."""
    seed = draw(seeds)
    na = draw(st.integers(2, 5))
    nb = draw(st.integers(2, 5))
    m = draw(st.integers(1, min(na, nb)))
    a_dofs = draw(st.permutations(range(na)))[:m]
    b_dofs = draw(st.permutations(range(nb)))[:m]
    nf = draw(st.integers(1, 4))
    rng = np.random.default_rng(seed)
    Y_A, Y_B = random_sym(rng, nf, na), random_sym(rng, nf, nb)
    Bu = fbsfast.signed_boolean([(a, na + b) for a, b in zip(a_dofs, b_dofs)], na + nb)
    return Y_A, Y_B, Bu, list(a_dofs), list(b_dofs)


def well_conditioned(C, limit=1e6):
    return bool(np.all(np.linalg.cond(C) < limit))


@SETTINGS
@given(coupled_problem(), st.data(), st.sampled_from(["svd", "lu", "auto"]))
def test_permuting_dofs_permutes_the_result(problem, data, method):
    Y_A, Y_B, Bu, _, _ = problem
    Y = blockdiag([Y_A, Y_B])
    n = Y.shape[-1]
    assume(well_conditioned(Bu @ Y @ Bu.T, 1e4))
    perm = np.array(data.draw(st.permutations(range(n))))
    out = fbsfast.lm_fbs(Y, Bu, method=method)
    out_p = fbsfast.lm_fbs(Y[:, perm][:, :, perm], Bu[:, perm], method=method)
    assert rel_err(out_p, out[:, perm][:, :, perm]) <= 1e-10
    # and rows/cols select the permuted entries
    rows = perm[: max(1, n // 2)]
    part = fbsfast.lm_fbs(Y, Bu, rows=rows, cols=perm, method=method)
    assert rel_err(part, out[:, rows][:, :, perm]) <= 1e-10


@SETTINGS
@given(coupled_problem(), st.sampled_from(["svd", "auto"]), st.booleans())
def test_decoupling_after_coupling_returns_the_components(problem, method, flexible):
    Y_A, Y_B, Bu, a_dofs, b_dofs = problem
    na, nb = Y_A.shape[-1], Y_B.shape[-1]
    n = na + nb
    Y = blockdiag([Y_A, Y_B])
    gamma = 0.5 * (1 + 0.3j) * np.ones(len(a_dofs)) if flexible else None
    C0 = Bu @ Y @ Bu.T + (0 if gamma is None else np.diag(gamma))
    Ya_cc = Y_A[:, a_dofs][:, :, a_dofs]
    Yb_cc = Y_B[:, b_dofs][:, :, b_dofs]
    assume(well_conditioned(C0, 1e4) and well_conditioned(Ya_cc, 1e4) and well_conditioned(Yb_cc, 1e4))
    Y_AB = fbsfast.lm_fbs([Y_A, Y_B], Bu, interface_flexibility=gamma, method=method)
    # Decouple B rigidly at its connection DoFs (standard interface): what
    # remains is A (with, if flexible, a massless spring hanging from it).
    Bd = fbsfast.signed_boolean([(na + b, n + b) for b in b_dofs], n + nb)
    out = fbsfast.lm_fbs([Y_AB, -Y_B], Bd, rows=range(na), cols=range(na), method=method)
    assert rel_err(out, Y_A) <= 1e-7
    # and decoupling A gives B back
    Bd = fbsfast.signed_boolean([(a, n + a) for a in a_dofs], n + na)
    out = fbsfast.lm_fbs([Y_AB, -Y_A], Bd, rows=range(na, n), cols=range(na, n), method=method)
    assert rel_err(out, Y_B) <= 1e-7


@SETTINGS
@given(coupled_problem(), st.sampled_from(["svd", "lu", "auto"]), st.booleans())
def test_symmetric_admittance_gives_symmetric_result(problem, method, flexible):
    Y_A, Y_B, Bu, _, _ = problem
    m = Bu.shape[0]
    Y = blockdiag([Y_A, Y_B])
    rng = np.random.default_rng(m)
    G = None
    if flexible:
        g = random_sym(rng, Y.shape[0], m)
        G = g
    C = Bu @ Y @ Bu.T + (0 if G is None else G)
    assume(well_conditioned(C, 1e4))
    H = fbsfast.lm_fbs([Y_A, Y_B], Bu, interface_flexibility=G, method=method)
    assert rel_err(H, H.transpose(0, 2, 1)) <= 1e-10
    assert rel_err(H, lm_fbs_ref(Y, Bu, G=G)) <= 1e-9


@st.composite
def well_conditioned_stack(draw):
    seed = draw(seeds)
    m = draw(st.integers(1, 6))
    n = draw(st.integers(1, 6))
    nf = draw(st.integers(1, 5))
    rng = np.random.default_rng(seed)
    k = min(m, n)
    s = rng.uniform(1.0, 10.0, (nf, k)) * 10.0 ** rng.uniform(-3, 3, (nf, 1))
    return with_singular_values(rng, -np.sort(-s, axis=-1), m, n)


@SETTINGS
@given(well_conditioned_stack())
def test_pinv_of_pinv_is_the_matrix(a):
    p = fbsfast.pinv(a)
    assert p.shape == a.shape[:-2] + a.shape[-1:] + a.shape[-2:-1]
    assert rel_err(fbsfast.pinv(p), a) <= 1e-12
    # Moore–Penrose conditions
    assert rel_err(a @ p @ a, a) <= 1e-12
    assert rel_err(p @ a @ p, p) <= 1e-12
    ap = a @ p
    assert rel_err(ap, ap.conj().transpose(0, 2, 1)) <= 1e-12


@SETTINGS
@given(well_conditioned_stack(), st.sampled_from(["svd", "lu", "auto"]))
def test_kernel_with_identities_is_pinv(C, method):
    nf, m, n = C.shape
    x = np.broadcast_to(np.eye(n), (nf, n, n))
    y = np.eye(m)  # a 2-D argument is broadcast over the lines
    v = fbsfast.kernel(x, C, y, method=method)
    assert v.shape == (nf, n, m)
    assert rel_err(v, fbsfast.pinv(C)) <= 1e-12
    assert rel_err(v, np.linalg.pinv(C)) <= 1e-10


@SETTINGS
@given(
    seeds,
    st.integers(1, 6),
    st.one_of(
        st.fixed_dictionaries({"rtol": st.floats(1e-12, 0.9)}),
        st.fixed_dictionaries({"atol": st.floats(1e-6, 10.0)}),
        st.fixed_dictionaries({"rtol": st.floats(1e-12, 0.5), "atol": st.floats(1e-6, 1.0)}),
        st.fixed_dictionaries({"rank": st.integers(0, 8)}),
        st.fixed_dictionaries({"trunc": st.integers(0, 6), "mode": st.sampled_from(["remove", "keep"])}),
    ),
)
def test_kept_count_follows_the_documented_rule(seed, k, opts):
    rng = np.random.default_rng(seed)
    if "trunc" in opts and opts.get("mode") == "remove":
        opts = {**opts, "trunc": min(opts["trunc"], k)}
    a = random_stack(rng, 6, k, k) * 10.0 ** rng.uniform(-2, 2, (6, 1, 1))
    _, info = fbsfast.pinv(a, return_info=True, **opts)
    s = np.linalg.svd(a, compute_uv=False)
    expected = kept_count(s, **opts)
    # a singular value within rounding of the cut-off may go either way
    cutoff = opts.get("atol", 0.0) + opts.get("rtol", 0.0 if "atol" in opts else 1e-15) * s[:, 0]
    close = np.any(np.abs(s - cutoff[:, None]) <= 1e-12 * s[:, :1], axis=-1)
    assume(not close.any())
    np.testing.assert_array_equal(info.rank, expected)
