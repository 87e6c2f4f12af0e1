"""Virtual point transformation (§4.4): IDM formulas against a plain numpy
implementation, rigid data reproduced exactly, indicators that catch a
wrongly oriented sensor, pyFBS tables, bad geometry."""

from __future__ import annotations

import numpy as np
import pytest

import fbsfast
from fbsfast import vpt
from conftest import crandn, rel_err


def skew(d):
    """``S(d) θ = d × θ``."""
    return np.array([[0, -d[2], d[1]], [d[2], 0, -d[0]], [-d[1], d[0], 0]])


def ref_idm(pos, dirs, origin, axes):
    """Rigid IDM rows by the textbook formula ``u = eᵀ (t + θ × d)``
    written with an explicit skew matrix: ``[eᵀ, −eᵀ S(d)]`` in the VP frame."""
    rows = []
    for p, e in zip(pos, dirs):
        d = axes @ (p - origin)
        e = axes @ e
        rows.append(e @ np.hstack([np.eye(3), -skew(d)]))
    return np.array(rows)


def triax(points, prefix="S"):
    """Triaxial sensors at ``points``: labels, positions, directions."""
    labels, pos, dirs = [], [], []
    for s, p in enumerate(points):
        for d, e in zip("XYZ", np.eye(3)):
            labels.append(f"{prefix}{s}:+{d}")
            pos.append(p)
            dirs.append(e)
    return labels, np.array(pos, float), np.array(dirs, float)


def rotation(rng):
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.fixture
def setup(rng):
    """A VP off the origin with rotated axes, 4 triaxial sensors, 9 random
    impacts, plus one passed-through output and input."""
    origin = np.array([0.3, -0.2, 0.1])
    axes = rotation(rng)
    pts = origin + 0.05 * rng.standard_normal((4, 3))
    labels, pos, dirs = triax(pts)
    labels.append("far:+Z")
    pos = np.vstack([pos, [1.0, 1.0, 1.0]])
    dirs = np.vstack([dirs, [0, 0, 1.0]])
    ch = vpt.Channels(tuple(labels), pos, dirs, ("A",) * 12 + (None,))
    ipos = origin + 0.05 * rng.standard_normal((9, 3))
    idir = rng.standard_normal((9, 3))
    idir /= np.linalg.norm(idir, axis=1)[:, None]
    imp = vpt.Channels(tuple(f"I{i}:S" for i in range(9)) + ("drive:+X",),
                       np.vstack([ipos, [2.0, 0, 0]]), np.vstack([idir, [1.0, 0, 0]]), ("A",) * 9 + (None,))
    vp = vpt.VirtualPoint("VP", origin, axes, group="A")
    return ch, imp, vp, origin, axes


def test_idm_and_transform_equal_numpy(setup, rng):
    ch, imp, vp, origin, axes = setup
    w = rng.uniform(0.5, 2.0, len(ch))
    V = vpt.VPT(ch, imp, vp, Wu=w)
    Ru = ref_idm(ch.positions[:12], ch.directions[:12], origin, axes)
    Rf = ref_idm(imp.positions[:9], imp.directions[:9], origin, axes)
    assert np.allclose(V.Ru["VP"], Ru, atol=1e-14)
    assert np.allclose(V.Rf["VP"], Rf, atol=1e-14)
    W = np.diag(w[:12])
    Tu = np.linalg.inv(Ru.T @ W @ Ru) @ Ru.T @ W
    Tf = Rf @ np.linalg.inv(Rf.T @ Rf)
    assert rel_err(V.Tu["VP"], Tu) <= 1e-12
    assert rel_err(V.Tf["VP"], Tf) <= 1e-12
    # full transformation with the passed-through channels, as one numpy product
    TU = np.zeros((7, 13))
    TU[:6, :12] = Tu
    TU[6, 12] = 1
    TF = np.zeros((10, 7))
    TF[:9, :6] = Tf
    TF[9, 6] = 1
    Y = crandn(rng, (16, 13, 10))
    frf = fbsfast.FRF(np.arange(16.0) + 1, Y, ch.labels, imp.labels)
    out = V.transform(frf, threads=2)
    assert out.outputs == ("VP:+X", "VP:+Y", "VP:+Z", "VP:+RX", "VP:+RY", "VP:+RZ", "far:+Z")
    assert out.inputs[-1] == "drive:+X"
    assert rel_err(out.data, TU @ Y @ TF) <= 1e-12
    # an array in table order gives the same numbers; the input is not modified
    before = Y.copy()
    assert rel_err(V.transform(Y), out.data) <= 1e-14
    assert np.array_equal(Y, before)


