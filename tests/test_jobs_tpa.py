"""``fbsfast couple`` on a TPA job (a ``[tpa]`` table): blocked forces,
validation, transfers, the manifest, resume, bad keys, dask.

The data are synthetic (random complex FRFs with labels, responses made
consistent with known forces); the references are :mod:`fbsfast.tpa`
called directly on the same data — the job must give the same numbers.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import fbsfast
from fbsfast import io as fio
from fbsfast import tpa
from fbsfast.app.cli import main
from fbsfast.app.jobs import load_job
from fbsfast.data.operating import Operating

EXAMPLE = Path(__file__).parents[1] / "examples" / "tpa_job.toml"
IFACE = [f"m{j}:{x}" for j in (1, 2) for x in ("+X", "+Y", "+Z")]
IND = [f"r{k}:+Z" for k in range(1, 11)]
VAL = ["v1:+Z", "v2:+Z"]
TARGETS = ["t1:+Z", "t2:+Z"]
CASES = ["idle", "2000rpm", "4000rpm"]


def R(labels: list[str]) -> list[str]:
    return [f"R/{x}" for x in labels]


def write_data(d: Path, *, seed: int = 0, n_lines: int = 64) -> np.ndarray:
    """The files ``examples/tpa_job.toml`` names: the test vehicle's
    assembled FRFs, its operating responses (``u = Y_C f`` for random
    forces, three cases), a new vehicle's FRFs, and a source and a body to
    couple (the second transfer). Returns the true forces."""
    rng = np.random.default_rng(seed)
    freq = np.linspace(10.0, 400.0, n_lines)

    def c(*shape):
        return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)

    Hc = c(n_lines, 12, 6)
    fio.write_hdf5(d / "Yc.h5", fbsfast.FRF(freq, Hc, R(IND + VAL), R(IFACE)), overwrite=True)
    f = c(n_lines, 6, 3)
    fio.write_operating_hdf5(d / "operating.h5", Operating(freq, Hc @ f, R(IND + VAL), CASES), overwrite=True)
    fio.write_hdf5(d / "Y_new.h5", fbsfast.FRF(freq, c(n_lines, 3, 6), R(TARGETS + ["t3:+Z"]), R(IFACE)),
                   overwrite=True)
    fio.write_hdf5(d / "source.h5", fbsfast.FRF(freq, 1e-6 * c(n_lines, 6, 6), IFACE, IFACE), overwrite=True)
    fio.write_hdf5(d / "body_b.h5", fbsfast.FRF(freq, 1e-6 * c(n_lines, 8, 8), IFACE + TARGETS, IFACE + TARGETS),
                   overwrite=True)
    return f


def example(d: Path, text: str | None = None) -> Path:
    job = d / "tpa_job.toml"
    job.write_text(text if text is not None else EXAMPLE.read_text())
    return job


def reference_forces(d: Path) -> tpa.Forces:
    """The example job's identification, by the API."""
    return tpa.blocked_forces(fio.read(d / "Yc.h5"), fio.read_operating(d / "operating.h5"), R(IFACE),
                              validation=R(VAL), method="tikhonov", choice="gcv")


def body_b(d: Path) -> fbsfast.Assembly:
    asm = fbsfast.Assembly().add("S", fio.read(d / "source.h5")).add("R", fio.read(d / "body_b.h5"))
    asm.connect("S", IFACE[:3], "R", IFACE[:3], fbsfast.Rigid(), name="m1")
    asm.connect("S", IFACE[3:], "R", IFACE[3:], fbsfast.Spring(1e6), name="m2")
    return asm


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def manifest(run: Path) -> dict:
    return json.loads((run / "manifest.json").read_text())


