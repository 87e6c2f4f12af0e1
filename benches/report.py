"""What a benchmark run writes: the machine, the tables printed and in
``BENCHMARKS.md`` (between the bench markers), ``results.json``."""

from __future__ import annotations

import contextlib
import json
import os
import platform
import subprocess
import tempfile
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_info

import fbsfast
import scaling as scaling_mod
from env import OPENBLAS_OVERRIDES, REEXEC_MARKER
from harness import MB, MD_BEGIN, MD_END, NOISY_SPREAD, Bench, CaseResult, PeakMemory, describe_target

HERE = Path(__file__).resolve().parent
SCALING_PNG = "scaling.png"


def machine_info(bench: Bench) -> dict[str, Any]:
    info: dict[str, Any] = {}
    model, cores = None, set()
    try:
        phys = None
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, val = line.partition(":")
                key, val = key.strip(), val.strip()
                if key == "model name" and model is None:
                    model = val
                elif key == "physical id":
                    phys = val
                elif key == "core id":
                    cores.add((phys, val))
    except OSError:
        pass
    info["cpu_model"] = model or platform.processor() or "unknown"
    info["logical_cpus"] = os.cpu_count()
    info["usable_cpus"] = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    info["physical_cores"] = len(cores) or None
    try:
        with open("/proc/meminfo") as f:
            info["mem_total_gb"] = round(int(f.readline().split()[1]) / 1024 / 1024, 1)
        with open("/proc/loadavg") as f:
            info["loadavg_at_start"] = f.read().split()[:3]
    except OSError:
        pass
    info["date"] = datetime.now().astimezone().isoformat(timespec="seconds")
    info["python"] = platform.python_version()
    info["platform"] = platform.platform()
    info["numpy"] = np.__version__
    info["fbsfast"] = fbsfast.__version__
    info["fbsfast_threads"] = bench.fbsfast_threads()
    info["blas"] = [
        {**{k: d.get(k) for k in ("user_api", "internal_api", "version", "num_threads", "architecture",
                                   "threading_layer")},
         "library": os.path.basename(d.get("filepath", ""))}
        for d in threadpool_info()
    ]
    removed = os.environ.get(REEXEC_MARKER)
    info["openblas_env_removed"] = json.loads(removed) if removed else {}
    still = {k: os.environ[k] for k in OPENBLAS_OVERRIDES if k in os.environ}
    if still:
        info["openblas_env_still_set"] = still
    info["memory_method"] = PeakMemory.method
    try:
        root = HERE.parent
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        info["git_commit"] = commit + ("+dirty" if dirty else "") if commit else None
    except (OSError, subprocess.SubprocessError):
        info["git_commit"] = None
    return info


def _fmt_t(t: float) -> str:
    return f"{t:.4f}" if t < 10 else f"{t:.2f}"


def _fmt_rate(r: float) -> str:
    return f"{r:,.0f}"


def table_rows(case: dict[str, Any]) -> list[list[str]]:
    """contender | time (s) | lines/s | t / t_fbsfast | peak extra MB | max rel err | runs, from a case's JSON
    (a row doing part of the case's work, ``work`` < 1: lines/s and the ratio per unit of work)."""
    fb = next(c for c in case["contenders"] if c["name"] == case["ratios_against"])["best_s"]
    rows = []
    for c in case["contenders"]:
        b = c["best_s"]
        err = "reference" if c["is_reference"] else (f"{c['max_rel_err']:.1e}" if c["max_rel_err"] is not None else "—")
        rows.append([c["name"], _fmt_t(b), _fmt_rate(c["lines_per_s"]), f"{b / c.get('work', 1.0) / fb:.2f}",
                     f"{c['peak_extra_mb']:.1f}",
                     err, str(c["runs"])])
    lim = case.get("limit")
    if lim is not None and lim.get("kind") == "roofline":
        t = lim["floor_seconds"]
        rows.append([f"limit: roofline ({lim['bound']}-bound)", _fmt_t(t), _fmt_rate(lim["lines_per_s"]),
                     f"{t / fb:.2f}", "—", "—", "—"])
    return rows


