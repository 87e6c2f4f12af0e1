"""Assemblies of labelled substructures against directly assembled models."""

import numpy as np
import pytest

import fbsfast
from fbsfast import FRF, Assembly, Bushing, Rigid, Spring
from fbsfast.models import chain, dynamic_stiffness, primal_assembly

NF = 300
FREQ = np.linspace(2.0, 250.0, NF)


def rel(a, b):
    return float(np.max(np.linalg.norm(a - b, axis=(-2, -1)) / np.linalg.norm(b, axis=(-2, -1))))


def bushing_k(freq):
    """A frequency-dependent complex stiffness: stiffening with frequency, 8 % loss."""
    return 4e4 * (1 + (freq / 150.0) ** 2) * (1 + 0.08j)


@pytest.fixture(scope="module")
def three_chains():
    """A (4 masses) — rigid — B (5) — bushing K(ω) — C (3); exact assembly."""
    parts = {"A": chain(4, seed=1), "B": chain(5, mass=0.7, stiffness=2e5, seed=2), "C": chain(3, mass=1.3, seed=3)}
    labels = {k: [f"{k}{i}:+X" for i in range(v[0].shape[0])] for k, v in parts.items()}
    frfs = {k: FRF(FREQ, np.linalg.inv(dynamic_stiffness(*v, FREQ)), labels[k], labels[k]) for k, v in parts.items()}
    sizes = [v[0].shape[0] for v in parts.values()]
    n = sum(sizes)
    Z = np.zeros((NF, n, n), complex)
    o = 0
    for v, s in zip(parts.values(), sizes):
        Z[:, o:o + s, o:o + s] = dynamic_stiffness(*v, FREQ)
        o += s
    b_last, c_first = 4 + 5 - 1, 4 + 5
    e = np.zeros(n)
    e[b_last], e[c_first] = 1.0, -1.0
    Z = Z + bushing_k(FREQ)[:, None, None] * np.outer(e, e)[None]
    exact = primal_assembly(Z, [(3, 4)])  # A3 and B0 rigidly joined
    names = [f"{k}/{x}" for k in parts for x in labels[k]]
    return frfs, exact, names


def build(frfs):
    asm = Assembly()
    for k, f in frfs.items():
        asm.add(k, f)
    asm.connect("A", ["A3:+X"], "B", ["B0:+X"], Rigid(), name="joint")
    asm.connect("B", ["B4:+X"], "C", ["C0:+X"], Bushing(bushing_k(FREQ), freq=FREQ), name="bushing")
    return asm


def test_three_substructure_chain_equals_the_assembled_model(three_chains):
    frfs, exact, names = three_chains
    asm = build(frfs)
    Yc = asm.couple(names, names)
    assert Yc.outputs == tuple(names)
    assert rel(Yc.data, exact) < 1e-9
    # the same numbers as lm_fbs on the equivalent Boolean matrices
    n = len(names)
    Bu = fbsfast.signed_boolean([(3, 4), (8, 9)], n)
    G = np.stack([np.zeros(NF), 1.0 / bushing_k(FREQ)], axis=1)
    ref = fbsfast.lm_fbs([f.data for f in frfs.values()], Bu, interface_flexibility=G)
    assert rel(Yc.data, ref) < 1e-12
    # a few requested blocks, by plain labels where unique
    sub = asm.couple(["C2:+X", "A/A0:+X"], ["B2:+X"])
    idx_o, idx_i = [names.index("C/C2:+X"), names.index("A/A0:+X")], [names.index("B/B2:+X")]
    assert rel(sub.data, exact[:, idx_o][:, :, idx_i]) < 1e-9
    assert sub.outputs == ("C/C2:+X", "A/A0:+X")


def test_decoupling_recovers_the_removed_component(three_chains):
    frfs, _, _ = three_chains
    asm = Assembly().add("A", frfs["A"]).add("B", frfs["B"]).connect("A", "A3:+X", "B", "B0:+X")
    labels = [f"A/{x}" for x in frfs["A"].outputs] + [f"B/{x}" for x in frfs["B"].outputs]
    AB = asm.couple(labels, labels)
    plain = [x.partition("/")[2] for x in labels]
    AB = FRF(AB.freq, AB.data, plain, plain)
    # remove B, compatibility at all of B's DoFs (extended interface)
    Ya = fbsfast.decouple(AB, frfs["B"], None, list(frfs["A"].outputs), list(frfs["A"].outputs))
    assert rel(Ya.data, frfs["A"].data) < 1e-8