def test_the_example_job_equals_the_api(tmp_path, capsys):
    f_true = write_data(tmp_path)
    job = example(tmp_path)
    run = tmp_path / "run"
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 0
    assert "TPA, forces + 2 transfers" in capsys.readouterr().out
    ref = reference_forces(tmp_path)
    # the forces: operating HDF5, quantity force, the cases of the responses
    got = fio.read_operating(run / "forces.h5")
    assert got.quantity == "force" and got.kind == "spectra" and got.channels == tuple(R(IFACE))
    assert got.cases == tuple(CASES) and np.array_equal(got.freq, ref.freq)
    assert rel(got.data, ref.values) < 1e-12
    assert rel(got.data, f_true) < 1e-6                  # consistent data: the true forces (GCV's tiny λ)
    # the per-line inversion report
    with np.load(run / "inversion.npz") as z:
        for name in tpa.REPORT:
            if name == "solver":
                assert np.array_equal(z[name], ref.info.solver)
            else:
                assert np.allclose(z[name], getattr(ref.info, name), rtol=1e-12, atol=0, equal_nan=True), name
        assert str(z["method"]) == "tikhonov" and str(z["choice"]) == "gcv"
        assert list(z["indicators"]) == R(IND) and list(z["forces"]) == R(IFACE)
    # the validation summary
    val = json.loads((run / "validation.json").read_text())
    v = ref.validation
    assert val["channels"] == R(VAL)
    assert val["median_abs_level_error_db"] == pytest.approx(np.median(np.abs(v.error_db)), rel=1e-9, abs=1e-12)
    assert val["median_consistency"] == pytest.approx(np.median(v.consistency), rel=1e-12)
    band_err, centres = v.band_error_db([0.0, 100.0, 200.0, 300.0, 450.0])
    assert val["bands"]["centres_hz"] == centres.tolist()
    for k, ch in enumerate(R(VAL)):
        assert np.allclose(val["bands"]["level_error_db"][ch], band_err[:, k], rtol=1e-9, atol=1e-12)
    # transfer 1: an FRF file of the new vehicle
    y_new = fio.read(tmp_path / "Y_new.h5")
    pred = fio.read_operating(run / "transfer_new_body.h5")
    want = ref.predict(y_new, R(TARGETS))
    assert pred.channels == tuple(R(TARGETS)) and pred.cases == tuple(CASES) and pred.quantity == "displacement"
    assert rel(pred.data, want.data) < 1e-12
    # transfer 2: the source on body B, coupled by the job as by hand
    pred_b = fio.read_operating(run / "transfer_body_b.h5")
    want_b = ref.predict(body_b(tmp_path), ["R/t1:+Z"])
    assert rel(pred_b.data, want_b.data) < 1e-12
    # the path ranking over the band
    contrib = json.loads((run / "transfer_new_body.contributions.json").read_text())
    c = ref.contributions(y_new, R(TARGETS))
    for t in R(TARGETS):
        got_rank = contrib["ranking"][t]["dof"]
        want_rank = c.ranking(t, by="dof", band=(20.0, 400.0))
        assert [n for n, _ in got_rank] == [n for n, _ in want_rank]
        assert np.allclose([s for _, s in got_rank], [s for _, s in want_rank], rtol=1e-9)
        assert [n for n, _ in contrib["ranking"][t]["group"]] == [n for n, _ in c.ranking(t, by="group",
                                                                                          band=(20.0, 400.0))]
    # the manifest: the forces then the transfers, every file with its checksum
    man = manifest(run)
    assert man["kind"] == "tpa" and [v["name"] for v in man["variants"]] == ["forces", "new_body", "body_b"]
    assert all(v["status"] == "done" for v in man["variants"])
    assert [f["path"] for f in man["variants"][0]["files"]] == ["forces.h5", "inversion.npz", "validation.json"]
    assert [f["path"] for f in man["variants"][2]["files"]] == ["transfer_body_b.h5",
                                                                "transfer_body_b.contributions.json"]
    for v in man["variants"]:
        for f in v["files"]:
            assert fbsfast.app.jobs.sha256_file(run / f["path"]) == f["sha256"]
    s = man["variants"][0]["summary"]
    assert s["forces"] == 6 and s["indicators"] == 10 and s["validation"]["median_consistency"] > 0.999999
    assert not [p for p in run.iterdir() if p.name.endswith(".tmp")]


