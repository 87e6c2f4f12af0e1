"""The road-noise operating run: the blocked-force identities (in situ, free
velocity, transfer to a modified receiver) against direct solves, the loads'
statistics, seeds, noise and bad arguments."""

import dataclasses
import importlib

import numpy as np
import pytest

from fbsfast.data.operating import Operating
from fbsfast.datasets import BodyModification, OperatingRun, operating_run, road_noise
from fbsfast.models.road import iso8608

roadnoise = importlib.import_module("fbsfast.datasets.roadnoise")


def per_line(a, b):
    """The largest relative error per line (Frobenius norm over channels × cases)."""
    return float(np.max(np.linalg.norm(a - b, axis=(1, 2)) / np.linalg.norm(b, axis=(1, 2))))


def herm(a):
    return a.conj().transpose(0, 2, 1)


@pytest.fixture(scope="module")
def ds():
    return road_noise("S")


@pytest.fixture(scope="module")
def op(ds):
    return ds.operating(n_cases=5, seed=3)


def stiffness(ds):
    """Each connector DoF's stiffness per line, in the order of the interface."""
    return np.concatenate([np.asarray(c[4].stiffness(ds.freq, c[1])) for c in ds.connections], axis=1)


def test_the_run_has_the_shapes_and_labels_of_the_brief(ds, op):
    assert isinstance(op, OperatingRun)
    nf, nb = ds.freq.size, ds.interface_dofs
    assert op.patch_inputs == ["A/ti_l:INP:+Z", "A/ti_l:INP:+RX"]
    assert op.patch_loads.shape == (nf, 2, 5) and op.patch_csd.shape == (nf, 2, 2)
    assert op.interface == [f"B/{x}" for x in ds.B.inputs]  # the receiver side of every connector
    assert op.blocked_forces.shape == (nf, nb, 5) and op.blocked_csd.shape == (nf, nb, nb)
    groups = [op.indicators, op.validation, op.targets]
    assert sum(map(len, groups)) == len(set(op.channels))  # no channel in two groups
    assert len(op.indicators) >= 2.5 * nb and set(op.interface) <= set(op.indicators)
    assert op.targets[0] == "B/mic:reri:S" and 3 <= len(op.targets) <= 4 and len(op.validation) >= 3
    assert {x[2:] for x in op.channels} <= set(ds.B.outputs)
    assert all(x.startswith("B/") for x in op.channels)
    for o, kind in ((op.responses, "spectra"), (op.responses_exact, "spectra"), (op.responses_csd, "csd")):
        assert isinstance(o, Operating) and o.kind == kind and o.quantity == "mixed"
        assert list(o.channels) == op.channels
    assert op.free_velocity.channels == tuple(op.interface) and op.free_velocity.n_cases == 5
    assert list(op.source_frf.outputs) == op.interface == list(op.source_frf.inputs)
    assert op.B2.outputs == ds.B.outputs and op.B2.inputs == ds.B.inputs
    assert list(op.targets_exact2.channels) == op.targets == list(op.targets_csd2.channels)
    # pseudo-forces: at the link and strut tips, inputs of A (so the coupling can use them)
    assert set(x[2:] for x in op.pseudo_points) <= set(ds.A.inputs)
    assert [x[2:] for x in op.pseudo_points] == [x for c in ds.connections for x in c[1]]
    assert "operating_run" in roadnoise.__all__ and "OperatingRun" in roadnoise.__all__


def test_the_blocked_forces_reproduce_the_receiver_responses_in_situ(ds, op):
    """u_R = Y_C[R, b] f_bl with the coupled vehicle's FRFs (the components
    coupled by fbsfast), against the direct solve of the assembled model."""
    Yc = ds.assembly().couple(op.channels, op.interface)
    assert per_line(Yc.data @ op.blocked_forces, op.responses_exact.data) < 1e-8
    # the CSD form: Y_C S_bl Y_Cᴴ = S_uu
    assert per_line(Yc.data @ op.blocked_csd @ herm(Yc.data), op.responses_csd.data) < 1e-8
    # and the blocked forces are not a trivial answer: holding the ends fixed is not the free motion
    assert per_line(op.blocked_forces, stiffness(ds)[:, :, None] * op.free_velocity.data) > 0.1


