"""``fbsfast.app.view3d``: one self-contained HTML file with the model's traces,
and a headless browser renders it without a JavaScript error."""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

pytest.importorskip("plotly")

from fbsfast.app import view3d
from fbsfast.datasets import geometry
from fbsfast.vpt import Channels, VirtualPoint


def traces_of(html: str) -> list[dict]:
    """The figure's traces, parsed from the JSON plotly embeds in the page."""
    m = re.search(r'Plotly\.newPlot\(\s*"[^"]+",\s*(\[.*?\]),\s*\{', html, re.S)
    assert m, "no Plotly.newPlot call in the page"
    return json.loads(m.group(1))


def test_roadnoise_view_holds_channels_impacts_connections_and_ranking(tmp_path):
    g = geometry("S")
    ranking = [("FRLI1", 3.0, 0.5), ("GUIL", 2.0, 1 / 3), ("SARL", 1.0, 1 / 6)]
    path = tmp_path / "model.html"
    view3d.roadnoise_view(g, path, outputs=["B/mic:reri:S", "A/FRLI1:+X"], inputs=["A/ti_l:INP:+Z"], ranking=ranking)
    html = path.read_text()
    # plotly.js embedded (no <script src=...> to fetch): the page works offline
    assert not re.search(r"<script[^>]*\bsrc=", html) and len(html) > 1_000_000
    tr = {t["name"]: t for t in traces_of(html)}
    assert {"channels", "impacts", "connections by path contribution", "nodes A", "nodes B"} <= set(tr)
    assert tr["channels"]["text"] == ["B/mic:reri:S", "A/FRLI1:+X"]
    assert np.allclose([tr["impacts"][k][0] for k in "xyz"], g.position("A/ti_l:INP:+Z"))
    conn = tr["connections by path contribution"]
    assert len(conn["x"]) == len(g.connections) == 4
    names = [c[0] for c in g.connections]
    shares = dict((n, s) for n, _, s in ranking)
    assert np.allclose(conn["marker"]["color"], [shares.get(n, 0.0) for n in names])
    assert any("FRLI1: rank 1" in t for t in conn["text"])
    a, b = g.positions[g.connections[0][1]], g.positions[g.connections[0][2]]
    assert np.allclose([conn[k][0] for k in "xyz"], (a + b) / 2)


def test_model_view_takes_channels_and_virtual_points():
    ch = Channels(("S1:+X", "S2:+Z"), np.array([[0, 0, 0], [1, 0, 0.0]]), np.array([[1, 0, 0], [0, 0, 1.0]]),
                  ("VP1", "VP1"))
    fig = view3d.model_view(channels=ch, virtual_points=[VirtualPoint("VP1", [0.5, 0, 0])])
    tr = {t.name: t for t in fig.data}
    assert list(tr["channels"].text) == ["S1:+X", "S2:+Z"] and "channels directions" in tr
    assert list(tr["virtual points"].x) == [0.5]
    with pytest.raises(ValueError, match="not finite"):
        view3d.model_view(impacts={"F1:+Z": [0, np.nan, 0]})


@pytest.mark.skipif(shutil.which("chromium") is None, reason="no chromium on this machine: the headless rendering of the 3-D view needs it (apt-get install chromium; .ci/run installs it, scripts/test.sh does not)")
def test_the_page_renders_in_a_headless_browser_without_errors(tmp_path):
    from PIL import Image

    path = view3d.roadnoise_view(geometry("S"), tmp_path / "model.html", outputs=["B/mic:reri:S"],
                                 inputs=["A/ti_l:INP:+Z"], ranking=[("FRLI1", 1.0, 1.0)])
    assert path is not None
    shot = tmp_path / "shot.png"
    r = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
                        f"--screenshot={shot}", "--window-size=1000,700", "--virtual-time-budget=5000",
                        "--enable-logging=stderr", "--v=0", (tmp_path / "model.html").as_uri()],
                       capture_output=True, text=True, timeout=120)
    assert shot.exists(), r.stderr[-2000:]
    err = r.stderr
    assert "Uncaught" not in err and "console error" not in err.lower(), err[-3000:]
    img = np.asarray(Image.open(shot).convert("L"), dtype=float)
    assert img.shape == (700, 1000) and img.std() > 5.0                     # not blank