def test_frf_rows_matched_by_label(setup, rng):
    ch, imp, vp, *_ = setup
    V = vpt.VPT(ch, imp, vp)
    Y = crandn(rng, (5, 13, 10))
    po, pi = rng.permutation(13), rng.permutation(10)
    a = fbsfast.FRF(np.arange(5.0), Y, ch.labels, imp.labels)
    b = fbsfast.FRF(np.arange(5.0), Y[:, po][:, :, pi], [ch.labels[i] for i in po], [imp.labels[i] for i in pi])
    assert rel_err(V.transform(b).data, V.transform(a).data) <= 1e-13


def test_rigid_data_is_reproduced_with_consistency_one(setup, rng):
    ch, imp, vp, *_ = setup
    V = vpt.VPT(ch, imp, vp)
    Q = crandn(rng, (32, 6, 6))
    Y = vpt.rigid_frf(V, Q)
    # the passed-through output and input: a rigid interface still moves
    # rigidly when driven from elsewhere, and is loaded rigidly at the VP
    Y[:, :12, 9] = (V.Ru["VP"] @ crandn(rng, (32, 6, 1)))[..., 0]
    Y[:, 12, :9] = (crandn(rng, (32, 1, 6)) @ V.Rf["VP"].T)[:, 0]
    Y[:, 12, 9] = crandn(rng, 32)
    out = V.transform(Y)
    assert rel_err(out[:, :6, :6], Q) <= 1e-12
    c = V.consistency(Y)["VP"]
    for arr in (c.sensor_overall, c.sensor_specific, c.impact_overall, c.impact_specific):
        assert np.all(np.abs(arr - 1) <= 1e-10), arr


def test_flipped_sensor_and_impact_lower_the_indicators(setup, rng):
    ch, imp, vp, *_ = setup
    V = vpt.VPT(ch, imp, vp)
    Y = vpt.rigid_frf(V, crandn(rng, (32, 6, 6)))
    # the table says channel 4 points the other way than it was mounted
    dirs = ch.directions.copy()
    dirs[4] *= -1
    bad = vpt.VPT(vpt.Channels(ch.labels, ch.positions, dirs, ch.groups), imp, vp)
    c = bad.consistency(Y)["VP"]
    assert np.all(c.sensor_overall < 0.99)
    worst = c.worst_channels(1)[0]
    assert worst[0] == ch.labels[4] and worst[1] < 0.9
    others = np.delete(c.sensor_specific, 4)
    assert others.min() > worst[1]
    assert np.all(np.abs(c.impact_overall - 1) < 1e-10)  # the impacts are still consistent
    # and a flipped impact shows on the impact side only
    idirs = imp.directions.copy()
    idirs[2] *= -1
    bad = vpt.VPT(ch, vpt.Channels(imp.labels, imp.positions, idirs, imp.groups), vp)
    c = bad.consistency(Y)["VP"]
    assert np.all(c.impact_overall < 0.99)
    assert c.worst_channels(1)[0][0] == imp.labels[2]
    assert np.all(np.abs(c.sensor_overall - 1) < 1e-10)


def test_reversed_label_flips_direction(setup, rng):
    ch, imp, vp, *_ = setup
    V = vpt.VPT(ch, imp, vp)
    Y = crandn(rng, (4, 13, 10))
    a = fbsfast.FRF(np.arange(4.0), Y, ch.labels, imp.labels)
    # S0 mounted reversed along X: the lab labels it S0:-X and reads −u
    labels = list(ch.labels)
    labels[0] = "S0:-X"
    Y2 = Y.copy()
    Y2[:, 0] *= -1
    b = fbsfast.FRF(np.arange(4.0), Y2, labels, imp.labels)
    dirs = ch.directions.copy()
    dirs[0] *= -1  # the table gives the physical direction with the lab's label
    V2 = vpt.VPT(vpt.Channels(tuple(labels), ch.positions, dirs, ch.groups), imp, vp)
    assert rel_err(V2.transform(b).data, V.transform(a).data) <= 1e-13