def test_path_contributions_sum_to_the_total_and_interface_forces_match_a_direct_solve(three_chains):
    frfs, _, names = three_chains
    asm = build(frfs)
    rng = np.random.default_rng(4)
    f = rng.standard_normal((NF, 2)) + 1j * rng.standard_normal((NF, 2))
    inputs = ["A/A0:+X", "B/B2:+X"]
    pc = asm.path_contributions("C/C2:+X", inputs, f)
    assert np.allclose(pc.direct + pc.by_pair.sum(axis=1), pc.total, rtol=1e-12, atol=0)
    assert np.allclose(pc.by_connection.sum(axis=1), pc.by_pair.sum(axis=1), rtol=1e-12, atol=0)
    H = asm.couple(["C/C2:+X"], inputs).data[:, 0, :]
    assert np.max(np.abs(pc.total - np.einsum("kq,kq->k", H, f)) / np.abs(pc.total)) < 1e-10
    assert np.allclose(pc.direct, 0)  # C is not loaded directly
    assert [r[0] for r in pc.ranking][0] in ("joint", "bushing")
    assert abs(sum(r[2] for r in pc.ranking) - 1) < 1e-12
    # interface forces: the bushing force is K (u_B4 − u_C0) of the coupled response
    lam = asm.interface_forces(inputs, f)
    u = asm.response(["B/B4:+X", "C/C0:+X"], inputs, f)
    bush = bushing_k(FREQ) * (u[:, 0] - u[:, 1])
    assert np.max(np.abs(lam[:, 1] - bush) / np.abs(bush)) < 1e-9
    # and C's equilibrium: its DoF C0 carries the bushing force, C is otherwise free
    uc = frfs["C"].data[:, :, 0] * lam[:, 1:2]
    Hc = asm.couple(["C/C0:+X", "C/C1:+X", "C/C2:+X"], inputs).data
    assert np.max(np.abs(uc - np.einsum("kpq,kq->kp", Hc, f))) / np.max(np.abs(uc)) < 1e-9
    T = asm.transmissibility(inputs)
    assert T.outputs == ("joint:A3:+X>B0:+X", "bushing:B4:+X>C0:+X")
    assert np.allclose(np.einsum("kmq,kq->km", T.data, f), lam, rtol=1e-12)


@pytest.mark.parametrize("s", [1e-300, 1e-200, 1e200, 1e300])
def test_path_contributions_and_their_ranking_scale_with_the_spectrum(three_chains, s):
    # issue 31: the ranking's RMS squared the contributions (inf/NaN at 1e300, 0 at 1e-300)
    asm = build(three_chains[0])
    rng = np.random.default_rng(5)
    f = rng.standard_normal((NF, 2)) + 1j * rng.standard_normal((NF, 2))
    inputs = ["A/A0:+X", "B/B2:+X"]
    ref = asm.path_contributions("C/C2:+X", inputs, f)
    pc = asm.path_contributions("C/C2:+X", inputs, f * s)
    assert [r[0] for r in pc.ranking] == [r[0] for r in ref.ranking]
    for (_, rms, share), (_, rms0, share0) in zip(pc.ranking, ref.ranking):
        assert np.isfinite(rms) and (rms > 0) == (rms0 > 0)   # the joint's output term is exactly 0
        assert abs(rms / s - rms0) <= 1e-12 * rms0
        assert abs(share - share0) < 1e-12
    # the spectra themselves scale with the input
    assert np.max(np.abs(pc.total / s - ref.total)) <= 1e-12 * np.max(np.abs(ref.total))


def test_operating_psd_and_band_rms(three_chains):
    frfs, _, _ = three_chains
    asm = build(frfs)
    rng = np.random.default_rng(5)
    A = rng.standard_normal((NF, 2, 2)) + 1j * rng.standard_normal((NF, 2, 2))
    Sf = A @ A.conj().transpose(0, 2, 1)  # Hermitian positive input PSD
    out = ["C/C2:+X", "A/A1:+X"]
    S = asm.response_psd(out, ["A/A0:+X", "B/B2:+X"], Sf)
    H = asm.couple(out, ["A/A0:+X", "B/B2:+X"]).data
    assert np.allclose(S, H @ Sf @ H.conj().transpose(0, 2, 1))
    assert np.allclose(S, S.conj().transpose(0, 2, 1))
    rms = fbsfast.band_rms(FREQ, S[:, 0, 0].real, (10.0, 100.0))
    sel = (FREQ >= 10) & (FREQ <= 100)
    assert rms == pytest.approx(np.sqrt(np.trapezoid(S[sel, 0, 0].real, FREQ[sel])), rel=1e-12)


