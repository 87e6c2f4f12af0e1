"""The benchmark report names, per case, the machine that measured it.

BENCHMARKS.md is regenerated from ``benches/results.json`` one case at a
time, so a file can hold cases measured on different machines; the header
names only the last run's.
"""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

BENCHES = Path(__file__).resolve().parent.parent / "benches"
sys.path.insert(0, str(BENCHES))

from report import load_results, machine_label, markdown_block, results_json  # noqa: E402


def test_every_case_names_its_machine():
    doc = load_results(BENCHES / "results.json")
    assert doc["cases"], "benches/results.json has no cases"
    for key, case in doc["cases"].items():
        assert case["run"].get("machine"), f"case {key} names no machine"


def test_a_new_run_keeps_the_machines_of_the_cases_it_did_not_measure():
    prev = copy.deepcopy(load_results(BENCHES / "results.json"))
    key = next(iter(prev["cases"]))
    del prev["cases"][key]["run"]["machine"]      # a case from before machines were recorded
    other = {**prev["machine"], "cpu_model": "Some Other CPU"}
    doc = json.loads(results_json(other, {"repeat": 5, "quick": False}, [], prev))
    before = machine_label(prev["machine"])
    assert "Some Other CPU" not in before
    assert doc["cases"][key]["run"]["machine"] == before
    assert doc["machine"]["cpu_model"] == "Some Other CPU"
    md = markdown_block(doc)
    section = md.split(f"### Case {key}:")[1].split("### Case")[0]
    assert f" on {before} at commit" in section
    assert "the last run: Some Other CPU" in md