def test_pyfbs_tables_csv_dataframe_and_dicts(setup, tmp_path):
    ch, imp, vp, origin, axes = setup
    V = vpt.VPT(ch, imp, vp)

    def table(c, prefix):
        rows = []
        for i, lab in enumerate(c.labels):
            rows.append({"Name": f"{prefix}{i}", "Label": lab, "Description": "", "Quantity": "Acceleration",
                         "Grouping": 1 if c.groups[i] else "",
                         **{f"Position_{k + 1}": c.positions[i, k] for k in range(3)},
                         **{f"Direction_{k + 1}": c.directions[i, k] for k in range(3)}})
        return rows

    vp_rows = [{"Name": f"VP{d}", "Description": d, "Grouping": 1,
                **{f"Position_{k + 1}": origin[k] for k in range(3)},
                **{f"Direction_{k + 1}": (axes[i, k] if i < 3 else 0.0) for k in range(3)}}
               for i, d in enumerate(["ux", "uy", "uz", "tx", "ty", "tz"])]
    path = tmp_path / "ch.csv"
    rows = table(ch, "c")
    import csv

    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    pts = vpt.VirtualPoint.from_table(vp_rows)
    assert pts[0].name == "VP1" and pts[0].dofs == vpt.RIGID and np.allclose(pts[0].axes, axes)
    T = vpt.VPT(str(path), table(imp, "i"), vp_rows)
    for k in ("VP1",):
        assert rel_err(T.Tu[k], V.Tu["VP"]) <= 1e-12
        assert rel_err(T.Tf[k], V.Tf["VP"]) <= 1e-12
    import pandas as pd
    T2 = vpt.VPT(pd.DataFrame(rows), pd.DataFrame(table(imp, "i")), pd.DataFrame(vp_rows))
    assert rel_err(T2.Tu["VP1"], V.Tu["VP"]) <= 1e-12
    # a pyFBS table without fbsfast labels: names become scalar labels
    plain = [{k: v for k, v in r.items() if k != "Label"} for r in rows]
    assert vpt.Channels.from_table(plain).labels[0] == "c0:S"


def test_subset_of_dofs_and_flexible_idms(setup, rng):
    ch, imp, vp, origin, axes = setup
    tr = vpt.VirtualPoint("VP", origin, axes, group="A", dofs=("X", "Y", "Z"))
    V = vpt.VPT(ch, imp, tr)
    assert V.output_labels[:3] == ["VP:+X", "VP:+Y", "VP:+Z"] and len(V.output_labels) == 4
    ext = vpt.VirtualPoint("VP", origin, axes, group="A", flexible="extension")
    V = vpt.VPT(ch, imp, ext)
    assert V.output_labels[6:9] == ["VP:IDM1:S", "VP:IDM2:S", "VP:IDM3:S"]
    d = (ch.positions[:12] - origin) @ axes.T
    e = ch.directions[:12] @ axes.T
    assert np.allclose(V.Ru["VP"][:, 6:], e * d, atol=1e-14)  # u = diag(d) stretch, read along e


@pytest.mark.parametrize(
    "case, match",
    [
        ("one_triax", "determine only 3 of its 6 IDMs"),
        ("collinear", "determine only 5 of its 6"),
        ("non_unit", "not a unit vector"),
        ("duplicate", "duplicated channels"),
        ("empty_group", "no sensor channels in its group"),
        ("left_handed", "left-handed"),
        ("unknown_label", "no output 'S0:\\+X'"),
    ],
)
def test_bad_geometry_is_a_clear_error(case, match, rng):
    origin = np.zeros(3)
    labels, pos, dirs = triax([[0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]])
    groups = ("A",) * 9
    impacts = vpt.Channels(tuple(labels), pos, dirs, groups)
    vp = vpt.VirtualPoint("VP", origin, group="A")
    with pytest.raises(ValueError, match=match):
        if case == "one_triax":
            l1, p1, d1 = triax([[0.1, 0, 0]])
            vpt.VPT(vpt.Channels(tuple(l1), p1, d1, ("A",) * 3), impacts, vp)
        elif case == "collinear":
            l2, p2, d2 = triax([[0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]])
            vpt.VPT(vpt.Channels(tuple(l2), p2, d2, groups), impacts, vp)
        elif case == "non_unit":
            d = dirs.copy()
            d[3] *= 2
            vpt.Channels(tuple(labels), pos, d, groups)
        elif case == "duplicate":
            bad = list(labels)
            bad[1] = bad[0]
            vpt.Channels(tuple(bad), pos, dirs, groups)
        elif case == "empty_group":
            vpt.VPT(vpt.Channels(tuple(labels), pos, dirs, ("B",) * 9), impacts, vp)
        elif case == "left_handed":
            vpt.VPT(impacts, impacts, vpt.VirtualPoint("VP", origin, np.diag([1.0, 1.0, -1.0]), group="A"))
        elif case == "unknown_label":
            V = vpt.VPT(impacts, impacts, vp)
            other = ["T" + x[1:] for x in labels]
            V.transform(fbsfast.FRF(np.arange(3.0), np.zeros((3, 9, 9)), other, labels))


