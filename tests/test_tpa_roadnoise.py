"""Component TPA on the road-noise generator's operating run: identified
blocked forces against the exact ones of the source's own matrices (in situ,
free velocity, through virtual points, CSD), the transfer to a modified body
against its exact assembly, and the automatic regularisation under 1 % noise
against the best fixed truncation found by exhaustive search."""

import numpy as np
import pytest

import fbsfast
from fbsfast import tpa
from fbsfast.datasets import road_noise


@pytest.fixture(scope="module")
def ds():
    return road_noise("S", seed=3)


@pytest.fixture(scope="module")
def run(ds):
    return ds.operating(n_cases=5, seed=1)


def _per_line(a, b):
    """The largest relative error of any line (Frobenius over a line)."""
    axes = tuple(range(1, a.ndim))
    return float(np.max(np.linalg.norm(a - b, axis=axes) / np.linalg.norm(b, axis=axes)))


def test_in_situ_blocked_forces_are_exact(ds, run):
    F = tpa.blocked_forces(ds.assembly(), run.responses_exact, run.interface, indicators=run.indicators,
                           validation=run.validation)
    err = _per_line(F.values, run.blocked_forces)
    assert err < 1e-8, err
    assert F.validation.relative_error.max() < 1e-8
    assert F.validation.consistency.min() > 1 - 1e-12


def test_free_velocity_blocked_forces_are_exact(run):
    F = tpa.free_velocity(run.source_frf, run.free_velocity)
    assert _per_line(F.values, run.blocked_forces) < 1e-8


def test_blocked_forces_through_virtual_points(ds, run):
    """A virtual point at every connection point, translations in rotated
    axes: the VP forces are the exact blocked forces in those axes."""
    g = ds.geometry
    rows, points = [], []
    c, s = np.cos(0.3), np.sin(0.3)
    axes = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])
    for lab in run.interface:
        node = lab.rsplit(":", 1)[0]
        p = g.position(lab)
        d = np.eye(3)["XYZ".index(lab[-1])]
        row = {"Name": lab, "Grouping": node}
        row.update({f"Position_{i + 1}": p[i] for i in range(3)})
        row.update({f"Direction_{i + 1}": d[i] for i in range(3)})
        rows.append(row)
        if node not in [q.name for q in points]:
            points.append(fbsfast.VirtualPoint(node, p, axes=axes, group=node, dofs=("X", "Y", "Z")))
    vpt = fbsfast.VPT(rows, rows, points)
    F = tpa.blocked_forces(ds.assembly(), run.responses_exact, run.interface, indicators=run.indicators, vpt=vpt)
    # back onto the interface DoFs: f_b = T_f f_vp, block by block
    back = np.zeros_like(run.blocked_forces)
    idx = {lab: i for i, lab in enumerate(run.interface)}
    col = {lab: j for j, lab in enumerate(F.labels)}
    for q in points:
        mine = [lab for lab in run.interface if lab.startswith(q.name + ":")]
        vp = [lab for lab in F.labels if lab.startswith(q.name)]
        Tf = vpt.Tf[q.name]
        back[:, [idx[x] for x in mine]] = np.einsum("ij,kjc->kic", Tf, F.values[:, [col[x] for x in vp]])
    assert _per_line(back, run.blocked_forces) < 1e-8


def test_transfer_to_the_modified_body_is_exact(ds, run):
    F = tpa.blocked_forces(ds.assembly(), run.responses_exact, run.interface, indicators=run.indicators)
    pred = F.predict(run.assembly2(), run.targets)
    assert pred.channels == tuple(run.targets)
    assert _per_line(pred.data, run.targets_exact2.data) < 1e-8
    # the same forces on the original body reproduce its own target responses
    same = F.predict(ds.assembly(), run.targets)
    assert _per_line(same.data, run.responses_exact.sel(run.targets).data) < 1e-8
    paths = F.contributions(run.assembly2(), run.targets)
    assert _per_line(paths.total(), run.targets_exact2.data) < 1e-8
    ranking = paths.ranking(run.targets[0], by="group")
    assert len(ranking) == len({x.rsplit(":", 1)[0] for x in run.interface})


