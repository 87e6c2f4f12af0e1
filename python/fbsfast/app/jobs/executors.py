"""Running a job: :func:`execute` prepares the run directory and runs every
variant not yet done; the tasks execute in this process (``--executor local``)
or on a dask.distributed cluster (``--executor dask``). Either way the
driver gathers the results and writes every file; the results are identical.

The inputs are made once: the driver's preflight generates the dataset,
dask scatters it to every worker once (no worker generates it again), and
each worker reads a file once (:func:`.build.cached`). The manifest's
``setup`` entry says how long that took against the compute."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .build import build_assembly, describe_input, setup_taken, shared_inputs
from .run import (
    MANIFEST,
    Run,
    RunLock,
    clean_stale,
    finish,
    preflight,
    prepare,
    result_names,
    run_task,
    setup_summary,
    stages,
    start_setup,
    utc_now,
)
from .spec import Job, JobError

__all__ = ["execute", "execute_local", "execute_dask"]


def _n_lines(job: Job) -> int | None:
    """The job's line count (loaded only when lines are distributed)."""
    if not job.spec["job"].get("distribute_lines"):
        return None
    return build_assembly(job, job.variants[0]).freq.size


def _cores() -> int:
    """The cores this process may run on (its affinity, not the machine's count)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _bar(total: int, desc: str, unit: str, enabled: bool, position: int = 0):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, position=position, leave=position == 0)


def _throttle() -> None:
    # testing aid: FBSFAST_JOB_THROTTLE seconds of pause after each variant, so that a
    # test can interrupt a run between two variants
    t = os.environ.get("FBSFAST_JOB_THROTTLE")
    if t:
        time.sleep(float(t))


def execute_local(run: Run, todo: list[int], threads, progress: bool, log) -> int:
    job = run.job
    failed = 0
    try:
        n_lines = _n_lines(job)
    except JobError as e:
        n_lines = None
        log(f"cannot load the data: {e}")
    with _bar(len(todo), "variants", "variant", progress) as vbar:
        for index in todo:
            parts, error = [], None
            try:
                tasks = run.tasks(index, n_lines)
            except JobError as e:
                tasks, error = [], str(e)
            name = run.manifest["variants"][index]["name"]
            with _bar(len(tasks), f"  {name} lines", "chunk", progress and len(tasks) > 1, 1) as lbar:
                for t in tasks:
                    try:
                        parts.append(run_task(job.text, str(job.path), t, threads))
                    except (JobError, ValueError, np.linalg.LinAlgError) as e:
                        error = str(e)
                        break
                    lbar.update(1)
            failed += not finish(run, index, parts, error, log)
            vbar.update(1)
            _throttle()
    return failed


def _scatter(client: Any, run: Run, todo: list[int], log) -> Any:
    """Send the generated datasets the driver holds (its preflight made them)
    to every worker once, so that no worker generates them again (seconds
    per worker and variant on road-noise M); None when there are none, or
    when the scatter fails (no worker up yet: each then makes its own, once)."""
    entries = shared_inputs(run.job, todo)
    if not entries:
        return None
    t0 = time.perf_counter()
    try:
        [future] = client.scatter([entries], broadcast=True, hash=False)
    except (TimeoutError, OSError) as e:
        log(f"cannot scatter the dataset to the workers ({e}): each worker generates it")
        return None
    setup = run.manifest["setup"]
    setup["scatter_seconds"] = time.perf_counter() - t0
    setup["shared"] = [describe_input(k) for k in entries]
    return future


def execute_dask(run: Run, todo: list[int], threads, scheduler: str | None, progress: bool, log) -> int:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise JobError("--executor dask needs dask.distributed: pip install 'fbsfast[dask]'") from None
    job = run.job
    cluster = None
    if scheduler:
        client = Client(scheduler)
    else:
        n = max(1, min(2, _cores()))
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    failed = 0
    try:
        n_lines = _n_lines(job)
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        shared = _scatter(client, run, todo, log)
        per_task_threads = threads or max(1, _cores() // workers)
        with _bar(len(todo), "variants", "variant", progress) as vbar:
            for group in stages(job, todo):     # a group runs once the one before it is finished
                futures, owner = [], {}
                refused: dict[int, str] = {}
                for index in group:
                    try:
                        tasks = run.tasks(index, n_lines)
                    except JobError as e:
                        refused[index] = str(e)
                        continue
                    for t in tasks:
                        fut = client.submit(run_task, job.text, str(job.path), t, per_task_threads, shared,
                                            pure=False)
                        futures.append(fut)
                        owner[fut.key] = index
                for index, error in refused.items():
                    failed += not finish(run, index, [], error, log)
                    vbar.update(1)
                left = {i: sum(1 for f in futures if owner[f.key] == i) for i in group if i not in refused}
                parts: dict[int, list] = {i: [] for i in left}
                errors: dict[int, str] = {}
                for fut in as_completed(futures):
                    index = owner[fut.key]
                    try:
                        parts[index].append(fut.result())
                    except Exception as e:  # a worker's error, re-raised here: recorded, the others go on
                        errors.setdefault(index, str(e))
                    left[index] -= 1
                    if left[index] == 0:
                        failed += not finish(run, index, parts.pop(index), errors.get(index), log)
                        vbar.update(1)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return failed


def execute(job: Job, out: Any, *, resume: bool = False, force: bool = False, threads: int | None = None,
            executor: str = "local", scheduler: str | None = None, progress: bool = True,
            log: Callable[[str], None] = print) -> int:
    """Run every variant not yet done; returns the number of failed variants."""
    if executor not in ("local", "dask"):
        raise JobError(f"unknown executor {executor!r} (local or dask)")
    setup_taken()
    t0 = time.perf_counter()
    preflight(job)
    driver = (time.perf_counter() - t0, setup_taken()[1])     # the driver's setup: variant 0's data
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with RunLock(out, log):
        run = prepare(job, out, resume, force)
        clean_stale(out, [MANIFEST] + result_names(job))
        return _execute(run, resume, threads, executor, scheduler, progress, log, driver)


def _execute(run: Run, resume: bool, threads, executor: str, scheduler, progress: bool, log,
             driver: tuple[float, list[str]] = (0.0, [])) -> int:
    job = run.job
    records = run.manifest["variants"]
    todo = []
    for r in records:
        if resume and run.verified(r):
            continue
        if resume and r.get("status") == "done":
            log(f"{r['name']}: files do not verify against the manifest: running it again")
        r.update(status="pending", files=[], error=None)
        todo.append(r["index"])
    if job.kind == "tpa" and 0 in todo:     # new forces: every transfer again
        for r in records[1:]:
            if r["index"] not in todo:
                r.update(status="pending", files=[], error=None)
                todo.append(r["index"])
        todo.sort()
    skipped = len(records) - len(todo)
    if skipped:
        log(f"resume: {skipped} of {len(records)} variants verified and kept")
    start_setup(run, executor, *driver)
    run.save()
    threads = threads or job.spec["job"].get("threads")

    if executor == "local":
        failed = execute_local(run, todo, threads, progress, log)
    else:
        failed = execute_dask(run, todo, threads, scheduler, progress, log)
    run.manifest["finished"] = utc_now()
    run.save()
    if todo:
        log(setup_summary(run.manifest["setup"]))
    return failed
