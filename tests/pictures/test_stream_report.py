"""graspctl stream --html / --svg, checked in a real browser."""

import json
import os
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
DATA = os.path.join(ROOT, "tests", "data")
SCREENSHOTS = os.path.join(ROOT, "docs", "screenshots")


@pytest.fixture(scope="module")
def reports(graspctl, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("reports")
    with open(os.path.join(DATA, "paper_gravity_margin0.json")) as f:
        request = json.load(f)
    request["options"]["method"] = "GRADIENT_FLOW"  # the paper's Fig. 2
    request["options"]["marginFloor"] = 0.0
    path = tmp / "request.json"
    path.write_text(json.dumps(request))
    html, svg = tmp / "report.html", tmp / "report.svg"
    subprocess.run([graspctl, "stream", "--local", "--request", str(path),
                    "--html", str(html), "--svg", str(svg)],
                   check=True, capture_output=True)
    return html, svg


def test_html_is_self_contained(reports):
    html = reports[0].read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']https?:""", html), "network reference"
    assert "uPlot" in html


def test_html_plots_draw_in_chromium(reports, chromium):
    html = reports[0]
    dom = chromium(f"file://{html}", "--virtual-time-budget=10000", "--dump-dom").stdout
    assert 'data-plots-drawn="3"' in dom, dom[-2000:]
    assert dom.count("<canvas") >= 3
    # A legend entry per finger and the reference lines.
    for label in ["contact 0", "contact 1", "contact 2", "contact 3", "rho = 0", "margin floor"]:
        assert label in dom, label
    # The final forces table: 4 fingers.
    assert dom.count("<tr><td>") >= 8
    if os.environ.get("GRASPD_UPDATE_SCREENSHOTS"):
        os.makedirs(SCREENSHOTS, exist_ok=True)
        chromium(f"file://{html}", "--virtual-time-budget=10000", "--window-size=1200,1500",
                 f"--screenshot={SCREENSHOTS}/stream-report.png")


def test_svg_is_valid_and_has_three_plots(reports):
    if shutil.which("gnuplot") is None:
        pytest.skip("gnuplot is not installed")
    tree = ET.parse(reports[1])
    text = ET.tostring(tree.getroot(), encoding="unicode")
    for title in ["Safe initial values", "normal forces", "safety margins", "rho = 0"]:
        assert title in text, title
    assert text.count("<ns0:path") + text.count("<path") > 20
