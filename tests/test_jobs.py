"""``fbsfast couple``: job files, variants, manifest, resume, dask, info, report.

References are the Python API called directly (Assembly + couple with the
same connectors and options); the job runner must give the same numbers.
"""

from __future__ import annotations

import json
import re
import os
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
from fbsfast.app.cli import main
from fbsfast.datasets import road_noise
from fbsfast.app.jobs import JobError, load_job

OUTS = ["B/mic:reri:S", "A/FRLI1:+X"]
INS = ["A/ti_l:INP:+Z", "A/ti_l:INP:+RX"]

JOB = """
[job]
name = "test study"
outputs = {outs}
inputs = {ins}
formats = {formats}
rtol = 1e-10
chunk_lines = 200

[dataset]
size = "S"

[variants.grid]
"stiffness.GUIL" = [5e4, 2e5]
"loss_factor" = [0.0, 0.1]
"""


def write_job(tmp_path: Path, text: str | None = None, name: str = "job.toml", formats='["hdf5", "npz"]') -> Path:
    p = tmp_path / name
    p.write_text(text if text is not None else JOB.format(outs=json.dumps(OUTS), ins=json.dumps(INS),
                                                           formats=formats))
    return p


def reference(stiffness: float, eta: float) -> np.ndarray:
    """The API called by hand: the dataset's assembly with GUIL = Spring(k), every loss factor η."""
    ds = road_noise("S")
    asm = fbsfast.Assembly().add("A", ds.A).add("B", ds.B)
    for a, ad, b, bd, conn, name in ds.connections:
        if name == "GUIL":
            conn = fbsfast.Spring(stiffness)
        if isinstance(conn, fbsfast.Spring):
            conn = fbsfast.Spring(conn.k, loss_factor=eta)
        else:
            conn = fbsfast.Bushing(conn.K, freq=conn.freq, loss_factor=eta)
        asm.connect(a, ad, b, bd, conn, name=name)
    return asm.couple(OUTS, INS, rtol=1e-10).data


def results(run: Path) -> dict[str, np.ndarray]:
    man = json.loads((run / "manifest.json").read_text())
    return {v["name"]: fio.read(run / v["files"][0]["path"]).data for v in man["variants"]}


def test_a_2x2_job_equals_the_api_and_records_everything(tmp_path, capsys):
    job = write_job(tmp_path)
    run = tmp_path / "run"
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 0
    man = json.loads((run / "manifest.json").read_text())
    assert man["format"] == "fbsfast-run/1" and man["fbsfast"] == fbsfast.__version__
    assert len(man["job"]["sha256"]) == 64 and man["job"]["name"] == "test study"
    params = [v["params"] for v in man["variants"]]
    assert params == [{"stiffness.GUIL": k, "loss_factor": e} for k in (5e4, 2e5) for e in (0.0, 0.1)]
    for v in man["variants"]:
        assert v["status"] == "done" and v["seconds"] > 0
        assert [f["format"] for f in v["files"]] == ["hdf5", "npz"]
        c = v["cond"]
        assert c["interface_size"] == 12 and c["max"] >= c["median"] >= 1 and c["singular_lines"] == 0
        ref = reference(v["params"]["stiffness.GUIL"], v["params"]["loss_factor"])
        for f in v["files"]:
            frf = fio.read(run / f["path"])
            assert frf.outputs == tuple(OUTS) and frf.inputs == tuple(INS)
            assert np.array_equal(frf.data, ref)          # the same computation: identical
            assert fbsfast.app.jobs.sha256_file(run / f["path"]) == f["sha256"]
    # the variants differ from each other (the parameters are applied)
    r = results(run)
    assert not np.allclose(r["v0001"], r["v0002"]) and not np.allclose(r["v0001"], r["v0003"])
    assert "4 of 4 variants done, 0 failed" in capsys.readouterr().out