def test_the_blocked_forces_are_the_free_velocity_through_the_source_receptance(ds, op):
    """f_bl = Y_S[b, b]⁻¹ u_free; Y_S (direct solve with massless connector
    ends) = Y_A[a, a] + K⁻¹ per DoF (A's modal FRF); u_free = Y_A[a, patch] f."""
    f_bl = np.linalg.solve(op.source_frf.data, op.free_velocity.data)
    assert per_line(f_bl, op.blocked_forces) < 1e-8
    a = [x for c in ds.connections for x in c[1]]
    Ya = ds.A.sel(outputs=a, inputs=a).data
    Ys = Ya + np.stack([np.diag(1 / k) for k in stiffness(ds)])
    assert per_line(op.source_frf.data, Ys) < 1e-8
    u_a = ds.A.sel(outputs=a, inputs=[x[2:] for x in op.patch_inputs]).data @ op.patch_loads
    assert per_line(op.free_velocity.data, u_a) < 1e-8  # massless ends: x_b = x_a


def test_the_blocked_forces_transfer_to_a_modified_body(ds, op):
    """The component-TPA transfer: Y_C2[targets, b] f_bl with the vehicle
    coupled on the modified body B2 equals the A + B2 direct solve."""
    Yc2 = op.assembly2().couple(op.targets, op.interface)
    assert per_line(Yc2.data @ op.blocked_forces, op.targets_exact2.data) < 1e-8
    assert per_line(Yc2.data @ op.blocked_csd @ herm(Yc2.data), op.targets_csd2.data) < 1e-8
    # the body is really modified: the targets move, and B2's own FRFs differ from B's
    assert per_line(op.targets_exact2.data, op.responses_exact.sel(op.targets).data) > 0.1
    assert per_line(op.B2.data, ds.B.data) > 0.1
    # the source's connectors are kept (the same objects)
    assert [c.connector for c in op.assembly2().connections] == [c[4] for c in ds.connections]


def test_a_neutral_modification_gives_the_dataset_body_back(ds):
    run = ds.operating(n_cases=1, modified_body=BodyModification(stiffness_scale=1.0, added_mass=0.0))
    assert per_line(run.B2.data, ds.B.data) < 1e-10
    assert per_line(run.targets_exact2.data, run.responses_exact.sel(run.targets).data) < 1e-10


def test_the_modification_scales_only_the_region_and_leaves_the_dataset_alone(ds, op):
    K0 = ds.models["B"].K.toarray()
    K2 = op.B2_model.K.toarray()
    assert np.abs(K2 - K2.T).max() <= 1e-12 * np.abs(K2).max()
    changed = np.abs(K2 - K0) > 1e-9 * np.abs(K0).max()
    nodes = {ds.models["B"].dofs[i].split(":")[0] for i in np.flatnonzero(changed.any(axis=1))}
    xs = {n: ds.geometry.position(f"B/{n}")[0] for n in nodes}
    assert nodes and min(xs.values()) >= 0.5 * 1.8 - 1e-9  # only the front half's panels
    # the node-to-node blocks (the springs' −k₃) inside the region are scaled by 0.6, the others kept
    node = np.array([x.split(":")[0] for x in ds.models["B"].dofs])
    front = np.array([ds.geometry.position(f"B/{n}")[0] >= 0.9 - 1e-9 for n in node])
    between = (node[:, None] != node[None, :]) & (np.abs(K0) > 0)
    inside = between & front[:, None] & front[None, :]
    assert inside.any() and (between & ~inside).any()
    np.testing.assert_allclose(K2[inside] / K0[inside], 0.6, rtol=1e-12)
    np.testing.assert_array_equal(K2[between & ~inside], K0[between & ~inside])
    # translations stay free (the springs are scaled as whole elements)
    for d in range(3):
        t = np.array([1.0 if x.endswith(("+X", "+Y", "+Z")[d]) else 0.0 for x in ds.models["B"].dofs])
        assert np.abs((K2 - K0) @ t).max() < 1e-9 * np.abs(K0).max()
    added = op.B2_model.M.diagonal() - ds.models["B"].M.diagonal()
    assert np.isclose(added.sum(), 4 * 3 * 1.5)
    road_noise_again = road_noise("S")  # the dataset's own body was not modified in place
    np.testing.assert_array_equal(ds.models["B"].K.toarray(), road_noise_again.models["B"].K.toarray())