def floors_table(doc: dict[str, Any]) -> list[str]:
    """One row per case with a roofline or a thread comparison: fbsfast against
    its floor, and its parallel efficiency."""
    rows = []
    for key, case in doc["cases"].items():
        lim, th = case.get("limit") or {}, case.get("threads") or {}
        if lim.get("kind") != "roofline" and not th:
            continue
        fb = next(c for c in case["contenders"] if c["name"] == case["ratios_against"])["best_s"]
        rows.append([key, case["ratios_against"], _fmt_t(fb),
                     _fmt_t(lim["floor_seconds"]) if lim else "—",
                     lim.get("bound", "—"),
                     f"{lim['fbsfast_over_floor']:.2f}" if lim else "—",
                     _fmt_t(th["one_thread_s"]) if th else "—",
                     f"{th['speedup']:.2f}x / {th['efficiency']:.0%}" if th else "—"])
    if not rows:
        return []
    head = ["case", "fbsfast row", "time (s)", "floor (s)", "bound", "time / floor", "1 thread (s)",
            "speed-up / efficiency"]
    return ["### Floors and threads", "",
            "The floor of every case is measured in the same run: `max(bytes that must be read and written / "
            "numpy copy bandwidth, real flops needed / zgemm rate on the cores used)`, and for data "
            "streamed from disk (it does not fit in memory) `bytes read from disk / the disk's read "
            "bandwidth` measured by a cold read (each case's note says what it counts). The last columns "
            "compare the fbsfast row with the same call on one thread.", "",
            "| " + " | ".join(head) + " |", "|" + "|".join(["---"] * 2 + ["---:"] * (len(head) - 2)) + "|",
            *("| " + " | ".join(r) + " |" for r in rows), ""]


HEADER = ["contender", "time (s)", "lines/s", "t / t_fbsfast", "peak extra MB", "max rel err", "runs"]


def print_case(res: CaseResult, quick: bool) -> None:
    print()
    print(f"== Case {res.case}: {res.title} ==")
    print(f"   output {res.output_bytes / MB:.1f} MB; ratios against {res.fbsfast_ref} "
          f"(t / t_fbsfast > 1: fbsfast is that many times faster); errors against {res.reference}")
    rows = table_rows(case_json(res))
    widths = [max(len(HEADER[i]), *(len(r[i]) for r in rows)) for i in range(len(HEADER))]
    line = "  ".join(h.ljust(widths[0]) if i == 0 else h.rjust(widths[i]) for i, h in enumerate(HEADER))
    print("   " + line)
    print("   " + "-" * len(line))
    for r in rows:
        print("   " + "  ".join(v.ljust(widths[0]) if i == 0 else v.rjust(widths[i]) for i, v in enumerate(r)))
    for c in res.contenders:
        if c.note:
            print(f"   * {c.name}: {c.note}")
    for c in res.contenders:
        if c.spread is not None and c.spread > NOISY_SPREAD:
            print(f"   ! noisy: {c.name}: second-best run {c.spread:.2f}x the best (times "
                  f"{', '.join(f'{t:.3f}' for t in c.measured.times)} s)")
    for t in res.targets:
        tag = "MET   " if t.met else "MISSED"
        print(f"   [{tag}] {t.describe()}" + ("  (quick mode: not representative)" if quick else ""))
    for n in res.notes:
        print(f"   note: {n}")


def case_json(res: CaseResult) -> dict[str, Any]:
    fb = res.get(res.fbsfast_ref).measured.best
    return {
        "title": res.title,
        "params": res.params,
        "output_bytes": res.output_bytes,
        "reference": res.reference,
        "ratios_against": res.fbsfast_ref,
        "contenders": [
            {"name": c.name, "kind": c.kind, "is_reference": c.name == res.reference, "note": c.note, "runs": c.runs,
             "times_s": c.measured.times, "best_s": c.measured.best, "work": c.work,
             "lines_per_s": res.nf * c.work / c.measured.best,
             "t_over_fbsfast": c.measured.best / c.work / fb, "peak_extra_mb": c.measured.peak_mb,
             "max_rel_err": c.error, "spread": c.spread}
            for c in res.contenders
        ],
        "limit": res.limit,
        "threads": res.threads,
        "targets": [{"text": t.text, "value": t.value, "threshold": t.threshold, "unit": t.unit, "met": t.met}
                    for t in res.targets],
        "notes": res.notes,
    }


def atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)        # mkstemp makes 0600; give the usual mode
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def load_results(path: Path) -> dict[str, Any]:
    """The previous results file (empty if missing or of another schema)."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if doc.get("schema") == 1:  # one run for every case: give each case that run's details
        info, settings = doc.get("machine", {}), doc.get("settings", {})
        run = {k: info.get(k) for k in ("date", "git_commit", "loadavg_at_start", "fbsfast", "fbsfast_threads")}
        run.update(repeat=settings.get("repeat"), quick=settings.get("quick"))
        doc = {**doc, "schema": 2, "cases": {k: {**c, "run": run} for k, c in doc.get("cases", {}).items()}}
    return doc if doc.get("schema") == 2 else {}


def machine_label(info: dict[str, Any]) -> str:
    """The processor and BLAS a run measured on, in a few words."""
    blas = next((b for b in info.get("blas", []) if b.get("user_api") == "blas"), {})
    return (f"{info.get('cpu_model')}, numpy {info.get('numpy')} ({blas.get('internal_api')} "
            f"{blas.get('version')}, {blas.get('architecture')})")


def results_json(info: dict[str, Any], settings: dict[str, Any], results: list[CaseResult],
                 previous: dict[str, Any], scaling: dict[str, Any] | None = None) -> str:
    """This run's cases merged into the previous file's: each case keeps the
    date, commit, load, settings and machine of the run that measured it (a
    case from before machines were recorded per case gets the previous
    file's)."""
    cases = dict(previous.get("cases", {}))
    if previous.get("machine"):
        before = machine_label(previous["machine"])
        cases = {k: c if "machine" in c.get("run", {}) else {**c, "run": {**c.get("run", {}), "machine": before}}
                 for k, c in cases.items()}
    run = {k: info.get(k) for k in ("date", "git_commit", "loadavg_at_start", "fbsfast", "fbsfast_threads")}
    run.update(repeat=settings["repeat"], quick=settings["quick"], machine=machine_label(info))
    for r in results:
        cases[r.case] = {**case_json(r), "run": run}
    doc = {"schema": 2, "machine": info, "settings": settings,
           "cases": {k: cases[k] for k in sorted(cases, key=int)}}
    if scaling is not None:
        doc["scaling"] = {**scaling, "run": run}
    elif "scaling" in previous:
        doc["scaling"] = previous["scaling"]
    return json.dumps(doc, indent=2, ensure_ascii=False) + "\n"


def markdown_block(doc: dict[str, Any]) -> str:
    """The markdown tables of every case in a results document."""
    info = doc["machine"]
    blas = next((b for b in info["blas"] if b.get("user_api") == "blas"), {})
    out = [
        f"_Generated by `benches/run.py` from `benches/results.json`; the last run: {info['cpu_model']}, "
        f"{info['usable_cpus']} usable CPUs, {info.get('mem_total_gb')} GB, numpy {info['numpy']} "
        f"({blas.get('internal_api')} {blas.get('version')}, {blas.get('architecture')}, "
        f"{blas.get('num_threads')} threads), fbsfast {info['fbsfast']}. Each case names the machine "
        f"it was measured on. Best of the interleaved runs "
        f"(column `runs`); peak extra memory by {info['memory_method']}._",
        "",
    ]
    out += floors_table(doc)
    scaling_done = "scaling" not in doc
    for key, case in doc["cases"].items():
        if not scaling_done and int(key) > 9:        # case 9 (scaling) in its place
            out += scaling_mod.markdown(doc["scaling"], f"benches/{SCALING_PNG}")
            scaling_done = True
        run = case.get("run", {})
        out += [f"### Case {key}: {case['title']}", ""]
        if run.get("quick"):
            out += ["**Quick mode (nf / 16): smoke test, figures not representative.**", ""]
        load = " ".join(run.get("loadavg_at_start") or [])
        on = f" on {run['machine']}" if run.get("machine") else ""
        out += [f"Measured {run.get('date')}{on} at commit `{run.get('git_commit')}` with {run.get('fbsfast_threads')} "
                f"fbsfast threads (load average at start {load}). Output {case['output_bytes'] / MB:.1f} MB. "
                f"`t / t_fbsfast` is against {case['ratios_against']}; errors (max over lines of the relative "
                f"Frobenius error) against {case['reference']}.", "",
                "| " + " | ".join(HEADER) + " |",
                "|" + "|".join(["---"] + ["---:"] * (len(HEADER) - 1)) + "|"]
        out += ["| " + " | ".join(r) + " |" for r in table_rows(case)]
        out.append("")
        for c in case["contenders"]:
            if c["note"]:
                out.append(f"- {c['name']}: {c['note']}")
        for c in case["contenders"]:
            if c["spread"] is not None and c["spread"] > NOISY_SPREAD:
                out.append(f"- noisy: {c['name']}: second-best run {c['spread']:.2f}x the best")
        for t in case["targets"]:
            desc = describe_target(t["text"], t["value"], t["threshold"], t["unit"])
            out.append(f"- {'**met**' if t['met'] else '**MISSED**'}: {desc}")
        for n in case["notes"]:
            out.append(f"- {n}")
        out.append("")
    if not scaling_done:
        out += scaling_mod.markdown(doc["scaling"], f"benches/{SCALING_PNG}")
    return "\n".join(out).rstrip() + "\n"


def update_markdown(path: Path, block: str) -> None:
    """Replace the text between the bench markers (create the file if missing)."""
    fresh = f"{MD_BEGIN}\n{block}{MD_END}\n"
    if not path.exists():
        atomic_write(path, fresh)
        return
    text = path.read_text(encoding="utf-8")
    i, j = text.find(MD_BEGIN), text.find(MD_END)
    if i < 0 or j < 0 or j < i:
        print(f"[bench] {path}: no {MD_BEGIN} ... {MD_END} markers, appending them at the end")
        sep = "" if text.endswith("\n") or not text else "\n"
        atomic_write(path, text + sep + ("\n" if text else "") + fresh)
        return
    atomic_write(path, text[:i + len(MD_BEGIN)] + "\n" + block + text[j:])
