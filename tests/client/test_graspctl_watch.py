"""graspctl watch against a real graspd: other callers' traffic as lines or
JSONL, the prefix, TLS and the token, interrupted by SIGINT, ended by a
drain."""

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
import urllib.request

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "support"))
from graspd_process import binary, running_graspd, self_signed_cert  # noqa: E402

DATA = os.path.join(HERE, "..", "data")


@pytest.fixture(scope="module")
def graspctl():
    return binary("GRASPCTL_BINARY")


def watchers(server):
    with urllib.request.urlopen(f"http://127.0.0.1:{server.metrics_port}/metrics", timeout=10) as r:
        for line in r.read().decode().splitlines():
            if line.startswith("graspd_trace_watchers "):
                return float(line.split()[1])
    return -1


class Watch:
    """graspctl watch running, its stdout read on a thread."""

    def __init__(self, graspctl, server, *flags):
        self.proc = subprocess.Popen([graspctl, "watch", "--server", server.address, *flags],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()
        deadline = time.time() + 60
        while watchers(server) < 1:
            assert self.proc.poll() is None, self.proc.stderr.read()
            assert time.time() < deadline, "the watch never subscribed"
            time.sleep(0.02)

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))
        self.lines.put(None)

    def until(self, done):
        """Lines up to and including the first for which done(line) holds."""
        out = []
        while True:
            line = self.lines.get(timeout=120)
            assert line is not None, "watch ended early: " + "\n".join(out[-5:])
            out.append(line)
            if done(line):
                return out


def solve(graspctl, server, grasp_id, *flags):
    with open(os.path.join(DATA, "paper_gravity_margin20.json")) as f:
        request = json.load(f)
    request["grasp"]["id"] = grasp_id
    out = subprocess.run([graspctl, "solve", "--server", server.address, "--request", "-",
                          "--json", *flags], input=json.dumps(request), capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_watch_jsonl_shows_the_prefix_until_interrupted(graspctl):
    with running_graspd() as server:
        watch = Watch(graspctl, server, "--prefix", "w-", "--jsonl")
        answers = {i: solve(graspctl, server, i) for i in ("w-1", "x-1", "w-2")}
        events = [json.loads(line) for line in watch.until(
            lambda line: '"graspId":"w-2"' in line and '"result"' in line)]
        assert {e["graspId"] for e in events} == {"w-1", "w-2"}
        results = [e for e in events if "result" in e["event"]]
        assert [r["graspId"] for r in results] == ["w-1", "w-2"]
        for r in results:
            assert r["rpc"] == "Solve"
            assert r["event"]["result"]["cost"] == answers[r["graspId"]]["cost"]
        phases = {e["event"]["iteration"]["phase"] for e in events if "iteration" in e["event"]}
        assert phases == {"INITIAL", "OPTIMIZE"}
        watch.proc.send_signal(signal.SIGINT)
        assert watch.proc.wait(timeout=30) == 0, watch.proc.stderr.read()


def test_watch_lines_then_drain_ends_it(graspctl):
    with running_graspd() as server:
        watch = Watch(graspctl, server)
        solve(graspctl, server, "line-1", "--cold-start")
        lines = watch.until(lambda line: " result " in line)
        assert lines[0].startswith("line-1 Solve #1 initial  1  f3=["), lines[0]
        assert lines[-1].startswith("line-1 Solve #1 result OPTIMAL iterations "), lines[-1]
        assert lines[-1].endswith(" cold")
        server.proc.send_signal(signal.SIGTERM)
        assert server.proc.wait(timeout=30) == 0
        server.stopped_by_test = True
        assert watch.proc.wait(timeout=30) == 4
        err = watch.proc.stderr.read()
        assert "is shutting down (UNAVAILABLE: graspd is draining" in err, err
        assert "cannot reach" not in err, err


def test_watch_honours_tls_and_the_token(graspctl, tmp_path):
    key, cert = self_signed_cert(tmp_path)
    token = tmp_path / "token"
    token.write_text("w4tch\n")
    with running_graspd(f"--tls-cert={cert}", f"--tls-key={key}",
                        f"--auth-token-file={token}") as server:
        secure = ["--tls-ca", str(cert)]
        refused = subprocess.run([graspctl, "watch", "--server", server.address, *secure],
                                 capture_output=True, text=True, timeout=60)
        assert refused.returncode == 4 and "UNAUTHENTICATED" in refused.stderr, refused.stderr
        watch = Watch(graspctl, server, *secure, "--token-file", str(token), "--jsonl")
        solve(graspctl, server, "tls-1", *secure, "--token-file", str(token))
        last = json.loads(watch.until(lambda line: '"result"' in line)[-1])
        assert last["graspId"] == "tls-1" and last["event"]["result"]["status"] == "OPTIMAL"
        watch.proc.send_signal(signal.SIGINT)
        assert watch.proc.wait(timeout=30) == 0