def test_the_responses_csd_is_the_coupled_frf_through_the_patch_csd(ds, op):
    Yc = ds.assembly().couple(op.channels, op.patch_inputs).data
    assert per_line(Yc @ op.patch_csd @ herm(Yc), op.responses_csd.data) < 1e-10
    S = op.responses_csd.data
    assert np.array_equal(S, herm(S)) and np.all(np.einsum("kii->ki", S).real > 0)


def test_the_patch_loads_follow_the_road_psd(ds):
    run = ds.operating(n_cases=400, seed=11, road_class="D", speed=25.0)
    df = ds.freq[1] - ds.freq[0]
    G = iso8608(ds.freq, "D", 25.0, quantity="displacement")
    # vertical force = contact stiffness × road displacement, a random phase of amplitude √(G Δf)
    np.testing.assert_allclose(run.patch_csd[:, 0, 0].real, roadnoise.K_CONTACT**2 * G, rtol=1e-12)
    expected = np.broadcast_to((roadnoise.K_CONTACT**2 * G * df)[:, None], (G.size, run.n_cases))
    np.testing.assert_allclose(np.abs(run.patch_loads[:, 0, :]) ** 2, expected, rtol=1e-10)
    # the force and the roll moment are partially coherent
    S = run.patch_csd
    coh = np.abs(S[:, 0, 1]) ** 2 / (S[:, 0, 0].real * S[:, 1, 1].real)
    assert np.all((coh > 0.05) & (coh < 0.9))
    # the ensemble CSD of 400 cases approaches patch_csd Δf: no bias over the 512 lines (~ 0.05/√512),
    # a scatter per line ~ 1/√400
    est = run.patch_loads @ herm(run.patch_loads) / run.n_cases / df
    d = np.einsum("kii->ki", S).real
    e = (est - S) / np.sqrt(d[:, :, None] * d[:, None, :])
    assert np.abs(e.mean(axis=0)).max() < 0.01
    assert 0.005 < np.abs(e).mean(axis=0)[[0, 1, 1], [1, 0, 1]].min() and np.abs(e).mean(axis=0).max() < 0.1


def test_seeds_are_reproducible_and_change_only_the_realisations(ds, op):
    again = ds.operating(n_cases=5, seed=3)
    for name in ("patch_loads", "blocked_forces"):
        np.testing.assert_array_equal(getattr(again, name), getattr(op, name))
    np.testing.assert_array_equal(again.responses.data, op.responses.data)
    other = ds.operating(n_cases=5, seed=4)
    assert not np.allclose(other.patch_loads, op.patch_loads)
    np.testing.assert_array_equal(other.patch_csd, op.patch_csd)
    np.testing.assert_array_equal(other.blocked_csd, op.blocked_csd)
    np.testing.assert_array_equal(other.responses_csd.data, op.responses_csd.data)


def test_noise_changes_the_responses_only(ds, op):
    noisy = ds.operating(n_cases=5, seed=3, noise=0.05)
    np.testing.assert_array_equal(noisy.responses_exact.data, op.responses_exact.data)
    np.testing.assert_array_equal(noisy.blocked_forces, op.blocked_forces)
    np.testing.assert_array_equal(noisy.patch_loads, op.patch_loads)
    np.testing.assert_array_equal(op.responses.data, op.responses_exact.data)  # noise=0: nothing added
    rel = noisy.responses.data / noisy.responses_exact.data - 1
    assert 0.04 < np.std(rel) < 0.06  # relative complex Gaussian of std 0.05
    assert noisy.noise == 0.05