def test_refuses_to_overwrite_and_resumes_only_unverified_variants(tmp_path, capsys):
    job = write_job(tmp_path)
    run = tmp_path / "run"
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 0
    before = {p.name: p.stat().st_mtime_ns for p in run.iterdir()}
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 2
    assert "holds a run already" in capsys.readouterr().err
    assert {p.name: p.stat().st_mtime_ns for p in run.iterdir()} == before   # untouched
    # corrupt one result: resume reruns exactly that variant
    (run / "v0002.npz").write_bytes(b"garbage")
    assert main(["couple", str(job), "--out", str(run), "--quiet", "--resume"]) == 0
    out = capsys.readouterr().out
    assert "3 of 4 variants verified and kept" in out and "v0002: files do not verify" in out
    assert (run / "v0001.h5").stat().st_mtime_ns == before["v0001.h5"]
    assert np.array_equal(results(run)["v0002"], reference(5e4, 0.1))
    # a changed job is refused on resume; --force starts over
    job.write_text(job.read_text().replace("rtol = 1e-10", "rtol = 1e-9"))
    assert main(["couple", str(job), "--out", str(run), "--quiet", "--resume"]) == 2
    assert "another job" in capsys.readouterr().err
    assert main(["couple", str(job), "--out", str(run), "--quiet", "--force"]) == 0
    # results without a manifest are not overwritten either
    other = tmp_path / "other"
    other.mkdir()
    (other / "v0001.h5").write_bytes(b"someone's file")
    assert main(["couple", str(job), "--out", str(other), "--quiet"]) == 2
    assert "no manifest" in capsys.readouterr().err and (other / "v0001.h5").read_bytes() == b"someone's file"


def test_killed_run_resumes_to_the_uninterrupted_result(tmp_path):
    job = write_job(tmp_path, formats='["hdf5", "uff"]')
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
            if m.exists():
                try:
                    man = json.loads(m.read_text())
                except ValueError:      # never happens: the manifest is replaced atomically
                    raise AssertionError("a half-written manifest was seen")
                if man["variants"][0]["status"] == "done":
                    break
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.05)
        else:
            raise AssertionError("the first variant did not finish in time")
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    man = json.loads((run / "manifest.json").read_text())
    assert [v["status"] for v in man["variants"]] == ["done", "pending", "pending", "pending"]
    assert sorted(p.name for p in run.iterdir() if not p.name.startswith(".")) == \
        ["manifest.json", "v0001.h5", "v0001.uff"]
    # the killed run's lock file stays, naming it; its flock died with it: stale, and taken over
    lock = run / ".fbsfast-run.lock"
    assert lock.read_text().strip() == str(proc.pid)
    assert main(["couple", str(job), "--out", str(run), "--quiet", "--resume"]) == 0
    assert not lock.exists()
    names = sorted(p.name for p in run.iterdir() if not p.name.startswith(".fbsfast-run"))
    assert names == sorted(p.name for p in full.iterdir() if not p.name.startswith(".fbsfast-run"))
    assert not [n for n in names if n.endswith(".tmp")]
    a, b = results(run), results(full)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    for k in ("v0001", "v0004"):                          # the UFF files are the same too
        assert (run / f"{k}.uff").read_bytes() == (full / f"{k}.uff").read_bytes()


def test_dask_local_cluster_gives_identical_results(tmp_path):
    distributed = pytest.importorskip("distributed", reason="dask.distributed is in the test extras")
    job = write_job(tmp_path)
    local = tmp_path / "local"
    assert main(["couple", str(job), "--out", str(local), "--quiet"]) == 0
    text = job.read_text().replace("chunk_lines = 200", "chunk_lines = 200\ndistribute_lines = true")
    job_lines = write_job(tmp_path, text, name="job_lines.toml")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        for j, out in ((job, tmp_path / "dask"), (job_lines, tmp_path / "dask_lines")):
            assert main(["couple", str(j), "--out", str(out), "--quiet", "--executor", "dask",
                         "--scheduler", cluster.scheduler_address, "--threads", "1"]) == 0
            a, b = results(local), results(out)
            assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    man = json.loads((tmp_path / "dask_lines" / "manifest.json").read_text())
    assert all(v["status"] == "done" for v in man["variants"])