def test_connector_forms():
    lab = ["P:+X", "P:+Y", "P:+RZ"]
    f = np.array([1.0, 2.0])
    k = Spring({"X": 1e6, "Y": 2e6, "RZ": 3e3}, loss_factor=0.1).stiffness(f, lab)
    assert np.allclose(k[1], np.array([1e6, 2e6, 3e3]) * (1 + 0.1j))
    with pytest.raises(ValueError, match="no value for direction 'RZ'"):
        Spring({"X": 1, "Y": 2}).stiffness(f, lab)
    with pytest.raises(ValueError, match="non-zero"):
        Spring(0.0).flexibility(f, lab)
    full = np.array([np.diag([1.0, 2.0, 4.0]) + 0.5, np.diag([1.0, 2.0, 4.0]) + 0.5]).astype(complex)
    g = Bushing(full).flexibility(f, lab)
    assert np.allclose(g @ full, np.eye(3)[None])
    with pytest.raises(ValueError, match="3 lines but the assembly has 2"):
        Bushing(np.ones(3)).stiffness(f, lab)
    K = bushing_k(FREQ)
    rng = np.random.default_rng(6)
    xs, xt = rng.standard_normal(NF) + 1j, rng.standard_normal(NF) - 2j
    assert np.allclose(fbsfast.mount_stiffness(K * (xs - xt), xs, xt), K)
    with pytest.raises(ValueError, match="zero at line 0"):
        fbsfast.mount_stiffness(np.ones(2), np.ones(2), np.ones(2))


def test_per_direction_springs_and_a_ground_connection_match_a_direct_solve():
    """Two 2-DoF (X, Y) point masses joined by per-direction springs, the first
    also held to the ground in Y by a spring."""
    m1, m2 = np.diag([1.0, 1.0]), np.diag([2.0, 2.0])
    Ka = np.array([[3e4, -1e4], [-1e4, 5e4]])
    Ca = 1e-4 * Ka
    Kb = np.array([[2e4, 0.0], [0.0, 2.5e4]])
    Cb = 2e-4 * Kb
    la, lb = ["a:+X", "a:+Y"], ["b:+X", "b:+Y"]
    A = FRF(FREQ, np.linalg.inv(dynamic_stiffness(m1, Ca, Ka, FREQ)), la, la)
    B = FRF(FREQ, np.linalg.inv(dynamic_stiffness(m2, Cb, Kb, FREQ)), lb, lb)
    kx, ky, kg = 1e5, 3e4 * (1 + 0.05j), 7e3
    asm = Assembly().add("A", A).add("B", B)
    asm.connect("A", la, "B", lb, Spring({"X": kx, "Y": ky}))
    asm.connect("A", ["a:+Y"], None, connector=Spring(kg))
    M = np.zeros((4, 4))
    M[:2, :2], M[2:, 2:] = m1, m2
    C = np.zeros((4, 4))
    C[:2, :2], C[2:, 2:] = Ca, Cb
    K = np.zeros((4, 4), complex)
    K[:2, :2], K[2:, 2:] = Ka, Kb
    for i, k in ((0, kx), (1, ky)):
        e = np.zeros(4)
        e[i], e[i + 2] = 1, -1
        K += k * np.outer(e, e)
    K[1, 1] += kg
    exact = np.linalg.inv(dynamic_stiffness(M, C, K, FREQ))
    dofs = ["A/a:+X", "A/a:+Y", "B/b:+X", "B/b:+Y"]
    assert rel(asm.couple(dofs, dofs).data, exact) < 1e-9


