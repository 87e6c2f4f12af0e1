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
