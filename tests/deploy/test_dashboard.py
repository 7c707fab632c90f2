"""The Grafana dashboard's queries, evaluated by a real Prometheus scraping a
real graspd: every query must be valid PromQL over metrics graspd exports,
and return data once graspd has served some requests."""

import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import urllib.parse
import urllib.request

import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
DASHBOARD = os.path.join(ROOT, "deploy", "grafana", "graspd-dashboard.json")
PROMETHEUS_YML = os.path.join(ROOT, "deploy", "prometheus", "prometheus.yml")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def http_json(url: str):
    with urllib.request.urlopen(url, timeout=10) as r:
        return json.load(r)


def test_prometheus_config_is_valid():
    promtool = shutil.which("promtool")
    if promtool is None:
        pytest.skip("promtool not installed")
    subprocess.run([promtool, "check", "config", PROMETHEUS_YML], check=True,
                   capture_output=True)


def test_dashboard_structure():
    with open(DASHBOARD) as f:
        d = json.load(f)
    titles = " ".join(p["title"].lower() for p in d["panels"])
    for needed in ["code", "p99", "iterations", "margin", "hit ratio", "cache", "in flight"]:
        assert needed in titles, needed
    for p in d["panels"]:
        assert p["targets"], p["title"]
        assert p["datasource"]["uid"] == "${datasource}"


@pytest.fixture(scope="module")
def stack():
    graspd = os.environ.get("GRASPD_BINARY")
    graspctl = os.environ.get("GRASPCTL_BINARY")
    prometheus = shutil.which("prometheus")
    if not (graspd and graspctl and prometheus):
        pytest.skip("needs GRASPD_BINARY, GRASPCTL_BINARY and Debian's prometheus")
    procs = []
    with tempfile.TemporaryDirectory() as tmp:
        try:
            grpc_port, metrics_port, prom_port = free_port(), free_port(), free_port()
            procs.append(subprocess.Popen(
                [graspd, f"--listen=127.0.0.1:{grpc_port}",
                 f"--metrics-listen=127.0.0.1:{metrics_port}"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            config = os.path.join(tmp, "prometheus.yml")
            with open(PROMETHEUS_YML) as f:
                text = f.read().replace("127.0.0.1:9464", f"127.0.0.1:{metrics_port}")
            text = text.replace("scrape_interval: 5s", "scrape_interval: 1s")
            with open(config, "w") as f:
                f.write(text)
            procs.append(subprocess.Popen(
                [prometheus, f"--config.file={config}", f"--storage.tsdb.path={tmp}/tsdb",
                 f"--web.listen-address=127.0.0.1:{prom_port}"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            server = f"127.0.0.1:{grpc_port}"
            deadline = time.time() + 30
            while subprocess.run([graspctl, "health", "--server", server],
                                 capture_output=True).returncode != 0:
                assert time.time() < deadline, "graspd did not start"
                time.sleep(0.1)
            requests = os.path.join(ROOT, "tests", "data")
            for i in range(12):  # warm and cold solves, streams, a failure
                name = ["paper_gravity_margin0.json", "paper_wrench_margin20.json"][i % 2]
                cmd = "stream" if i % 3 == 0 else "solve"
                subprocess.run([graspctl, cmd, "--server", server, "--request",
                                os.path.join(requests, name)], capture_output=True)
                time.sleep(0.25)
            api = f"http://127.0.0.1:{prom_port}/api/v1"
            deadline = time.time() + 30
            while True:  # until Prometheus has scraped graspd's solves twice
                try:
                    r = http_json(api + "/query?query=" + urllib.parse.quote(
                        'count_over_time(graspd_requests_total{rpc="Solve",code="OK"}[1m])'))
                    if r["data"]["result"] and float(r["data"]["result"][0]["value"][1]) >= 3:
                        break
                except OSError:
                    pass
                assert time.time() < deadline, "Prometheus did not scrape graspd"
                time.sleep(0.5)
            yield api
        finally:
            for p in procs:
                p.send_signal(signal.SIGTERM)
            for p in procs:
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.kill()


def test_every_dashboard_query_evaluates(stack):
    with open(DASHBOARD) as f:
        d = json.load(f)
    empty = []
    for p in d["panels"]:
        for t in p["targets"]:
            expr = t["expr"].replace("$__rate_interval", "1m")
            r = http_json(stack + "/query?query=" + urllib.parse.quote(expr))
            assert r["status"] == "success", (p["title"], expr, r)
            if not r["data"]["result"]:
                empty.append(p["title"])
    # Every panel shows data once graspd has served requests.
    assert not empty, empty
