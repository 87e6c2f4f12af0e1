"""The ``fbsfast demo`` command line: the README's first command."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import pytest


def run(cmd, timeout=120):
    env = dict(os.environ, FBSFAST_NUM_THREADS="2", MPLBACKEND="Agg")
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


# The module form always; the console script too where it is installed on PATH.
FORMS = {"module": [sys.executable, "-m", "fbsfast.app.cli"]}
if shutil.which("fbsfast") is not None:
    FORMS["console_script"] = [shutil.which("fbsfast")]


@pytest.mark.parametrize("form", list(FORMS))
def test_demo_on_the_S_dataset(form, tmp_path):
    out = tmp_path / "demo"
    t = time.perf_counter()
    res = run([*FORMS[form], "demo", "--out", str(out), "--quiet"])
    elapsed = time.perf_counter() - t
    assert res.returncode == 0, res.stdout + res.stderr
    assert elapsed < 60
    text = res.stdout
    assert "OK: the coupling reproduces the exact assembly" in text and "FAILED" not in text
    assert "B/mic:reri:S" in text and "A/ti_l:INP:+RX" in text and "lines/s" in text
    files = sorted(p.name for p in out.iterdir())
    for name in ["report.md", "report.html", "interface_singular_values.png", "path_contributions.png",
                 "frf_mic_reri_S__ti_l_INP_Z.png", "frf_FRLI1_X__ti_l_INP_RX.png", "model_3d.html"]:
        assert name in files, files
        assert (out / name).stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "| B/mic:reri:S | A/ti_l:INP:+Z |" in report
    # no stray temporary files from the atomic writes
    assert not [f for f in files if f.startswith(".")]


def test_noisy_demo_that_misses_its_tolerance_does_not_say_ok(tmp_path):
    res = run([sys.executable, "-m", "fbsfast.app.cli", "demo", "--out", str(tmp_path), "--noise", "0.02",
               "--no-plots", "--quiet"])
    assert res.returncode == 1, res.stdout + res.stderr
    lines = res.stdout.splitlines()
    assert not [x for x in lines if x.startswith("OK")] and "OK:" not in res.stdout
    assert "TOLERANCE NOT MET" in res.stdout
    assert "after conditioning <= 3 dB" in res.stdout                     # the tolerance is stated
    assert "Why:" in res.stdout and "noise floor" in res.stdout and "What to do:" in res.stdout
    for step in ("raw", "symmetrised", "+ PCA smoothing", "+ truncation rtol=", "symmetrised + truncation",
                 "noise floor (interface blocks exact)", "lines within tol."):
        assert step in res.stdout


def test_noisy_demo_within_a_stated_tolerance_says_ok(tmp_path):
    res = run([sys.executable, "-m", "fbsfast.app.cli", "demo", "--out", str(tmp_path), "--noise", "0.001",
               "--tolerance-db", "200", "--no-plots", "--quiet"])
    assert res.returncode == 0, res.stdout + res.stderr
    assert "OK: after conditioning the worst level error is" in res.stdout and "<= 200 dB" in res.stdout


def test_version():
    import fbsfast

    res = run([sys.executable, "-m", "fbsfast.app.cli", "--version"])
    assert res.returncode == 0 and res.stdout.strip() == f"fbsfast {fbsfast.__version__}"


@pytest.mark.parametrize(
    "args,code,msg",
    [
        (["demo", "--size", "XXL"], 2, "invalid choice"),
        (["demo", "--noise", "-1"], 2, "--noise must be >= 0"),
        ([], 2, "required"),
        (["frobnicate"], 2, "invalid choice"),
    ],
)
def test_bad_command_lines(args, code, msg):
    res = run([sys.executable, "-m", "fbsfast.app.cli", *args])
    assert res.returncode == code
    assert msg in res.stderr