def test_a_failing_variant_is_recorded_and_the_others_run(tmp_path, capsys):
    text = JOB.format(outs=json.dumps(OUTS), ins=json.dumps(INS), formats='["npz"]').replace(
        '"stiffness.GUIL" = [5e4, 2e5]', '"stiffness.GUIL" = [5e4, 2e5]\n"rtol" = [1e-10, 1e-8]')
    # the M dataset has other lines than the mount file: those variants fail, the others run
    mount = tmp_path / "mount.npz"
    ds = road_noise("S")
    np.savez(mount, freq=ds.freq, K=np.full(ds.freq.size, 2e5 + 0j))
    conns = []
    for a, ad, b, bd, conn, name in ds.connections:
        kind = ('type = "bushing"\nfile = "mount.npz"' if name == "SARL" else
                f'type = "spring"\nk = {conn.k if hasattr(conn, "k") else 1e6}')
        conns.append(f'[[connections]]\nname = "{name}"\na = "{a}"\na_dofs = {json.dumps(ad)}\nb = "{b}"\n'
                     f'b_dofs = {json.dumps(bd)}\n{kind}\n')
    text = text.replace('[dataset]\nsize = "S"', '[dataset]\nsize = "S"\n\n[substructures.A]\ndataset = "A"\n'
                        '[substructures.B]\ndataset = "B"\n\n' + "\n".join(conns))
    text = text.replace("[variants.grid]", '[variants]\nlist = [ { "dataset.seed" = 0 }, { "dataset.size" = "M" } ]\n'
                        "[variants.grid]")
    job = write_job(tmp_path, text)
    run = tmp_path / "run"
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 1
    out = capsys.readouterr().out
    man = json.loads((run / "manifest.json").read_text())
    status = [v["status"] for v in man["variants"]]
    assert status == ["done"] * 8 + ["failed"] * 8      # the M dataset has other lines than the mount file
    assert all("mount.npz" in v["error"] and "lines" in v["error"] for v in man["variants"][8:])
    assert "8 of 16 variants done, 8 failed" in out and "FAILED" in out
    assert sorted(p.name for p in run.glob("v*")) == [f"v{i:04d}.npz" for i in range(1, 9)]


BAD = [
    ("[job]\noutputs = ['B/mic:reri:S']\n", "inputs"),                                  # missing key
    ("[job]\noutputs = 3\ninputs = ['A/x:+Z']\n[dataset]\n", "job.outputs"),           # wrong type
    ("[job]\noutputs = ['a:+X']\ninputs = ['b:+X']\nformat = ['h5']\n[dataset]\n", "unknown key 'job.format'"),
    ("[job]\noutputs = ['B/mic:reri:S']\ninputs = ['A/ti_l:INP:+Z']\n[dataset]\nsize = 'XXL'\n", "dataset.size"),
    ("[job]\noutputs = ['B/mic:reri:S']\ninputs = ['A/ti_l:INP:+Q']\n[dataset]\n", "ti_l:INP:+Q"),
    ("[job]\noutputs = ['B/mic:reri:Z']\ninputs = ['A/ti_l:INP:+Z']\n[dataset]\n", "mic:reri:"),
    ("[job]\noutputs = ['B/mic:reri:S']\ninputs = ['A/ti_l:INP:+Z']\n[dataset]\n[variants.grid]\n"
     "'stiffness.NOPE' = [1e5]\n", "no connection 'NOPE'"),
    ("[job]\noutputs = ['B/mic:reri:S']\ninputs = ['A/ti_l:INP:+Z']\n[dataset]\n[variants.grid]\n"
     "'stifness.GUIL' = [1e5]\n", "unknown variant parameter"),
    ("[job]\noutputs = ['A/x:+Z']\ninputs = ['A/x:+Z']\n[substructures.A]\npath = 'missing.uff'\n"
     "[[connections]]\na = 'A'\na_dofs = ['x:+Z']\n", "missing.uff"),
    ("[job]\noutputs = ['A/x:+Z']\ninputs = ['A/x:+Z']\n[substructures.A]\npath = 'broken.h5'\n"
     "[[connections]]\na = 'A'\na_dofs = ['x:+Z']\n", "broken.h5"),
    ("[job]\noutputs = ['A/x:+Z']\ninputs = ['A/x:+Z']\n[substructures.A]\npath = 'a.npz'\n"
     "[[connections]]\na = 'A'\na_dofs = ['x:+Z']\ntype = 'sprng'\n", "closest: spring"),
    ("[job\noutputs = 1\n", "not valid TOML"),
    # issue 31 B9: a key that names a file is checked like the others (it was an OSError traceback, exit 1)
    ("[job]\noutputs = ['A/x:+Z']\ninputs = ['A/x:+Z']\n[substructures.A]\npath = '" + "a" * 300 + ".h5'\n"
     "[[connections]]\na = 'A'\na_dofs = ['x:+Z']\n", "key 'substructures.A.path' must be a file name: its part"),
    ("[job]\noutputs = ['A/x:+Z']\ninputs = ['A/x:+Z']\n[substructures.A]\npath = 'a.npz'\n"
     "[[connections]]\na = 'A'\na_dofs = ['x:+Z']\ntype = 'bushing'\nfile = \"k\\u0000.npz\"\n",
     "key 'connections[0].file' must be a file name (npz with arrays 'freq' and 'K'): it holds a NUL character"),
    ("[job]\noutputs = ['A/x:+Z']\ninputs = ['A/x:+Z']\n[substructures.A]\npath = '" + "d/" * 2100 + "a.h5'\n"
     "[[connections]]\na = 'A'\na_dofs = ['x:+Z']\n", "4204 bytes, longer than a path may be (4096)"),
]


