"""The ``fbsfast demo`` command line."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest


def run(cmd, timeout=120):
    env = dict(os.environ, FBSFAST_NUM_THREADS="2")
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def check_demo_output(res):
    assert res.returncode == 0, res.stdout + res.stderr
    out = res.stdout
    assert "OK" in out and "FAILED" not in out
    # the table: every case is there, with 100 lines
    for case in ["rigid joint", "spring joint", "decouple B from A+B", "random n=40+80"]:
        assert case in out, out
    rows = [line for line in out.splitlines() if " 100 " in line]
    assert len(rows) == 4, out


# The module form always; the console script too where it is installed on PATH.
FORMS = {"module": [sys.executable, "-m", "fbsfast.cli"]}
if shutil.which("fbsfast") is not None:
    FORMS["console_script"] = [shutil.which("fbsfast")]


@pytest.mark.parametrize("form", list(FORMS))
def test_demo(form):
    check_demo_output(run([*FORMS[form], "demo", "--lines", "100"]))


@pytest.mark.parametrize(
    "args,code,msg",
    [
        (["demo", "--lines", "1"], 2, "--lines must be at least 2"),
        (["demo", "--lines", "many"], 2, "invalid int value"),
        ([], 2, "required"),
        (["frobnicate"], 2, "invalid choice"),
    ],
)
def test_bad_command_lines(args, code, msg):
    res = run([sys.executable, "-m", "fbsfast.cli", *args])
    assert res.returncode == code
    assert msg in res.stderr