def test_measured_rectangular_frfs_couple_and_missing_ones_are_named(three_chains):
    frfs, exact, names = three_chains
    # B measured with all 5 outputs but excited only at its two interface DoFs and B2
    B = frfs["B"]
    Bm = B.sel(inputs=["B0:+X", "B4:+X", "B2:+X"])
    asm = Assembly().add("A", frfs["A"]).add("B", Bm).add("C", frfs["C"])
    asm.connect("A", ["A3:+X"], "B", ["B0:+X"])
    asm.connect("B", ["B4:+X"], "C", ["C0:+X"], Bushing(bushing_k(FREQ)))
    got = asm.couple(["B/B1:+X", "C/C1:+X"], ["A/A0:+X", "B/B2:+X"])
    io = [names.index("B/B1:+X"), names.index("C/C1:+X")]
    ii = [names.index("A/A0:+X"), names.index("B/B2:+X")]
    assert rel(got.data, exact[:, io][:, :, ii]) < 1e-9
    with pytest.raises(ValueError, match=r"input 'B/B1:\+X' is not an input of 'B'"):
        asm.couple(["C/C1:+X"], ["B/B1:+X"])


def test_label_errors_are_clear(three_chains):
    frfs, _, _ = three_chains
    asm = build(frfs)
    with pytest.raises(ValueError, match=r"unknown output 'B/B9:\+X'.*closest"):
        asm.couple(["B/B9:+X"], ["A/A0:+X"])
    two = Assembly().add("A", frfs["A"]).add("A2", frfs["A"])
    two.connect("A", "A3:+X", "A2", "A0:+X")
    with pytest.raises(ValueError, match="ambiguous"):
        two.couple(["A1:+X"], ["A/A0:+X"])
    with pytest.raises(ValueError, match="already in the assembly"):
        build(frfs).add("A", frfs["A"])
    with pytest.raises(ValueError, match=r"'A' has no DoF 'Q:\+X'"):
        Assembly().add("A", frfs["A"]).add("B", frfs["B"]).connect("A", ["Q:+X"], "B", ["B0:+X"])
    with pytest.raises(ValueError, match="has no connection"):
        Assembly().add("A", frfs["A"]).couple(["A/A0:+X"], ["A/A0:+X"])
    with pytest.raises(ValueError, match="300 lines but the assembly has|lines"):
        a = Assembly().add("A", frfs["A"]).add("B", frfs["B"])
        a.connect("A", "A3:+X", "B", "B0:+X", Bushing(np.ones(10)))
        a.couple(["A/A0:+X"], ["A/A0:+X"])
    bad = frfs["B"].copy()
    bad.data[17, 2, 1] = np.nan
    a = Assembly().add("A", frfs["A"]).add("B", bad).connect("A", "A3:+X", "B", "B0:+X")
    with pytest.raises(ValueError, match=r"'B': the FRF from input B1:\+X to output B2:\+X is not finite at line 17"):
        a.couple(["B/B2:+X"], ["B/B1:+X"])