@pytest.mark.parametrize("text, msg", BAD)
def test_bad_job_files_give_one_clear_message(tmp_path, capsys, text, msg):
    (tmp_path / "broken.h5").write_bytes(b"not hdf5")
    job = write_job(tmp_path, textwrap.dedent(text))
    run = tmp_path / "run"
    code = main(["couple", str(job), "--out", str(run), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and msg in err and "Traceback" not in err
    assert err.count("\n") == 1                             # one message
    assert not run.exists() or not any(run.glob("v*"))      # nothing written


def test_every_key_that_names_a_file_has_the_file_name_rule():
    """Issue 31 B9: each key of the job spec that names a file (or a
    folder) is checked for what no file name can hold -- a NUL, a name
    longer than 255 bytes -- by one rule; a new such key must use it."""
    from fbsfast.app.jobs.spec import SCHEMA

    named = {f"{table}.{key}" for table, t in SCHEMA.items() for key, rule in t.keys.items()
             if getattr(rule, "names_a_file", False)}
    assert named == {"substructures.NAME.path", "connections[i].file", "tpa.frf", "tpa.responses",
                     "tpa.transfer[i].frf"}
    for path in sorted(named):
        table, key = path.rsplit(".", 1)
        rule = SCHEMA[table].keys[key]
        assert rule("d/" + "a" * 252 + ".h5", path, "job.toml") == "d/" + "a" * 252 + ".h5"    # 255 bytes
        for bad in ("a" * 256, "x/" + "é" * 128, "a\0b", "d/" * 2049):
            with pytest.raises(JobError, match=f"key '{re.escape(path)}' must be"):
                rule(bad, path, "job.toml")


def test_unreadable_job_file(tmp_path, capsys):
    assert main(["couple", str(tmp_path / "nope.toml"), "--quiet"]) == 2
    assert "cannot read the job file" in capsys.readouterr().err


def test_files_from_disk_with_rigid_spring_and_ground_connections(tmp_path):
    """A job on UFF and HDF5 files (the lab's case) equals the API on the same FRFs."""
    ds = road_noise("S")
    fio.write_uff(tmp_path / "a.uff", ds.A)
    fio.write_hdf5(tmp_path / "b.h5", ds.B)
    conns = []
    asm = fbsfast.Assembly().add("A", fio.read(tmp_path / "a.uff")).add("B", fio.read(tmp_path / "b.h5"))
    for a, ad, b, bd, conn, name in ds.connections[:3]:
        k = {"X": 1e6, "Y": 2e6, "Z": 5e5}
        conns.append(f'[[connections]]\nname = "{name}"\na = "A"\na_dofs = {json.dumps(ad)}\nb = "B"\n'
                     f'b_dofs = {json.dumps(bd)}\ntype = "spring"\nk = {{ X = 1e6, Y = 2e6, Z = 5e5 }}\n'
                     f'loss_factor = 0.05\n')
        asm.connect("A", ad, "B", bd, fbsfast.Spring(k, loss_factor=0.05), name=name)
    a, ad, b, bd, _, name = ds.connections[3]
    conns.append(f'[[connections]]\nname = "{name}"\na = "A"\na_dofs = {json.dumps(ad)}\nb = "B"\n'
                 f'b_dofs = {json.dumps(bd)}\n')
    asm.connect("A", ad, "B", bd, fbsfast.Rigid(), name=name)
    conns.append('[[connections]]\nname = "strut"\na = "A"\na_dofs = ["FRLI1:+Z"]\ntype = "spring"\nk = 3e4\n')
    asm.connect("A", ["FRLI1:+Z"], None, connector=fbsfast.Spring(3e4), name="strut")
    text = (f'[job]\noutputs = {json.dumps(OUTS)}\ninputs = {json.dumps(INS)}\nformats = ["npz"]\ninfo = false\n'
            f'[substructures.A]\npath = "a.uff"\n[substructures.B]\npath = "b.h5"\n\n' + "\n".join(conns))
    job = write_job(tmp_path, text)
    assert main(["couple", str(job), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    got = results(tmp_path / "run")["v0001"]
    assert np.array_equal(got, asm.couple(OUTS, INS).data)
    man = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert man["variants"][0]["cond"] is None                # info = false


def test_conditioning_in_a_job_equals_the_api(tmp_path):
    text = JOB.format(outs=json.dumps(OUTS), ins=json.dumps(INS), formats='["npz"]').replace(
        'size = "S"', 'size = "S"\nnoise = 0.01').replace(
        "[variants.grid]", '[conditioning]\nsymmetrise = { substructures = ["B"], bands = 4 }\n'
                           '[variants]\nlist = [ { symmetrise = true }, { symmetrise = false } ]\n[variants.grid]')
    job = write_job(tmp_path, text)
    assert main(["couple", str(job), "--out", str(tmp_path / "run"), "--quiet"]) == 0
    r = results(tmp_path / "run")
    ds = road_noise("S", noise=0.01)
    B = ds.B
    o = {x: k for k, x in enumerate(B.outputs)}
    i = {x: k for k, x in enumerate(B.inputs)}
    both = [x for x in B.outputs if x in i]
    pairs = [((o[a], i[b]), (o[b], i[a])) for n, a in enumerate(both) for b in both[n + 1:]]
    Bs = fbsfast.FRF(ds.freq, fbsfast.symmetrise(B.data, pairs=pairs, bands=4), B.outputs, B.inputs)
    asm = ds.assembly(B=Bs)
    asm2 = fbsfast.Assembly().add("A", ds.A).add("B", Bs)
    for a, ad, b, bd, conn, name in ds.connections:
        conn = fbsfast.Spring(5e4) if name == "GUIL" else conn
        asm2.connect(a, ad, b, bd, conn, name=name)
    assert np.array_equal(r["v0001"], asm2.couple(OUTS, INS, rtol=1e-10).data)
    assert not np.allclose(r["v0001"], r["v0005"])           # symmetrise off differs
    del asm


def test_info_and_report(tmp_path, capsys):
    job = write_job(tmp_path)
    run = tmp_path / "run"
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["info", str(run / "v0001.h5"), str(run / "v0001.npz")]) == 0
    out = capsys.readouterr().out
    assert "lines:   512" in out and "outputs: 2: B/mic:reri:S, A/FRLI1:+X" in out and "receptance" in out
    assert main(["report", str(run), "--outputs", "B/mic:reri:S", "--inputs", "A/ti_l:INP:+Z",
                 "--band", "20", "300"]) == 0
    md = (run / "report.md").read_text()
    assert md.count("| v000") == 4 and "stiffness.GUIL" in md and "RMS B/mic:reri:S/A/ti_l:INP:+Z" in md
    assert (run / "report_1.png").stat().st_size > 1000 and (run / "report.html").stat().st_size > 500
    # the plot's legends hold each variant's parameter values, its axis the unit and dB reference
    from fbsfast import plots
    from fbsfast.app.jobs.run import read_manifest
    man = read_manifest(run)
    legends = [plots.variant_legend({k: v["params"][k] for k in sorted(v["params"])}, v["name"])
               for v in man["variants"]]
    assert legends[0].startswith("v0001: ") and "stiffness.GUIL=5e+04" in legends[0] and "loss_factor=0" in legends[0]
    assert (run / "model_3d.html").stat().st_size > 1_000_000 and "model_3d.html" in md
    assert main(["report", str(run), "--outputs", "B/nope:+X"]) == 2
    assert "no FRF B/nope:+X" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "nope.h5")]) == 2
    assert main(["report", str(tmp_path)]) == 2