def test_non_finite_frf_names_the_line(setup, rng):
    ch, imp, vp, *_ = setup
    V = vpt.VPT(ch, imp, vp)
    Y = crandn(rng, (6, 13, 10))
    Y[4, 2, 3] = np.nan
    with pytest.raises(ValueError, match="line 4"):
        V.transform(Y)


# ---------------------------------------------------------------------------
# FE proof: two 6-DoF-per-node frames joined at a stiff interface
# ---------------------------------------------------------------------------

FREQ = np.linspace(10.0, 1500.0, 240)
TRANS = ("+X", "+Y", "+Z")
SIX = ("+X", "+Y", "+Z", "+RX", "+RY", "+RZ")


def component(prefix, x0, x1, n_el, offsets, radius, far):
    """A rod from ``x0`` to ``x1`` whose interface node ``{prefix}I`` (at
    x = 0.5) carries three stiff, light arms to sensor/impact points
    ``{prefix}P0..2``; ``far`` is the index (0 or n_el) of the free end."""
    xs = np.linspace(x0, x1, n_el + 1)
    names = [f"{prefix}{i}" for i in range(n_el + 1)]
    i_int = int(np.argmin(np.abs(xs - 0.5)))
    names[i_int] = f"{prefix}I"
    nodes = [[x, 0.0, 0.0] for x in xs]
    elements = [(i, i + 1) for i in range(n_el)]
    A = np.pi * radius**2
    I2 = np.pi * radius**4 / 4
    props = {"A": [A] * n_el, "Iy": [I2] * n_el, "Iz": [I2] * n_el, "J": [2 * I2] * n_el,
             "E": [2.1e11] * n_el, "rho": [7850.0] * n_el}
    for k, off in enumerate(offsets):
        nodes.append([0.5 + off[0], off[1], off[2]])
        names.append(f"{prefix}P{k}")
        elements.append((i_int, len(nodes) - 1))
        # arms: 1000× stiffer than the rod, nearly massless
        for key, v in (("A", A), ("Iy", I2), ("Iz", I2), ("J", 2 * I2), ("E", 2.1e14), ("rho", 1.0)):
            props[key].append(v)
    return np.array(nodes), elements, names, props, names[far], i_int


def build(prefix, x0, x1, n_el, offsets, radius, far):
    from fbsfast.models import frame

    nodes, elements, names, props, tip, _ = component(prefix, x0, x1, n_el, offsets, radius, far)
    model = frame(nodes, elements, node_names=names, eta=0.02, **{k: np.array(v) for k, v in props.items()})
    return model, nodes, names, tip


OFF_A = [(0.0, 0.04, 0.0), (0.0, -0.02, 0.035), (0.01, -0.02, -0.035)]
OFF_B = [(0.0, -0.045, 0.01), (-0.01, 0.025, 0.03), (0.0, 0.02, -0.04)]


def assembled():
    """Both rods and both interface blocks in one FE model, sharing the
    interface node: the exact answer."""
    from fbsfast.models import frame

    na, ea, nma, pa, tipa, ia = component("a", 0.0, 0.5, 10, OFF_A, 0.01, 0)
    nb, eb, nmb, pb, tipb, ib = component("b", 0.5, 1.2, 14, OFF_B, 0.008, 14)
    # node ib of B becomes node ia of A; B's other nodes follow A's
    keep = [i for i in range(len(nb)) if i != ib]
    new = {old: len(na) + k for k, old in enumerate(keep)}
    new[ib] = ia
    nodes = np.vstack([na, nb[keep]])
    names = nma + [nmb[i] for i in keep]
    elements = list(ea) + [(new[i], new[j]) for i, j in eb]
    props = {k: np.concatenate([pa[k], pb[k]]) for k in pa}
    return frame(nodes, elements, node_names=names, eta=0.02, **props), tipa, tipb


@pytest.fixture(scope="module")
def fe_pair():
    A, na, names_a, tip_a = build("a", 0.0, 0.5, 10, OFF_A, 0.01, 0)
    B, nb, names_b, tip_b = build("b", 0.5, 1.2, 14, OFF_B, 0.008, 14)
    return A, B, tip_a, tip_b