def _peak_rss_reset() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _status_kb(key: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return 0


def test_streaming_an_hdf5_component_couples_with_bounded_memory(tmp_path):
    """B (a measured body: 96 outputs, 48 inputs, 2048 lines = 151 MB on disk)
    is read chunk by chunk: peak memory stays a fraction of the file, and the
    result equals the in-memory coupling of the same blocks."""
    import tracemalloc

    from fbsfast.io import HDF5Writer, open_hdf5, read_hdf5

    nf, no, ni, m = 2048, 96, 48, 6
    freq = np.linspace(1.0, 400.0, nf)
    outs = [f"b{i}:+Z" for i in range(no)]
    ins = [f"b{i}:+Z" for i in range(ni)]  # interface = the first m, all outputs too
    rng = np.random.default_rng(7)
    path = tmp_path / "body.h5"
    with HDF5Writer(path, freq, outs, ins, chunk_lines=64) as w:
        for lo in range(0, nf, 256):
            blk = rng.standard_normal((256, no, ni)) + 1j * rng.standard_normal((256, no, ni))
            blk[:, :ni, :] += blk[:, :ni, :].transpose(0, 2, 1)  # a reciprocal square part
            w.write(slice(lo, lo + 256), blk)
    la = ["a0:+Z", "a1:+Z"] + [f"ai{i}:+Z" for i in range(m)]
    Ya = rng.standard_normal((nf, 8, 8)) + 1j * rng.standard_normal((nf, 8, 8))
    A = FRF(freq, Ya + Ya.transpose(0, 2, 1), la, la)
    body = open_hdf5(path)
    asm = Assembly().add("A", A).add("B", body)
    asm.connect("A", la[2:], "B", outs[:m], Spring(5e3, loss_factor=0.02))
    out = tmp_path / "coupled.h5"
    chunks = []
    tracemalloc.start()
    rss = _peak_rss_reset()
    before = _status_kb("VmRSS")
    asm.couple_to_hdf5(out, outputs=[f"B/{x}" for x in outs], inputs=["A/a0:+Z", "A/a1:+Z"], chunk_lines=64,
                       progress=lambda done, total: chunks.append(done))
    peak_rss_mb = (_status_kb("VmHWM") - before) / 1024 if rss else None
    _, traced_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    file_mb = path.stat().st_size / 2**20
    assert file_mb > 140
    assert traced_peak / 2**20 < file_mb / 5, traced_peak / 2**20
    if peak_rss_mb is not None:
        assert peak_rss_mb < file_mb / 3, (peak_rss_mb, file_mb)
    assert chunks[-1] == nf and len(chunks) == nf // 64
    # the in-memory coupling of the same data
    Bm = read_hdf5(path)
    ref = Assembly().add("A", A).add("B", Bm)
    ref.connect("A", la[2:], "B", outs[:m], Spring(5e3, loss_factor=0.02))
    want = ref.couple([f"B/{x}" for x in outs], ["A/a0:+Z", "A/a1:+Z"])
    got = read_hdf5(out)
    assert got.outputs == want.outputs and got.inputs == want.inputs
    assert np.allclose(got.data, want.data, rtol=1e-12, atol=0)
    body.close()
    with pytest.raises(ValueError, match="on disk"):
        asm.couple(["B/b1:+Z"], ["A/a0:+Z"])


def test_imposed_motion_psd_equals_a_direct_base_excitation(three_chains):
    """A road-like displacement imposed at A0: the responses equal those of
    the assembled model with A0's motion prescribed (partitioned solve)."""
    frfs, exact, names = three_chains
    asm = build(frfs)
    out = ["C/C2:+X", "B/B1:+X"]
    T = asm.motion_transmissibility(out, ["A/A0:+X"])
    io = [names.index(x) for x in out]
    i0 = names.index("A/A0:+X")
    want = exact[:, io, i0] / exact[:, i0, i0][:, None]
    assert np.max(np.abs(T.data[:, :, 0] - want) / np.abs(want)) < 1e-9
    Sx = np.full((NF, 1), 1e-6)  # white road displacement PSD
    S = asm.response_psd(out, ["A/A0:+X"], Sx, excitation="motion")
    assert np.allclose(S[:, 0, 0].real, np.abs(want[:, 0]) ** 2 * 1e-6, rtol=1e-9)


def test_diagnostics_when_the_first_dof_is_only_an_output():
    """The interface diagnostics do not need DoF 0 to be both an output and
    an input (a sensor-only channel first, as measured FRFs often have)."""
    from fbsfast.datasets import road_noise

    ds = road_noise("S")
    outs = ["KNUC:+Z"] + [x for x in ds.A.outputs if x != "KNUC:+Z"]
    A = ds.A.sel(outputs=outs)
    asm = ds.assembly(A=A)
    d = asm.diagnostics()
    ref = ds.assembly().diagnostics()
    assert np.allclose(d.singular_values, ref.singular_values, rtol=1e-12, atol=0)


def test_operating_results_beyond_float64_and_bad_spectra_are_refused(three_chains):
    # issue 31: products of finite FRFs and spectra that leave float64 came back as inf
    asm = build(three_chains[0])
    inputs = ["A/A0:+X", "B/B2:+X"]
    big = build({k: FRF(v.freq, v.data * 1e200, v.outputs, v.inputs) for k, v in three_chains[0].items()})
    H = big.couple(["C/C2:+X"], inputs).data
    assert np.all(np.isfinite(H)) and np.abs(H).max() > 1e160          # |H|² leaves float64
    with pytest.raises(ValueError, match=r"the output PSD overflow float64 .* line \d+.*give psd"):
        big.response_psd(["C/C2:+X"], inputs, np.ones((NF, 2)))
    with pytest.raises(ValueError, match=r"the output spectra overflow float64 .*give spectrum"):
        big.response(["C/C2:+X"], inputs, np.full((NF, 2), 1e200))
    for bad, match in ((np.full((NF, 2), np.inf), "spectrum is not finite"),
                       (np.full((NF, 2), "a"), "spectrum must be numeric")):
        with pytest.raises(ValueError, match=match):
            asm.response(["C/C2:+X"], inputs, bad)
    with pytest.raises(ValueError, match="psd is not finite"):
        asm.response_psd(["C/C2:+X"], inputs, np.full((NF, 2), np.nan))