def test_the_example_job_parses_and_names_real_connections():
    job = load_job(Path(__file__).parents[1] / "examples" / "roadnoise_job.toml")
    assert len(job.variants) == 6
    fbsfast.app.jobs.preflight(job)                              # every label and parameter resolves


def test_job_errors_are_value_errors():
    assert issubclass(JobError, ValueError)


def test_default_run_directory_is_in_the_working_directory(tmp_path, monkeypatch):
    """``fbsfast couple src/job.toml`` writes ./job/, not src/job/ (a source tree stays clean)."""
    src = tmp_path / "src"
    src.mkdir()
    job = write_job(src)
    cwd = tmp_path / "work"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    assert main(["couple", str(job), "--quiet"]) == 0
    assert (cwd / "job" / "manifest.json").exists()
    assert sorted(p.name for p in src.iterdir()) == ["job.toml"]
    assert not (cwd / "job" / ".fbsfast-run.lock").exists()


def test_the_lock_is_removed_on_error_and_refuses_a_second_run(tmp_path, capsys):
    from fbsfast.app.jobs.run import RunLock

    job = write_job(tmp_path)
    run = tmp_path / "run"
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 0
    lock = run / ".fbsfast-run.lock"
    assert not lock.exists()
    capsys.readouterr()
    assert main(["couple", str(job), "--out", str(run), "--quiet"]) == 2      # refused inside the lock
    assert "holds a run already" in capsys.readouterr().err
    assert not lock.exists()
    with RunLock(run):                                                       # a run in progress
        assert lock.read_text().strip() == str(os.getpid())
        assert main(["couple", str(job), "--out", str(run), "--quiet", "--resume"]) == 2
        err = capsys.readouterr().err
        assert "another fbsfast couple is running" in err and str(os.getpid()) in err
        assert lock.exists()                                                 # the refused run leaves it alone
    assert not lock.exists()


def test_the_lock_is_removed_on_ctrl_c(tmp_path):
    job = write_job(tmp_path)
    run = tmp_path / "run"
    env = dict(os.environ, FBSFAST_JOB_THROTTLE="30")
    # a harness that starts the tests in the background has SIGINT ignored, and an ignored SIGINT is
    # inherited (Python then installs no KeyboardInterrupt handler): the child gets the default back
    proc = subprocess.Popen([sys.executable, "-m", "fbsfast.app.cli", "couple", str(job), "--out", str(run), "--quiet"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lock = run / ".fbsfast-run.lock"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            m = run / "manifest.json"
            if m.exists() and json.loads(m.read_text())["variants"][0]["status"] == "done":
                break
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.05)
        else:
            raise AssertionError("the first variant did not finish in time")
        assert lock.exists()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(120) == 130   # generous: a loaded machine may take long to reach the handler
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "interrupted" in proc.stderr.read().decode()
    assert not lock.exists()