def test_an_assembly_and_a_csd_identify_as_the_api(tmp_path):
    """The identification system from [substructures] and [[connections]]
    (coupled for the indicators from the interface), the responses a CSD,
    a fixed Tikhonov λ: the same as tpa.blocked_forces on the Assembly."""
    write_data(tmp_path)
    asm = body_b(tmp_path)
    rng = np.random.default_rng(5)
    freq = asm.freq
    f = rng.standard_normal((freq.size, 6, 8)) + 1j * rng.standard_normal((freq.size, 6, 8))
    Y = asm.couple(R(TARGETS), R(IFACE))
    op = Operating(freq, Y.data @ f, R(TARGETS)).to_csd()
    fio.write_operating_hdf5(tmp_path / "op_csd.h5", op)
    text = textwrap.dedent("""
        [tpa]
        responses = "op_csd.h5"
        interface = {iface}
        lam = 1e-9
        [substructures.S]
        path = "source.h5"
        [substructures.R]
        path = "body_b.h5"
        [[connections]]
        name = "m1"
        a = "S"
        a_dofs = {m1}
        b = "R"
        b_dofs = {m1}
        [[connections]]
        name = "m2"
        a = "S"
        a_dofs = {m2}
        b = "R"
        b_dofs = {m2}
        type = "spring"
        k = 1e6
        [[tpa.transfer]]
        name = "same"
        frf = "Y_new.h5"
        targets = ["R/t1:+Z"]
    """).format(iface=json.dumps(R(IFACE)), m1=json.dumps(IFACE[:3]), m2=json.dumps(IFACE[3:]))
    job = example(tmp_path, text)
    run = tmp_path / "run"
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 0
    ref = tpa.blocked_forces(asm, fio.read_operating(tmp_path / "op_csd.h5"), R(IFACE), lam=1e-9)
    got = fio.read_operating(run / "forces.h5")
    assert got.kind == "csd" and got.quantity == "force" and rel(got.data, ref.values) < 1e-12
    assert not (run / "validation.json").exists()        # no validation channels: nothing to validate
    pred = fio.read_operating(run / "transfer_same.h5")
    want = ref.predict(fio.read(tmp_path / "Y_new.h5"), ["R/t1:+Z"])
    assert pred.kind == "csd" and rel(pred.data, want.data) < 1e-12
    with np.load(run / "inversion.npz") as z:
        assert str(z["choice"]) == "fixed" and np.allclose(z["parameter"], 1e-9)


def test_a_failed_transfer_is_recorded_and_resume_keeps_the_finished_files(tmp_path, capsys):
    write_data(tmp_path)
    good = (tmp_path / "Y_new.h5").read_bytes()
    y = fio.read(tmp_path / "Y_new.h5")
    fio.write_hdf5(tmp_path / "Y_new.h5", y.lines(slice(0, 63)), overwrite=True)    # other lines than the forces
    job = example(tmp_path)
    run = tmp_path / "run"
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "new_body" in out and "FAILED" in out and "2 of 3 variants done, 1 failed" in out
    man = manifest(run)
    assert [v["status"] for v in man["variants"]] == ["done", "failed", "done"]
    err = man["variants"][1]["error"]
    assert "tpa.transfer[0]" in err and "new_body" in err and "lines" in err
    assert not (run / "transfer_new_body.h5").exists()
    kept = {p.name: p.stat().st_mtime_ns for p in run.iterdir() if not p.name.startswith(".")
            and p.name != "manifest.json"}
    assert sorted(kept) == ["forces.h5", "inversion.npz", "transfer_body_b.contributions.json",
                            "transfer_body_b.h5", "validation.json"]
    # the file fixed: resume runs only the failed transfer, on the forces read back from the run
    (tmp_path / "Y_new.h5").write_bytes(good)
    assert main(["couple", str(job), "--out", str(run), "--quiet", "--resume"]) == 0
    assert "2 of 3 variants verified and kept" in capsys.readouterr().out
    for name, mtime in kept.items():
        assert (run / name).stat().st_mtime_ns == mtime, name
    assert [v["status"] for v in manifest(run)["variants"]] == ["done"] * 3
    want = reference_forces(tmp_path).predict(fio.read(tmp_path / "Y_new.h5"), R(TARGETS))
    assert rel(fio.read_operating(run / "transfer_new_body.h5").data, want.data) < 1e-12
    # forces that no longer verify: identified again, and every transfer with them
    (run / "inversion.npz").write_bytes(b"garbage")
    assert main(["couple", str(job), "--out", str(run), "--quiet", "--resume"]) == 0
    assert "forces: files do not verify" in capsys.readouterr().out
    assert all((run / n).stat().st_mtime_ns != kept[n] for n in ("forces.h5", "transfer_body_b.h5"))
    # a run that holds results is refused without --resume; --force starts over
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 2
    assert "holds a run already" in capsys.readouterr().err
    (run / "notes.txt").write_text("mine")
    assert main(["couple", str(job), "--out", str(run), "--quiet", "--force"]) == 0
    assert (run / "notes.txt").read_text() == "mine"


