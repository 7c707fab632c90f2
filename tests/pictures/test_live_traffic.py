"""The live view's traffic view (/live/watch, WatchTraces' feed) in headless
Chromium while a planner load runs: events arrive, plots are drawn, and ids
outside the prefix never show."""

import json
import os
import re
import sys
import threading
import time
import urllib.error
import urllib.request

import grpc
import pytest
from google.protobuf import json_format

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "support"))
from graspd_process import running_graspd  # noqa: E402

ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
DATA = os.path.join(ROOT, "tests", "data")
SCREENSHOTS = os.path.join(ROOT, "docs", "screenshots")
pb = pytest.importorskip("graspclient._proto").pb
pb_grpc = pytest.importorskip("graspclient._proto").pb_grpc


def request(name, grasp_id, **options):
    with open(os.path.join(DATA, name)) as f:
        r = json_format.Parse(f.read(), pb.SolveRequest())
    r.grasp.id = grasp_id
    for key, value in options.items():
        setattr(r.options, key, value)
    return r


# One round of the planner: Newton warm-started along a trajectory, a cold
# solve, the paper's literal flow (ends outside a cone: unsafe), and ids of
# another arm that a prefix "arm-" must never show.
ROUND = [
    request("paper_gravity_margin20.json", "arm-warm"),
    request("paper_gravity_margin20.json", "leg-warm"),
    request("paper_gravity_margin0.json", "arm-flow", method=pb.GRADIENT_FLOW),
    request("paper_wrench_margin20.json", "leg-cold", cold_start=True),
    request("paper_wrench_margin20.json", "arm-cold", cold_start=True),
]


class Planner(threading.Thread):
    """Solve calls in a loop until stopped; counts the answers per id."""

    def __init__(self, address):
        super().__init__(daemon=True)
        self.address, self.stop, self.answers, self.errors = address, threading.Event(), {}, []

    def run(self):
        with grpc.insecure_channel(self.address) as channel:
            stub = pb_grpc.GraspForceOptimizerStub(channel)
            while not self.stop.is_set():
                for r in ROUND:
                    try:
                        stub.Solve(r, timeout=30)
                    except grpc.RpcError as e:
                        self.errors.append(f"{r.grasp.id}: {e.code()} {e.details()}")
                    self.answers[r.grasp.id] = self.answers.get(r.grasp.id, 0) + 1
                    time.sleep(0.02)


@pytest.fixture(scope="module")
def traffic():
    with running_graspd("--live-view", "--workers=2") as server:
        planner = Planner(server.address)
        planner.start()
        try:
            yield server, planner
        finally:
            planner.stop.set()
            planner.join(timeout=60)
        assert not planner.errors, planner.errors[:5]


def data_attrs(dom, tag_class):
    """The data- attributes of each element with this class."""
    out = []
    for m in re.finditer(r'<div class="' + tag_class + r'( [^"]*)?"([^>]*)>', dom):
        out.append(dict(re.findall(r'data-([a-z-]+)="([^"]*)"', m.group(2))))
    return out


def test_traffic_view_shows_only_the_prefix_as_it_happens(traffic, devtools_page):
    server, planner = traffic
    url = f"http://127.0.0.1:{server.metrics_port}/live?watch=arm-&until=6"
    before = dict(planner.answers)
    page = devtools_page(url)
    assert page.wait_for('document.body.dataset.trafficDone === "true"'), page.evaluate(
        "JSON.stringify(document.body.dataset)")
    dom = page.evaluate("document.documentElement.outerHTML")
    body = dict(re.findall(r'data-([a-z-]+)="([^"]*)"', re.search(r"<body([^>]*)>", dom).group(1)))
    # Nothing outside the prefix ever reached the page, while the planner
    # solved leg- ids all along.
    assert body["traffic-ids"] and all(i.startswith("arm-") for i in body["traffic-ids"].split(",")), body
    assert planner.answers.get("leg-warm", 0) > before.get("leg-warm", 0)
    assert int(body["traffic-results"]) == 6
    assert int(body["traffic-events"]) > 6
    calls = data_attrs(dom, "call")
    assert len(calls) == 6, calls
    # Two plots per call (normal forces, margins), drawn.
    assert body["traffic-plots"] == "12", body
    for c in calls:
        assert c["grasp-id"].startswith("arm-"), c
        assert int(c["iterations"]) > 0 or c["warm-started"] == "true", c
    by_id = {c["grasp-id"]: c for c in calls}
    # Six calls in a row cover each of the three arm ids of a round.
    assert set(by_id) == {"arm-warm", "arm-flow", "arm-cold"}, by_id
    assert by_id["arm-flow"]["status"] == "CONE_VIOLATED" and by_id["arm-flow"]["safe"] == "false"
    assert "UNSAFE: CONE_VIOLATED" in dom
    assert by_id["arm-warm"]["warm-started"] == "true" and by_id["arm-warm"]["safe"] == "true"
    assert by_id["arm-cold"]["warm-started"] == "false" and by_id["arm-cold"]["status"] == "OPTIMAL"
    # The flow's 65 initial iterations and 300 steps, every one of them.
    assert by_id["arm-flow"]["iterations"] == "365", by_id["arm-flow"]
    if os.environ.get("GRASPD_UPDATE_SCREENSHOTS"):
        os.makedirs(SCREENSHOTS, exist_ok=True)
        page.evaluate("document.getElementById('traffic').scrollIntoView()")
        page.screenshot(f"{SCREENSHOTS}/live-traffic.png")


def sse_lines(url, headers=None, until_results=1, prefix=""):
    """Reads /live/watch until this many results; returns the TraceEvents."""
    events = []
    req = urllib.request.Request(url, headers=headers or {})
    with urllib.request.urlopen(req, timeout=60) as r:
        assert r.headers["Content-Type"] == "text/event-stream"
        results = 0
        for raw in r:
            line = raw.decode().rstrip("\n")
            if line.startswith("data: "):
                e = json.loads(line[6:])
                events.append(e)
                results += "result" in e["event"]
                if results >= until_results:
                    return events
    return events


def test_live_watch_streams_trace_events_for_the_prefix(traffic):
    server, _ = traffic
    events = sse_lines(f"http://127.0.0.1:{server.metrics_port}/live/watch?prefix=arm-c",
                       until_results=2)
    assert events and {e["graspId"] for e in events} == {"arm-cold"}, events[:3]
    assert all(e["rpc"] == "Solve" for e in events)
    assert events[-1]["event"]["result"]["status"] == "OPTIMAL"


def test_live_watch_is_authenticated_and_bounded(tmp_path):
    token = tmp_path / "token"
    token.write_text("l1ve-token\n")
    with running_graspd("--live-view", f"--auth-token-file={token}", "--max-watchers=1") as server:
        base = f"http://127.0.0.1:{server.metrics_port}/live/watch"
        for headers in ({}, {"Authorization": "Bearer wrong"}):
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(urllib.request.Request(base, headers=headers), timeout=10)
            assert e.value.code == 401
        # Another site's page may not watch (the same check as /live/solve).
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(urllib.request.Request(
                base, headers={"Authorization": "Bearer l1ve-token",
                               "Origin": "https://elsewhere.example"}), timeout=10)
        assert e.value.code == 403
        good = {"Authorization": "Bearer l1ve-token"}
        first = urllib.request.urlopen(urllib.request.Request(base, headers=good), timeout=10)
        try:
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(urllib.request.Request(base, headers=good), timeout=10)
            assert e.value.code == 429
            assert "--max-watchers" in e.value.read().decode()
        finally:
            first.close()
