"""The README's Python example runs as written (the front door stays true)."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def test_readme_example_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
    assert len(blocks) >= 2, "the README lost its example"
    ns: dict = {}
    exec(compile("\n".join(blocks), str(README), "exec"), ns)
    out = capsys.readouterr().out
    assert "FRLI1" in out and "SolveInfo" in out
    assert abs(ns["fit"].values["stiffness.FRLI1"] / 1e6 - 1) < 0.01
    assert abs(ns["fit"].values["stiffness.GUIL"] / 1e5 - 1) < 0.01
    assert ns["sweep"].data.shape == (3, ns["ds"].freq.size, 1, 1)


def test_identify_example_script(tmp_path):
    import os
    import subprocess
    import sys

    script = README.parent / "examples" / "identify_bushings.py"
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, str(script), "--out", str(tmp_path)], capture_output=True, text=True,
                       timeout=300, env=env, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "stiffness.GUIL" in r.stdout and (tmp_path / "before_after.png").stat().st_size > 10_000
