"""``fbsfast couple --executor dask``: the shared inputs (the generated
dataset) are made once per worker, not once per variant, and the run's
manifest and report say how long that setup took against the compute
(issue 31 F). The results equal the local executor's bit for bit."""

from __future__ import annotations

import json
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from fbsfast import io as fio
from fbsfast.app.cli import main
from fbsfast.app.jobs import build

OUTS = ["B/mic:reri:S", "A/FRLI1:+X"]
INS = ["A/ti_l:INP:+Z"]

JOB = """
[job]
name = "dask setup"
outputs = {outs}
inputs = {ins}
formats = ["npz"]
rtol = 1e-10
chunk_lines = 200

[dataset]
size = "S"

[variants.grid]
"stiffness.GUIL" = [5e4, 1e5, 2e5, 4e5]
"loss_factor" = [0.0, 0.1]
"""

#: road_noise calls in this process (a worker's, once :func:`count_builds` ran there)
BUILDS: Counter = Counter()


def count_builds() -> None:
    """Run on each worker: count every generation of a road-noise dataset."""
    if getattr(build.road_noise, "counted", False):
        return
    real = build.road_noise

    def counted(size="S", **kw):
        BUILDS[f"{size}/{kw.get('seed', 0)}"] += 1
        return real(size, **kw)

    counted.counted = True
    build.road_noise = counted


def builds() -> dict[str, int]:
    """This worker's count since the last call (reset)."""
    out = dict(BUILDS)
    BUILDS.clear()
    return out


@pytest.fixture(scope="module")
def cluster():
    """Two worker processes of two threads: two variants start at once on each worker, both needing the data."""
    distributed = pytest.importorskip("distributed", reason="dask.distributed is in the test extras")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=2, processes=True,
                                  dashboard_address=None) as c, distributed.Client(c) as client:
        client.run(count_builds)
        yield c, client


def write_job(tmp_path: Path) -> Path:
    p = tmp_path / "job.toml"
    p.write_text(JOB.format(outs=json.dumps(OUTS), ins=json.dumps(INS)))
    return p


def frfs(run: Path) -> dict[str, object]:
    man = json.loads((run / "manifest.json").read_text())
    return {v["name"]: fio.read(run / v["files"][0]["path"]) for v in man["variants"]}


def test_concurrent_tasks_in_one_process_make_a_shared_input_once():
    # two threads of one worker asking for the same dataset at once: one makes it, the other waits for it
    made = []

    def make():
        made.append(threading.get_ident())
        time.sleep(0.3)
        return object()

    key = ("test-shared-input", time.monotonic_ns())
    got = []
    threads = [threading.Thread(target=lambda: got.append(build.cached(key, make))) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(made) == 1 and len(got) == 4 and all(g is got[0] for g in got)


def test_dask_makes_the_dataset_once_per_worker_and_reports_setup_and_compute(tmp_path, cluster):
    job = write_job(tmp_path)
    local = tmp_path / "local"
    assert main(["couple", str(job), "--out", str(local), "--quiet"]) == 0
    out = tmp_path / "dask"
    c, client = cluster
    client.run(builds)
    assert main(["couple", str(job), "--out", str(out), "--quiet", "--executor", "dask",
                 "--scheduler", c.scheduler_address, "--threads", "1"]) == 0
    counts = client.run(builds)
    assert len(counts) == 2
    # each worker generated the dataset at most once (none where the driver scattered it)
    assert all(c.get("S/0", 0) <= 1 for c in counts.values()), counts
    a, b = frfs(local), frfs(out)
    assert a.keys() == b.keys() and len(a) == 8
    for k in a:
        assert np.array_equal(a[k].data, b[k].data) and np.array_equal(a[k].freq, b[k].freq)
        assert a[k].outputs == b[k].outputs and a[k].inputs == b[k].inputs
    # the manifest's setup entries: the driver's, the scatter, each worker's, against the compute
    man = json.loads((out / "manifest.json").read_text())
    setup = man["setup"]
    assert setup["executor"] == "dask" and setup["driver_seconds"] > 0
    assert setup["shared"] == ["road_noise(size='S', seed=0, noise=0.0)"]
    assert len(setup["workers"]) == 2 and sum(w["tasks"] for w in setup["workers"].values()) == 8
    for w in setup["workers"].values():
        made = [m for m in w["made"] if m.startswith("road_noise")]
        assert made == [] and w["seconds"] >= 0 and w["compute_seconds"] > 0
    assert setup["compute_seconds"] == pytest.approx(sum(v["seconds"] for v in man["variants"]))
    # ... and the report says it
    assert main(["report", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "Setup" in md and "compute" in md and "scatter" in md


def test_local_run_records_setup_against_compute(tmp_path):
    job = write_job(tmp_path)
    out = tmp_path / "local"
    assert main(["couple", str(job), "--out", str(out), "--quiet"]) == 0
    man = json.loads((out / "manifest.json").read_text())
    setup = man["setup"]
    assert setup["executor"] == "local" and setup["driver_seconds"] > 0
    assert setup["compute_seconds"] == pytest.approx(sum(v["seconds"] for v in man["variants"]))
    assert all(v["setup_seconds"] >= 0 for v in man["variants"])
    assert main(["report", str(out)]) == 0
    assert "Setup" in (out / "report.md").read_text()


def test_a_worker_without_the_scattered_data_makes_it_once(tmp_path, cluster):
    # the dataset varies with the variants: the driver holds variant 0's (seed 1) and scatters it; the
    # other (seed 2) each worker makes at most once, however many of its tasks start at once
    job = tmp_path / "job.toml"
    job.write_text(JOB.format(outs=json.dumps(OUTS), ins=json.dumps(INS)).replace(
        '"loss_factor" = [0.0, 0.1]', '"dataset.seed" = [1, 2]'))
    c, client = cluster
    client.run(builds)
    assert main(["couple", str(job), "--out", str(tmp_path / "dask"), "--quiet", "--executor", "dask",
                 "--scheduler", c.scheduler_address, "--threads", "1"]) == 0
    counts = client.run(builds)
    # seed 1, variant 0's, the driver built and scattered; seed 2 each worker made once at most
    assert all(c.get("S/1", 0) == 0 and c.get("S/2", 0) <= 1 for c in counts.values()), counts
    assert main(["couple", str(job), "--out", str(tmp_path / "local"), "--quiet"]) == 0
    a, b = frfs(tmp_path / "local"), frfs(tmp_path / "dask")
    assert a.keys() == b.keys() and all(np.array_equal(a[k].data, b[k].data) for k in a)