def test_failed_forces_fail_every_transfer(tmp_path):
    write_data(tmp_path)
    op = fio.read_operating(tmp_path / "operating.h5")
    fio.write_operating_hdf5(tmp_path / "operating.h5", Operating(op.freq, op.data, op.channels, op.cases,
                                                                  quantity="velocity"), overwrite=True)
    job = example(tmp_path)
    run = tmp_path / "run"
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 1
    man = manifest(run)
    assert man["variants"][0]["status"] == "failed" and "velocity" in man["variants"][0]["error"]
    assert all(v["status"] == "failed" and "no forces to transfer" in v["error"] for v in man["variants"][1:])
    assert sorted(p.name for p in run.iterdir() if not p.name.startswith(".")) == ["manifest.json"]


def test_a_killed_run_resumes_to_the_uninterrupted_result(tmp_path):
    write_data(tmp_path)
    job = example(tmp_path)
    full = tmp_path / "full"
    assert main(["couple", str(job), "--out", str(full), "--quiet"]) == 0
    run = tmp_path / "killed"
    env = dict(os.environ, FBSFAST_JOB_THROTTLE="30")     # a long pause after each variant
    proc = subprocess.Popen([sys.executable, "-m", "fbsfast.app.cli", "couple", str(job), "--out", str(run), "--quiet"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            m = run / "manifest.json"
            if m.exists() and json.loads(m.read_text())["variants"][0]["status"] == "done":
                break
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.05)
        else:
            raise AssertionError("the forces were not identified in time")
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert [v["status"] for v in manifest(run)["variants"]] == ["done", "pending", "pending"]
    forces_mtime = (run / "forces.h5").stat().st_mtime_ns
    assert main(["couple", str(job), "--out", str(run), "--quiet", "--resume"]) == 0
    assert (run / "forces.h5").stat().st_mtime_ns == forces_mtime
    for name in ("forces.h5", "transfer_new_body.h5", "transfer_body_b.h5"):
        a, b = fio.read_operating(run / name), fio.read_operating(full / name)
        assert np.array_equal(a.data, b.data), name
    for name in ("validation.json", "transfer_body_b.contributions.json"):
        assert (run / name).read_text() == (full / name).read_text()


BAD = [
    ('method = "tikhonov"', 'metod = "tikhonov"', "unknown key 'tpa.metod' (closest: method)"),
    ('method = "tikhonov"', 'method = "ridge"', "method must be one of"),
    ('method = "tikhonov"', 'method = "tsvd"\nlam = 0.1', "lam is Tikhonov's parameter; method='tsvd'"),
    ('choice = "gcv"', 'choice = "discrepancy"', "needs the noise level"),
    ('method = "tikhonov"', 'method = "tikhonov"\nrank = 2', "rank is the TSVD's parameter"),
    ('method = "tikhonov"', 'lam = 1.0\nrank = 2', "not both"),
    ('validation = ["R/v1:+Z", "R/v2:+Z"]', 'validation = ["R/v1:+Z", "R/v9:+Z"]', "'R/v9:+Z'"),
    ('validation = ["R/v1:+Z", "R/v2:+Z"]', 'indicators = ["R/r1:+Z", "R/r99:+Z"]', "'R/r99:+Z'"),
    ('"R/m2:+Z"]', '"R/m3:+Z"]', "'R/m3:+Z' is not among the inputs"),
    ('targets = ["R/t1:+Z", "R/t2:+Z"]', 'targets = ["R/t1:+Z", "R/t7:+Z"]', "tpa.transfer[0].targets"),
    ('frf = "Yc.h5"', 'frf = "Yc_short.h5"', "frequency lines differ"),
    ('frf = "Yc.h5"', 'frf = "nope.h5"', "nope.h5"),
    ('name = "body_b"', 'name = "new_body"', "'new_body' is used twice"),
    ('name = "body_b"', 'name = "body b"', "tpa.transfer[1].name"),
    ('frf = "Y_new.h5"', '', "the new receiver is either 'frf'"),
    ('[job]', '[variants]\nlist = [{ lam = 1.0 }]\n[job]', "a TPA job has no [variants]"),
    ('[job]', '[[connections]]\na = "S"\na_dofs = ["m1:+X"]\n[job]', "not both"),
    ('band = [20.0, 400.0]', 'band = [400.0, 20.0]', "tpa.band"),
    ('threads = 2', 'outputs = ["R/t1:+Z"]', "unknown key 'job.outputs'"),
    # issue 31 B7: a duplicated label is refused before the forces step writes a file it cannot read back
    ('"R/m2:+Z"]', '"R/m2:+Z", "R/m1:+X"]', "key 'tpa.interface': duplicated labels: ['R/m1:+X']"),
    ('"R/m2:+Z"]', '"R/m2:+Z", "R/m1:-Y"]', "key 'tpa.interface': duplicated labels: ['R/m1:+Y']"),
    ('validation = ["R/v1:+Z", "R/v2:+Z"]', 'validation = ["R/v1:+Z", "R/v1:+Z"]',
     "key 'tpa.validation': duplicated labels: ['R/v1:+Z']"),
    ('validation = ["R/v1:+Z", "R/v2:+Z"]', 'indicators = ["R/r1:+Z", "R/r2:+Z", "R/r1:+Z"]',
     "key 'tpa.indicators': duplicated labels: ['R/r1:+Z']"),
    ('targets = ["R/t1:+Z", "R/t2:+Z"]', 'targets = ["R/t2:+Z", "R/t2:+Z"]',
     "key 'tpa.transfer[0].targets': duplicated labels: ['R/t2:+Z']"),
    # issue 31 B9: a name no file can have is refused naming the key (it was an OSError traceback, exit 1)
    ('name = "body_b"', f'name = "{"a" * 300}"', "key 'tpa.transfer[1].name' is too long"),
    ('name = "body_b"', f'name = "{"a" * 228}"', "at most 227 characters"),
    ('frf = "Yc.h5"', f'frf = "{"a" * 300}.h5"', "key 'tpa.frf' must be an FRF file name"),
    ('frf = "Yc.h5"', f'frf = "{"d" * 256}/Yc.h5"', "is 256 bytes, longer than the 255"),
    ('frf = "Yc.h5"', 'frf = "Y\\u0000c.h5"', "key 'tpa.frf' must be an FRF file name (the assembled FRFs, inputs "
                                              "at the interface): it holds a NUL character"),
    ('responses = "operating.h5"', f'responses = "{"é" * 128}.h5"', "key 'tpa.responses'"),
    ('frf = "Y_new.h5"', f'frf = "{"a" * 300}"', "key 'tpa.transfer[0].frf'"),
    ('path = "source.h5"', f'path = "{"a" * 300}"', "key 'tpa.transfer[1].substructures.S.path'"),
    ('band = [20.0, 400.0]', 'band = [20.0, 400.0]\ngroups = ["a"]', "key 'tpa.groups' must be a table"),
    ('band = [20.0, 400.0]', 'band = [20.0, 400.0]\ngroups = { "R/m1:+X" = 3 }', "key 'tpa.groups' must be a table"),
    ('band = [20.0, 400.0]', 'band = [20.0, 400.0]\ngroups = { "R/m9:+X" = "a" }',
     "key 'tpa.groups.R/m9:+X': 'R/m9:+X' is not an interface DoF"),
    ('band = [20.0, 400.0]', 'band = [20.0, 400.0]\ngroups = { "R/m1:+X" = "a", "R/m1:-X" = "b" }',
     "the DoF 'R/m1:+X' is given twice"),
]


@pytest.mark.parametrize("old, new, msg", BAD)
def test_bad_tpa_jobs_give_one_clear_message(tmp_path, capsys, old, new, msg):
    write_data(tmp_path)
    fio.write_hdf5(tmp_path / "Yc_short.h5", fio.read(tmp_path / "Yc.h5").lines(slice(0, 60)))
    text = EXAMPLE.read_text()
    assert old in text
    job = example(tmp_path, text.replace(old, new, 1))
    run = tmp_path / "run"
    code = main(["couple", str(job), "--out", str(run), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and msg in err and "Traceback" not in err, err
    assert err.count("\n") == 1                              # one message
    assert not run.exists() or not any(run.iterdir())       # nothing written


def test_a_transfer_name_of_the_longest_file_name_runs(tmp_path):
    """The bound of a transfer's name is the file system's (255 bytes for
    its longest file), not a guess: 227 characters run."""
    write_data(tmp_path)
    name = "b" * 227
    job = example(tmp_path, EXAMPLE.read_text().replace('name = "body_b"', f'name = "{name}"', 1))
    run = tmp_path / "run"
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 0
    assert len(f"transfer_{name}.contributions.json") == 255 and (run / f"transfer_{name}.contributions.json").exists()


def test_groups_by_a_reversed_label_group_that_force(tmp_path):
    """``tpa.groups`` keys are matched as DoFs: ``R/m1:-Y`` groups the force
    ``R/m1:+Y`` (a reversed key was never looked up: its force stood alone)."""
    write_data(tmp_path)
    groups = 'groups = { "R/m1:+X" = "mount 1", "R/m1:-Y" = "mount 1", "R/m1:+Z" = "mount 1" }'
    job = example(tmp_path, EXAMPLE.read_text().replace("band = [20.0, 400.0]", "band = [20.0, 400.0]\n" + groups))
    run = tmp_path / "run"
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 0
    ranking = json.loads((run / "transfer_new_body.contributions.json").read_text())["ranking"]
    for target in ranking.values():
        assert sorted(n for n, _ in target["group"]) == ["R/m2", "mount 1"]


class _Untouched:
    """A system that must not be coupled (the labels are refused first)."""

    def couple(self, *a, **k):
        raise AssertionError("the system was coupled before the labels were checked")


@pytest.mark.parametrize("call, label", [
    (lambda H, u, b: tpa.blocked_forces(H, u, b + [b[0]]), "b0:+Z"),
    (lambda H, u, b: tpa.blocked_forces(H, u, b + ["b1:-Z"]), "b1:+Z"),
    (lambda H, u, b: tpa.blocked_forces(_Untouched(), u, b + [b[2]]), "b2:+Z"),
    (lambda H, u, b: tpa.blocked_forces(H, u, b, indicators=["o1:+Z", "o2:+Z", "o3:+Z", "o1:+Z"]), "o1:+Z"),
    (lambda H, u, b: tpa.blocked_forces(H, u, b, validation=["o5:+Z", "o5:-Z"]), "o5:+Z"),
    (lambda H, u, b: tpa.identify_forces(H, u, forces=[b[0], b[1], b[0]]), "b0:+Z"),
    (lambda H, u, b: tpa.identify_forces(H, u, indicators=["o0:+Z", "o1:+Z", "o2:+Z", "o2:+Z"]), "o2:+Z"),
    (lambda H, u, b: tpa.pseudo_forces(_Untouched(), u, [b[1], b[1]]), "b1:+Z"),
])
def test_the_api_refuses_duplicated_labels_before_any_work(call, label):
    """Issue 31 B7, in the API: forces with a duplicated label (a label
    given twice, or with its reversed form) were identified and returned;
    stored, they could not be read back. Refused naming the label."""
    g = np.random.default_rng(0)
    c = lambda *s: g.standard_normal(s) + 1j * g.standard_normal(s)     # noqa: E731
    f = np.arange(1, 9) * 10.0
    H, F = c(8, 6, 3), c(8, 3, 2)
    o = [f"o{i}:+Z" for i in range(6)]
    b = [f"b{i}:+Z" for i in range(3)]
    frf, u = fbsfast.FRF(f, H, o, b), Operating(f, H @ F, o)
    with pytest.raises(ValueError, match="duplicated .*labels: " + re.escape(f"[{label!r}]")):
        call(frf, u, b)


def test_the_regularisation_keys_are_judged_by_fbsfast_tpa():
    """One judge: the job's messages are tpa.regularisation's."""
    with pytest.raises(ValueError, match="lam is Tikhonov's parameter; method='tsvd'"):
        tpa.regularisation(method="tsvd", lam=0.1)
    with pytest.raises(ValueError, match="noise/relative_noise are for choice='discrepancy'"):
        tpa.regularisation(method="tikhonov", noise=0.1)
    with pytest.raises(ValueError, match="lam must be a number >= 0"):
        tpa.regularisation(lam="big")
    r = tpa.regularisation(rank=3)
    assert r.method == "tsvd" and r.resolved_choice == "fixed"
    assert tpa.regularisation(method="tikhonov", grid_points=50).grid_points == 50


def test_dask_gives_identical_results(tmp_path):
    distributed = pytest.importorskip("distributed", reason="dask.distributed is in the test extras")
    write_data(tmp_path)
    job = example(tmp_path)
    local = tmp_path / "local"
    assert main(["couple", str(job), "--out", str(local), "--quiet"]) == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        out = tmp_path / "dask"
        assert main(["couple", str(job), "--out", str(out), "--quiet", "--executor", "dask",
                     "--scheduler", cluster.scheduler_address, "--threads", "1"]) == 0
    assert [v["status"] for v in manifest(out)["variants"]] == ["done"] * 3
    for name in ("forces.h5", "transfer_new_body.h5", "transfer_body_b.h5"):
        assert np.array_equal(fio.read_operating(out / name).data, fio.read_operating(local / name).data), name
    for name in ("validation.json", "transfer_new_body.contributions.json"):
        assert (out / name).read_text() == (local / name).read_text()


def test_report_summarises_a_tpa_run(tmp_path):
    write_data(tmp_path)
    job = example(tmp_path)
    run = tmp_path / "run"
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 0
    assert main(["report", str(run)]) == 0
    md = (run / "report.md").read_text()
    assert "## Blocked forces" in md and "tikhonov / gcv" in md and "Level error per band" in md
    assert md.count("| new_body | R/t") == 2 and "| body_b | R/t1:+Z |" in md
    assert (run / "report_1.png").stat().st_size > 1000 and (run / "report.html").exists()


def test_the_example_job_parses_and_resolves(tmp_path):
    job = load_job(EXAMPLE)
    assert job.kind == "tpa" and job.names == ["forces", "new_body", "body_b"]
    write_data(tmp_path)
    shutil.copy(EXAMPLE, tmp_path / "tpa_job.toml")
    fbsfast.app.jobs.preflight(load_job(tmp_path / "tpa_job.toml"))     # every file and label resolves


def test_the_documented_job_is_the_example():

    import tomllib

    page = (Path(__file__).parents[1] / "docs" / "jobs.md").read_text()
    block = re.findall(r"^```toml\n(.*?)^```", page.split("## TPA jobs", 1)[1], re.S | re.M)[0]
    assert tomllib.loads(block) == tomllib.loads(EXAMPLE.read_text())


def test_info_describes_operating_files(tmp_path, capsys):
    """`fbsfast info` on operating data (responses, identified forces)."""
    import fbsfast.io
    from fbsfast.app.cli import main

    freq = np.linspace(1.0, 10.0, 5)
    op = fbsfast.Operating(freq, np.ones((5, 2, 3)), ["a:+X", "b:+Y"], ["r1", "r2", "r3"], quantity="force")
    path = tmp_path / "forces.h5"
    fbsfast.io.write_operating(path, op)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "operating data, spectra, 3 cases" in out and "force" in out and "channels: 2: a:+X, b:+Y" in out