def block_tables(prefix):
    """Triaxial sensors and X/Y/Z impacts at the three arm ends."""
    off = OFF_A if prefix == "a" else OFF_B
    labels, pos, dirs = [], [], []
    for k, o in enumerate(off):
        for d, e in zip(TRANS, np.eye(3)):
            labels.append(f"{prefix}P{k}:{d}")
            pos.append([0.5 + o[0], o[1], o[2]])
            dirs.append(e)
    ch = vpt.Channels(tuple(labels), np.array(pos), np.array(dirs), ("VP",) * 9)
    return ch, labels


def vp_frf(model, prefix, tip):
    """The component's FRF measured at the block (plus the free end's
    translations, passed through) and transformed to the VP at x = 0.5."""
    ch, labels = block_tables(prefix)
    tip_dofs = [f"{tip}:{d}" for d in TRANS]
    frf = model.frf(FREQ, labels + tip_dofs, labels + tip_dofs)
    pass_ch = vpt.Channels(tuple(tip_dofs), np.zeros((3, 3)), np.eye(3), (None,) * 3)
    both = vpt.Channels(ch.labels + pass_ch.labels, np.vstack([ch.positions, pass_ch.positions]),
                        np.vstack([ch.directions, pass_ch.directions]), ch.groups + pass_ch.groups)
    V = vpt.VPT(both, both, vpt.VirtualPoint("VP", [0.5, 0.0, 0.0]))
    return V, V.transform(frf), frf


def test_vpt_reproduces_the_true_6x6_driving_point_block(fe_pair):
    A, _, tip_a, _ = fe_pair
    V, Yq, _ = vp_frf(A, "a", tip_a)
    vp = [f"VP:{d}" for d in SIX]
    true = A.frf(FREQ, [f"aI:{d}" for d in SIX], [f"aI:{d}" for d in SIX]).data
    got = Yq.sel(vp, vp).data
    # block by block (m/N, rad/N·m and the mixed terms differ by orders of magnitude)
    for r in (slice(0, 3), slice(3, 6)):
        for c in (slice(0, 3), slice(3, 6)):
            err = np.linalg.norm(got[:, r, c] - true[:, r, c], axis=(1, 2)) / np.linalg.norm(true[:, r, c], axis=(1, 2))
            assert np.median(err) < 1e-4 and err.max() < 1e-3, (r, c, np.median(err), err.max())
    # the stiff block is consistent, and the transformed block is reciprocal
    c = V.consistency(A.frf(FREQ, V.channels.labels, V.impacts.labels))["VP"]
    assert c.sensor_overall.min() > 0.999 and c.impact_overall.min() > 0.999
    assert np.max(c.asymmetry) < 1e-6


def test_coupling_through_virtual_points_beats_translations_only(fe_pair):
    A, B, tip_a, tip_b = fe_pair
    exact_model, ta, tb = assembled()
    assert (ta, tb) == (tip_a, tip_b)
    outs = [f"{tip_b}:{d}" for d in TRANS]
    ins = [f"{tip_a}:{d}" for d in TRANS]
    exact = exact_model.frf(FREQ, outs, ins).data

    _, Aq, _ = vp_frf(A, "a", tip_a)
    _, Bq, _ = vp_frf(B, "b", tip_b)
    vp6 = [f"VP:{d}" for d in SIX]

    def couple(dofs_):
        asm = fbsfast.Assembly().add("A", Aq).add("B", Bq)
        asm.connect("A", dofs_, "B", dofs_)
        return asm.couple([f"B/{x}" for x in outs], [f"A/{x}" for x in ins]).data

    err6 = rel_err(couple(vp6), exact)
    err3 = rel_err(couple(vp6[:3]), exact)
    # the baseline: the true 6 DoFs of the interface node couple exactly
    node6 = [f"aI:{d}" for d in SIX]
    Af = A.frf(FREQ, node6 + ins, node6 + ins)
    Bf = B.frf(FREQ, [f"bI:{d}" for d in SIX] + outs, [f"bI:{d}" for d in SIX] + outs)
    asm = fbsfast.Assembly().add("A", Af).add("B", Bf)
    asm.connect("A", node6, "B", [f"bI:{d}" for d in SIX])
    err_true = rel_err(asm.couple([f"B/{x}" for x in outs], [f"A/{x}" for x in ins]).data, exact)
    assert err_true < 1e-6, err_true  # exact up to round-off (the stiff arms raise the condition number)
    assert err6 < 1e-2, err6  # measured 1.7e-3 (median over lines 8e-5)
    assert err3 > 0.5 and err3 > 100 * err6, (err3, err6)  # measured 13 (median 0.8)
    # a 6 × 6 spring between the virtual points: stiff enough, it equals the rigid joint
    Kj = np.diag([1e12] * 3 + [1e10] * 3) + 1e9 * (np.ones((6, 6)) - np.eye(6))
    asm = fbsfast.Assembly().add("A", Aq).add("B", Bq)
    asm.connect("A", vp6, "B", vp6, fbsfast.Spring(Kj))
    stiff = asm.couple([f"B/{x}" for x in outs], [f"A/{x}" for x in ins]).data
    assert rel_err(stiff, couple(vp6)) < 5e-2
    full = fbsfast.Assembly().add("A", Aq).add("B", Bq)
    full.connect("A", vp6, "B", vp6, fbsfast.Bushing(np.broadcast_to(Kj, (FREQ.size, 6, 6))))
    assert rel_err(full.couple([f"B/{x}" for x in outs], [f"A/{x}" for x in ins]).data, stiff) < 1e-10


