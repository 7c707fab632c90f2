"""graspd's live view (--live-view) in headless Chromium: the page streams a
solve from graspd and draws its iterations."""

import json
import os
import signal
import subprocess
import tempfile
import time
import urllib.error
import urllib.request

import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
SCREENSHOTS = os.path.join(ROOT, "docs", "screenshots")


@pytest.fixture(scope="module")
def live_graspd():
    binary = os.environ.get("GRASPD_BINARY")
    if not binary:
        pytest.skip("GRASPD_BINARY is not set")
    with tempfile.TemporaryDirectory() as tmp:
        ready = os.path.join(tmp, "ready.json")
        proc = subprocess.Popen([binary, "--listen=127.0.0.1:0", "--metrics-listen=127.0.0.1:0",
                                 "--live-view", f"--ready-file={ready}"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            deadline = time.time() + 20
            while not os.path.exists(ready):
                assert proc.poll() is None and time.time() < deadline, "graspd did not start"
                time.sleep(0.02)
            with open(ready) as f:
                yield f"http://127.0.0.1:{json.load(f)['metrics_port']}"
        finally:
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=15) == 0


def test_live_view_is_off_by_default(tmp_path):
    binary = os.environ.get("GRASPD_BINARY")
    if not binary:
        pytest.skip("GRASPD_BINARY is not set")
    ready = tmp_path / "ready.json"
    proc = subprocess.Popen([binary, "--listen=127.0.0.1:0", "--metrics-listen=127.0.0.1:0",
                             f"--ready-file={ready}"], stderr=subprocess.DEVNULL)
    try:
        while not ready.exists():
            time.sleep(0.02)
        port = json.loads(ready.read_text())["metrics_port"]
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/live", timeout=5)
        assert e.value.code == 404
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=15)


def test_live_view_streams_and_draws(live_graspd, chromium):
    url = live_graspd + "/live?autorun=1"
    dom = chromium(url, "--virtual-time-budget=20000", "--dump-dom").stdout
    assert 'data-plots-drawn="3"' in dom, dom[-3000:]
    # The default example is the paper's gravity case with the flow:
    # 65 initial iterations and 300 flow steps, ending with contacts outside
    # their cones (the paper's warning): shown as unsafe.
    assert 'data-events="365"' in dom, dom[-3000:]
    assert "done, UNSAFE: CONE_VIOLATED" in dom, dom[-3000:]
    assert 'data-safe="false"' in dom
    if os.environ.get("GRASPD_UPDATE_SCREENSHOTS"):
        os.makedirs(SCREENSHOTS, exist_ok=True)
        chromium(url, "--virtual-time-budget=20000", "--window-size=1200,1400",
                 f"--screenshot={SCREENSHOTS}/live-view.png")


def test_live_view_reports_bad_requests(live_graspd):
    req = urllib.request.Request(live_graspd + "/live/solve", data=b"{not json", method="POST")
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(req, timeout=10)
    assert e.value.code == 400
    body = json.dumps({"grasp": {"contacts": [{"friction": -1}]}}).encode()
    with urllib.request.urlopen(urllib.request.Request(live_graspd + "/live/solve", data=body,
                                                       method="POST"), timeout=10) as r:
        text = r.read().decode()
    assert "event: error" in text and "INVALID_ARGUMENT" in text, text