def test_csd_blocked_forces_and_transfer_are_exact(ds, run):
    F = tpa.blocked_forces(ds.assembly(), run.responses_csd, run.interface, indicators=run.indicators)
    assert F.data.is_csd
    # S_ff = X S Xᴴ meets the rounding of the coupled FRFs squared by the
    # condition (κ ≈ 2.5e5 at 1 Hz, the rigid-body range): per line no worse
    # than the per-line numpy expression, and 1e-8 where κ < 1e5
    Yc = ds.assembly().couple(run.indicators, run.interface).data
    P = np.linalg.pinv(Yc)
    ref = P @ run.responses_csd.sel(run.indicators).data @ P.conj().transpose(0, 2, 1)

    def err(a):
        return np.linalg.norm(a - run.blocked_csd, axis=(1, 2)) / np.linalg.norm(run.blocked_csd, axis=(1, 2))

    ours, numpy_err = err(F.values), err(ref)
    assert np.all(ours <= np.maximum(1e-8, 10 * numpy_err))
    assert ours[np.linalg.cond(Yc) < 1e5].max() < 1e-8
    St = F.predict(run.assembly2(), run.targets)
    assert _per_line(St.data, run.targets_csd2.data) < 1e-7
    assert np.linalg.eigvalsh(St.data).min() > -1e-10 * np.abs(St.data).max()
    rms = St.band_rms((20.0, 200.0))
    assert np.allclose(rms, run.targets_csd2.band_rms((20.0, 200.0)), rtol=1e-8)


def test_automatic_regularisation_is_no_worse_than_the_best_fixed_truncation():
    """1 % noise on the operating responses and on the FRFs, indicators away
    from the interface (κ ≈ 700): the parameter chosen per line gives a
    target prediction error on the modified body (median over lines, in dB)
    no worse than the best single TSVD rank over all lines, found by
    exhaustive search — Tikhonov and TSVD with the L-curve, and GCV within a
    few per cent (a statistical criterion, it wins on some seeds and loses on
    others). Measured (seed 3): best fixed rank 11, 0.0798 dB; Tikhonov GCV
    0.0820, L-curve 0.0754; TSVD L-curve (the rank at the Tikhonov corner)
    0.0775; TSVD GCV 0.0791. Seeds 4 and 5: best 0.0790 and 0.0967; Tikhonov
    GCV 0.0747 and 0.0935; TSVD GCV 0.0780 and 0.1045 (the discrete GCV)."""
    noisy_ds = road_noise("S", seed=3, noise=0.01)
    run = noisy_ds.operating(n_cases=6, seed=2, noise=0.01)
    ind = [c for c in run.indicators if c not in set(run.interface)]
    Yc = noisy_ds.assembly().couple(ind, run.interface)
    Y2 = run.assembly2().couple(run.targets, run.interface)
    truth = run.targets_exact2.auto()

    def err_db(**kw):
        F = tpa.blocked_forces(Yc, run.responses, indicators=ind, **kw)
        return float(np.median(np.abs(10 * np.log10(F.predict(Y2).auto() / truth))))

    fixed = {r: err_db(rank=r) for r in range(1, len(run.interface) + 1)}
    best = min(fixed.values())
    gcv, lcurve = err_db(method="tikhonov", choice="gcv"), err_db(method="tikhonov", choice="lcurve")
    tsvd_gcv, tsvd_lcurve = err_db(method="tsvd", choice="gcv"), err_db(method="tsvd", choice="lcurve")
    print(f"fixed {fixed}; best {best:.4f} dB; tikhonov gcv {gcv:.4f}, lcurve {lcurve:.4f}; "
          f"tsvd gcv {tsvd_gcv:.4f}, lcurve {tsvd_lcurve:.4f}")
    assert lcurve <= best and tsvd_lcurve <= best
    assert gcv <= 1.05 * best and tsvd_gcv <= 1.1 * best