def test_table_order_does_not_matter_and_reciprocity_is_kept(setup, rng):
    """Permutation: the same channels in another table order give the same
    VP FRF. Reciprocity: collocated sensors and impacts (the same table on
    both sides) keep a symmetric FRF matrix symmetric (T_f = T_uᵀ)."""
    ch, imp, vp, *_ = setup
    V = vpt.VPT(ch, ch, vp)
    assert rel_err(V.Tf["VP"], V.Tu["VP"].T) <= 1e-12
    A = crandn(rng, (6, 13, 13))
    Y = A + np.swapaxes(A, 1, 2)
    frf = fbsfast.FRF(np.arange(6.0), Y, ch.labels, ch.labels)
    out = V.transform(frf).data
    assert rel_err(np.swapaxes(out, 1, 2), out) <= 1e-12
    perm = rng.permutation(len(ch))
    shuffled = vpt.Channels(tuple(ch.labels[i] for i in perm), ch.positions[perm], ch.directions[perm],
                            tuple(ch.groups[i] for i in perm))
    W = vpt.VPT(shuffled, shuffled, vp)
    assert rel_err(W.transform(frf).sel(V.output_labels, V.input_labels).data, out) <= 1e-12


def test_pyfbs_rotation_convention_negates_rotations(setup, rng):
    ch, imp, vp, *_ = setup
    a = vpt.VPT(ch, imp, vp)
    b = vpt.VPT(ch, imp, vp, rotations="pyfbs")
    Y = crandn(rng, (4, 13, 10))
    ya, yb = a.transform(Y), b.transform(Y)
    s = np.array([1, 1, 1, -1, -1, -1, 1.0])  # VP X..RZ, then the passed-through channel
    t = np.array([1, 1, 1, -1, -1, -1, 1.0])
    assert rel_err(yb, s[None, :, None] * ya * t[None, None, :]) <= 1e-12
    with pytest.raises(ValueError, match="rotations must be"):
        vpt.VPT(ch, imp, vp, rotations="left")


def test_sensitivity_to_a_6x6_joint_between_virtual_points(fe_pair):
    """scale.<joint> of a full 6 × 6 Spring: analytic = central difference."""
    from fbsfast import sensitivity as S

    A, B, tip_a, tip_b = fe_pair
    _, Aq, _ = vp_frf(A, "a", tip_a)
    _, Bq, _ = vp_frf(B, "b", tip_b)
    vp6 = [f"VP:{d}" for d in SIX]
    Kj = np.diag([1e7] * 3 + [1e5] * 3) + 1e4 * (np.ones((6, 6)) - np.eye(6))
    asm = fbsfast.Assembly().add("A", Aq).add("B", Bq).connect("A", vp6, "B", vp6, fbsfast.Spring(Kj), name="joint")
    outs, ins = [f"B/{tip_b}:+Z"], [f"A/{tip_a}:+Z", f"A/{tip_a}:+Y"]
    sen = asm.sensitivity(outs, ins, ["scale.joint"])
    h = 1e-5
    fd = (S.apply(asm, {"scale.joint": 1 + h}).couple(outs, ins).data
          - S.apply(asm, {"scale.joint": 1 - h}).couple(outs, ins).data) / (2 * h)
    assert np.linalg.norm(fd - sen.derivatives[0]) <= 1e-6 * np.linalg.norm(fd)
    with pytest.raises(ValueError, match="full matrix.*scale.joint"):
        asm.sensitivity(outs, ins, ["stiffness.joint"])