def test_pseudo_forces_at_the_source_reproduce_the_receiver(ds, op):
    """The pseudo points span the interface: forces fitted there on the
    indicators predict the validation and target channels (exact data)."""
    asm = ds.assembly()
    Yi = asm.couple(op.indicators, op.pseudo_points).data
    Yv = asm.couple(op.validation + op.targets, op.pseudo_points).data
    f_ps = np.linalg.pinv(Yi) @ op.responses_exact.sel(op.indicators).data
    assert per_line(Yv @ f_ps, op.responses_exact.sel(op.validation + op.targets).data) < 1e-6


def test_the_method_and_the_function_agree(ds, op):
    run = operating_run(ds, n_cases=5, seed=3)
    np.testing.assert_array_equal(run.blocked_forces, op.blocked_forces)


@pytest.mark.parametrize("kwargs, name", [
    ({"n_cases": 0}, "n_cases"), ({"n_cases": -2}, "n_cases"), ({"n_cases": 2.5}, "n_cases"),
    ({"n_cases": True}, "n_cases"), ({"noise": -0.1}, "noise"), ({"noise": float("nan")}, "noise"),
    ({"road_class": "Z"}, "road_class"), ({"road_class": -1.0}, "road_class"), ({"speed": 0.0}, "speed"),
    ({"modified_body": "softer"}, "modified_body"),
    ({"modified_body": BodyModification(stiffness_scale=0.0)}, "modified_body.stiffness_scale"),
    ({"modified_body": BodyModification(region=(0.8, 0.2))}, "modified_body.region"),
    ({"modified_body": BodyModification(added_mass=-1.0)}, "modified_body.added_mass"),
    ({"modified_body": BodyModification(n_masses=-1)}, "modified_body.n_masses"),
])
def test_bad_arguments_are_refused_by_name(ds, kwargs, name):
    with pytest.raises(ValueError, match=name):
        ds.operating(**kwargs)


def test_an_xl_dataset_is_refused(ds):
    with pytest.raises(ValueError, match="XL"):
        operating_run(dataclasses.replace(ds, size="XL"))


def test_the_cabin_pressure_has_a_physical_level(ds):
    """Issue 31 E2: under an ISO C road at 20 m/s the cabin was at 9,300 Pa RMS (173 dB re 20 µPa): the
    body's rigid-body motion pumped the closed cavity. The air feels only the panels' deformation
    (the pressure coefficients are orthogonal to every rigid-body motion of the body), and the level is
    a car's, 60–90 dB re 20 µPa."""
    mck = ds.models["B"]
    labels, c = list(mck.dofs), ds.mic_coefficients
    pos = {lab.split(":")[0]: ds.geometry.position(f"B/{lab.split(':')[0]}") for lab in labels}
    for k in range(6):  # x, y, z translations; rotations about x, y, z through the body's origin
        u = np.zeros(len(labels))
        for n, lab in enumerate(labels):
            node, d = lab.split(":")
            e = np.eye(3)[k] if k < 3 else np.cross(np.eye(3)[k - 3], pos[node])
            u[n] = e["XYZ".index(d[-1])]
        assert abs(c @ u) <= 1e-10 * np.abs(c).sum() * max(1.0, np.abs(u).max()), k
    run = ds.operating(n_cases=8, seed=0, road_class="C", speed=20.0)
    mic = run.targets_csd2.sel(["B/mic:reri:S"])
    p_rms = np.sqrt(np.sum(mic.auto()[:, 0].real) * (ds.freq[1] - ds.freq[0]))
    spl = 20 * np.log10(p_rms / 20e-6)
    assert 60 <= spl <= 90, (p_rms, spl)
    # and the spectra of the run (random phases, 8 cases) give the same level as its expected CSD
    spectra = np.sqrt(run.targets_exact2.sel(["B/mic:reri:S"]).auto()[:, 0].sum())
    assert abs(20 * np.log10(spectra / p_rms)) < 0.1, (spectra, p_rms)
