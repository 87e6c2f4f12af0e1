"""Case 19: a batch of 80 coupling variants on road-noise M (issue 31 F):
``fbsfast couple`` with the local executor against the dask executor on a
``LocalCluster`` of 2 worker processes, each run from a cold start (no
dataset cached in the driver nor in the workers): the cluster running (its
workers' caches emptied before each run; the target row), and started and
closed inside the call (``--executor dask`` without ``--scheduler``). The
dask driver generates the dataset once (its preflight) and scatters it to
the workers once; before, every worker generated it again. The variants'
results must be identical to the local run's (max rel err 0)."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np

from fbsfast import io as fio
from fbsfast.app.jobs import execute, load_job
from fbsfast.app.jobs.build import clear_cache
from harness import HERE, Bench, CaseResult, Contender, ErrorCheck, Target, Work, attach_roofline, interleave

VARIANTS = 80
WORKERS = 2
TARGET = 1.5                  # the dask run within 1.5x the local run's time
DASK = f"fbsfast couple, dask LocalCluster of {WORKERS} processes"
OUTS = ["B/mic:reri:S", "A/FRLI1:+X", "A/SARL:+Z"]
INS = ["A/ti_l:INP:+Z", "A/ti_l:INP:+RX"]

JOB = """
[job]
name = "case 19: 80 variants"
outputs = {outs}
inputs = {ins}
formats = ["npz"]
rtol = 1e-10

[dataset]
size = "{size}"

[variants.grid]
"stiffness.GUIL" = {stiffness}
"loss_factor" = [0.0, 0.05, 0.1, 0.2]
"""


def _stack(out) -> np.ndarray:
    """Every variant's coupled FRFs of a run directory, one after the other along the lines."""
    man = json.loads((out / "manifest.json").read_text())
    assert all(v["status"] == "done" for v in man["variants"]), "a variant failed"
    return np.concatenate([fio.read(out / v["files"][0]["path"]).data for v in man["variants"]])


def run(bench: Bench) -> CaseResult:
    from distributed import Client, LocalCluster

    size = "S" if bench.quick else "M"
    work = HERE / "out" / "case19"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    stiffness = [float(k) for k in np.geomspace(2e4, 2e6, VARIANTS // 4)]
    path = work / "job.toml"
    path.write_text(JOB.format(outs=json.dumps(OUTS), ins=json.dumps(INS), size=size, stiffness=stiffness))
    job = load_job(path)
    setups: dict[str, dict] = {}
    quiet = lambda s: None  # noqa: E731

    def local():
        clear_cache()                            # a cold start, like a new `fbsfast couple`
        out = work / "local"
        execute(job, out, force=True, threads=bench.threads, executor="local", progress=False, log=quiet)
        setups["local"] = json.loads((out / "manifest.json").read_text())["setup"]
        return out

    def dask(address: str | None, key: str):
        clear_cache()
        out = work / key
        execute(job, out, force=True, threads=bench.threads, executor="dask", scheduler=address,
                progress=False, log=quiet)
        setups[key] = json.loads((out / "manifest.json").read_text())["setup"]
        return out

    with LocalCluster(n_workers=WORKERS, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:

        def running():
            client.run(clear_cache)              # the workers up, their caches empty: a cold start of the data
            return dask(cluster.scheduler_address, "dask")

        def started():                           # `--executor dask` without --scheduler: its own LocalCluster
            return dask(None, "dask_started")

        cs = [Contender("fbsfast couple, local executor", local, "fbsfast",
                        f"{VARIANTS} variants in this process, all cores", to_lines=_stack),
              Contender(DASK, running, "fbsfast",
                        "the cluster running, its workers' caches emptied before each run; the dataset "
                        "scattered once", to_lines=_stack),
              Contender(f"{DASK}, started in the call", started, "fbsfast",
                        f"--executor dask without --scheduler: a LocalCluster of {WORKERS} processes started and "
                        "closed inside the call", to_lines=_stack)]
        check = ErrorCheck(cs[0].name)
        interleave("19", cs, min(bench.repeat, 3), check)
    ds = job.spec["dataset"]
    clear_cache()
    nf = len(fio.read(work / "local" / "v0001.npz").freq)
    res = CaseResult("19", f"a batch of {VARIANTS} coupling variants on road-noise {size} ({nf} lines, "
                     f"{len(OUTS)} outputs x {len(INS)} inputs): local executor vs dask LocalCluster of "
                     f"{WORKERS} processes", nf * VARIANTS,
                     {"size": size, "nf": nf, "variants": VARIANTS, "workers": WORKERS, "dataset": ds,
                      "cpus": os.cpu_count(), "setup": setups},
                     VARIANTS * nf * len(OUTS) * len(INS) * 16, cs, cs[0].name, cs[0].name)
    ratio = cs[1].measured.best / cs[0].measured.best
    res.targets.append(Target(f"dask executor (a running LocalCluster of {WORKERS} worker processes) within "
                              f"{TARGET:g}x the local executor", ratio, TARGET, "x_max"))
    res.notes.append(f"with the cluster's start: {cs[2].measured.best / cs[0].measured.best:.2f}x the local "
                     "executor.")
    for name, s in setups.items():
        w = s["workers"].values()
        res.notes.append(f"{name} (last run): driver setup {s['driver_seconds']:.2f} s, scatter "
                         f"{s['scatter_seconds']:.2f} s, worker setup {max((x['seconds'] for x in w), default=0):.2f}"
                         f" s at most, inputs made on the workers: "
                         f"{sum(1 for x in w for m in x['made'] if m.startswith('road_noise'))}, compute "
                         f"{s['compute_seconds']:.2f} s summed over the tasks.")
    man = json.loads((work / "local" / "manifest.json").read_text())
    m = man["variants"][0]["cond"]["interface_size"]        # interface DoFs
    p, q = len(OUTS), len(INS)
    attach_roofline(res, bench, Work(VARIANTS * nf * 16 * (p * m + 2 * m * m + m * q + p * q + m),
                                     VARIANTS * nf * (8 / 3 * m**3 + 8 * m * m * q + 8 * p * m * q),
                                     "per variant: read x, Cc's blocks, y, write Y_C; LU, solve, product "
                                     "(the dataset's generation not counted)"))
    shutil.rmtree(work, ignore_errors=True)
    return res
