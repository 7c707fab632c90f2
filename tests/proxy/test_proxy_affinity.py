"""HAProxy (deploy/haproxy/haproxy.cfg) in front of three real graspd replicas.

Planners' trajectories go through the proxy: many grasp ids, several calls per
id, each with a wrench that turns a little from call to call, every call with
the header x-grasp-id = grasp.id. The proxy names the replica that answered
(x-graspd-replica), and each replica's /metrics counts what it did, so the
test sees where every call went from both sides.

Then one replica is killed with SIGKILL (a crash, not a drain): only the ids
it held move, each pays exactly one cold start on its new replica, every
answer equals a cold solve, and the proxy's gRPC health check takes the dead
replica out (HAProxy's runtime API).
"""

import collections
import contextlib
import csv
import io
import os
import re
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request

import grpc
import pytest
from google.protobuf import json_format

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
sys.path.insert(0, os.path.join(ROOT, "tests", "support"))
from graspd_process import running_graspd  # noqa: E402

from graspclient._proto import pb, pb_grpc  # noqa: E402
from planner import CASE, request, same_as_cold, solve_via_proxy  # noqa: E402

CONFIG = os.path.join(ROOT, "deploy", "haproxy", "haproxy.cfg")
IDS = [f"planner-{i:03d}" for i in range(60)]
STEPS_BEFORE = 3  # step 0 cold, then warm
STEPS_AFTER = 3   # the first right after the kill


def haproxy_binary():
    path = os.environ.get("HAPROXY_BINARY") or shutil.which("haproxy") or "/usr/sbin/haproxy"
    if not os.path.exists(path):
        pytest.skip("haproxy is not installed (deploy/install-deps.sh installs it)")
    return path


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class HAProxy:
    """haproxy -db (foreground) with deploy/haproxy/haproxy.cfg, on free ports."""

    def __init__(self, replicas, tmp):
        self.address = f"127.0.0.1:{free_port()}"
        self.stats_address = f"127.0.0.1:{free_port()}"
        self.socket = os.path.join(tmp, "haproxy.sock")
        self.log_path = os.path.join(tmp, "haproxy.log")
        env = dict(os.environ, HAPROXY_LISTEN=self.address,
                   HAPROXY_STATS_LISTEN=self.stats_address, HAPROXY_STATS_SOCKET=self.socket)
        for n, address in enumerate(replicas, 1):
            env[f"GRASPD_REPLICA_{n}"] = address
        self.log = open(self.log_path, "w")
        self.proc = subprocess.Popen([haproxy_binary(), "-db", "-f", CONFIG], env=env,
                                     stdout=self.log, stderr=subprocess.STDOUT)

    def runtime(self, command):
        """One command on HAProxy's runtime API (the stats socket)."""
        with socket.socket(socket.AF_UNIX) as s:
            s.settimeout(10)
            s.connect(self.socket)
            s.sendall(command.encode() + b"\n")
            chunks = []
            while True:
                chunk = s.recv(65536)
                if not chunk:
                    return b"".join(chunks).decode()
                chunks.append(chunk)

    def server_status(self):
        """{server name: status} of backend graspd from `show stat` (UP, DOWN, ...)."""
        text = self.runtime("show stat").lstrip("# ")
        rows = csv.DictReader(io.StringIO(text))
        return {r["svname"]: r["status"] for r in rows
                if r["pxname"] == "graspd" and r["svname"] not in ("FRONTEND", "BACKEND")}

    def backend_counters(self):
        """Backend graspd's retries, redispatches and 5xx answers (`show stat`)."""
        text = self.runtime("show stat").lstrip("# ")
        (row,) = [r for r in csv.DictReader(io.StringIO(text))
                  if r["pxname"] == "graspd" and r["svname"] == "BACKEND"]
        return {k: int(row[k] or 0) for k in ("wretr", "wredis", "hrsp_5xx")}

    def check_status(self):
        """{server name: (status, check_status)}, e.g. ("UP", "L7OK")."""
        text = self.runtime("show stat").lstrip("# ")
        return {r["svname"]: (r["status"], r["check_status"])
                for r in csv.DictReader(io.StringIO(text))
                if r["pxname"] == "graspd" and r["svname"] not in ("FRONTEND", "BACKEND")}

    def servers_state(self):
        """{server name: srv_op_state} from `show servers state graspd` (0 stopped, 2 running)."""
        lines = self.runtime("show servers state graspd").splitlines()
        header = lines[1].lstrip("# ").split()
        rows = [dict(zip(header, line.split())) for line in lines[2:] if line.strip()]
        return {r["srv_name"]: int(r["srv_op_state"]) for r in rows}

    def wait_for(self, predicate, what, timeout=60, of=None):
        """Polls `of` (server_status by default) until predicate holds."""
        of = of or self.server_status
        deadline = time.monotonic() + timeout
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"haproxy exited with {self.proc.returncode}:\n"
                                   + open(self.log_path).read())
            try:
                status = of()
                if predicate(status):
                    return status
            except (OSError, IndexError, KeyError):
                status = None  # not listening yet
            if time.monotonic() > deadline:
                raise AssertionError(f"{what}: not within {timeout} s; last status {status}")
            time.sleep(0.1)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


def scrape(server):
    """(Solve calls answered OK, warm-start hits, misses, rejected) from /metrics."""
    with urllib.request.urlopen(f"http://127.0.0.1:{server.metrics_port}/metrics",
                                timeout=10) as r:
        text = r.read().decode()

    def value(pattern):
        total = 0.0
        for line in text.splitlines():
            if re.match(pattern, line):
                total += float(line.rsplit(" ", 1)[1])
        return int(total)

    return {"solves": value(r'^graspd_requests_total\{(?=.*rpc="Solve")(?=.*code="OK").*\} '),
            "hit": value(r'^graspd_warm_starts_total\{.*result="hit".*\} '),
            "miss": value(r'^graspd_warm_starts_total\{.*result="miss".*\} '),
            "rejected": value(r'^graspd_warm_starts_total\{.*result="rejected".*\} ')}


@pytest.fixture(scope="module")
def stack():
    with contextlib.ExitStack() as stack:
        # A long drain, so that a draining replica can be watched (last test).
        # No solve budget, and no stall timeout within the test: the drain
        # test holds a long call in flight, unread, on purpose.
        replicas = [stack.enter_context(running_graspd("--drain-timeout=60",
                                                       "--max-solve-seconds=0",
                                                       "--stall-timeout=600"))
                    for _ in range(3)]
        reference = stack.enter_context(running_graspd("--cache-capacity=0"))
        tmp = stack.enter_context(tempfile.TemporaryDirectory())
        proxy = HAProxy([r.address for r in replicas], tmp)
        stack.callback(proxy.stop)
        names = {f"graspd-{n}": r for n, r in enumerate(replicas, 1)}
        # UP by their health checks, not only by the initial state (check
        # status INI until the first check has run).
        proxy.wait_for(lambda s: s == {n: ("UP", "L7OK") for n in names},
                       "all three replicas UP by their health checks", of=proxy.check_status)
        yield proxy, names, reference


class Planner:
    """Calls through the proxy; records where each answer came from."""

    def __init__(self, proxy, reference):
        self.channel = grpc.insecure_channel(proxy.address)
        self.stub = pb_grpc.GraspForceOptimizerStub(self.channel)
        self.ref_channel = grpc.insecure_channel(reference.address)
        self.ref = pb_grpc.GraspForceOptimizerStub(self.ref_channel)
        self.calls = []  # (step, id, replica, warm_started)
        self.latencies = []

    def step(self, step):
        out = {}
        for i, grasp_id in enumerate(IDS):
            started = time.perf_counter()
            replica, response = solve_via_proxy(self.stub, grasp_id, step, i)
            self.latencies.append(time.perf_counter() - started)
            self.calls.append((step, grasp_id, replica, response.warm_started))
            out[grasp_id] = (replica, response)
        return out

    def check_against_cold_solves(self, step, answers):
        """Every answer equals a cold_start solve of the same request."""
        for i, grasp_id in enumerate(IDS):
            cold = self.ref.Solve(request(grasp_id, step, i, cold=True), timeout=60)
            _, ours = answers[grasp_id]
            same_as_cold(ours, cold, f"{grasp_id} at step {step}")

    def counts(self, replica, since_step=0):
        mine = [c for c in self.calls if c[2] == replica and c[0] >= since_step]
        return len(mine), sum(1 for c in mine if c[3])

    def close(self):
        self.channel.close()
        self.ref_channel.close()


def test_each_id_stays_on_one_replica_and_a_crash_moves_only_its_ids(stack):
    proxy, names, reference = stack
    planner = Planner(proxy, reference)
    try:
        run(planner, proxy, names)
    finally:
        planner.close()


def run(planner, proxy, names):
    before = {n: scrape(r) for n, r in names.items()}
    home = {}
    for step in range(STEPS_BEFORE):
        answers = planner.step(step)
        for grasp_id, (replica, response) in answers.items():
            # One replica per id; warm from the id's second call on.
            assert home.setdefault(grasp_id, replica) == replica, (grasp_id, step)
            assert response.warm_started == (step > 0), (grasp_id, step, replica)
        planner.check_against_cold_solves(step, answers)
    held = {n: sorted(i for i in IDS if home[i] == n) for n in names}
    assert all(len(ids) >= 5 for ids in held.values()), {n: len(v) for n, v in held.items()}

    # Each replica's own counts agree with where the proxy says calls went.
    for n, server in names.items():
        now = scrape(server)
        solves, warm = planner.counts(n)
        assert now["solves"] - before[n]["solves"] == solves == len(held[n]) * STEPS_BEFORE, n
        assert now["hit"] - before[n]["hit"] == warm == len(held[n]) * (STEPS_BEFORE - 1), n
        assert now["miss"] - before[n]["miss"] == len(held[n]), n
        assert now["rejected"] == before[n]["rejected"], n
    assert sum(scrape(s)["solves"] - before[n]["solves"] for n, s in names.items()) == \
        len(IDS) * STEPS_BEFORE

    # A crash: SIGKILL, and the next step starts at once.
    lost = "graspd-2"
    victim = names[lost]
    victim.stopped_by_test = True
    victim.proc.send_signal(signal.SIGKILL)
    victim.proc.wait(timeout=10)
    moved = set(held[lost])
    survivors = {n: s for n, s in names.items() if n != lost}
    after = {n: scrape(s) for n, s in survivors.items()}

    new_home = {}
    cold_calls = collections.Counter()
    for k in range(STEPS_AFTER):
        step = STEPS_BEFORE + k
        if k == 1:
            # The health check has taken the dead replica out.
            status = proxy.wait_for(lambda s: s[lost].startswith("DOWN"),
                                    f"{lost} marked DOWN by the health check")
            assert all(status[n] == "UP" for n in survivors), status
            state = proxy.servers_state()
            assert state[lost] == 0 and all(state[n] == 2 for n in survivors), state
        answers = planner.step(step)
        for grasp_id, (replica, response) in answers.items():
            assert replica != lost, (grasp_id, step)
            if grasp_id not in moved:
                assert replica == home[grasp_id], (grasp_id, step)
                assert response.warm_started, (grasp_id, step)
            else:
                assert new_home.setdefault(grasp_id, replica) == replica, (grasp_id, step)
                if not response.warm_started:
                    cold_calls[grasp_id] += 1
        planner.check_against_cold_solves(step, answers)
    # Only the lost replica's ids went cold, exactly once each (at the first
    # call after the crash), then stayed warm on their new replica.
    assert set(cold_calls) == moved and set(cold_calls.values()) == {1}, cold_calls
    first_after = [c for c in planner.calls if c[0] == STEPS_BEFORE]
    assert {c[1] for c in first_after if not c[3]} == moved

    for n, server in survivors.items():
        now = scrape(server)
        solves, warm = planner.counts(n, since_step=STEPS_BEFORE)
        gained = sum(1 for i in moved if new_home[i] == n)
        assert now["solves"] - after[n]["solves"] == solves == \
            (len(held[n]) + gained) * STEPS_AFTER, n
        assert now["hit"] - after[n]["hit"] == warm == solves - gained, n
        assert now["miss"] - after[n]["miss"] == gained, n
        assert now["rejected"] == after[n]["rejected"], n

    counters = proxy.backend_counters()
    assert counters["hrsp_5xx"] == 0, counters  # no call failed at the proxy
    spread = {n: sum(1 for i in moved if new_home[i] == n) for n in survivors}
    latencies = sorted(planner.latencies)
    print(f"\nproxy_affinity: {len(IDS)} ids x {STEPS_BEFORE + STEPS_AFTER} calls through "
          f"HAProxy; ids per replica {[len(v) for v in held.values()]}; every call after an "
          f"id's first warm-started on its replica; SIGKILL {lost}: {len(moved)} ids moved "
          f"({len(moved) / len(IDS):.0%}) to {spread}, one cold start each, no other id "
          f"moved; {lost} DOWN; proxy retries {counters['wretr']}, redispatches "
          f"{counters['wredis']}; Solve round trip through the proxy median "
          f"{statistics.median(latencies) * 1e3:.2f} ms, p99 "
          f"{latencies[int(0.99 * len(latencies))] * 1e3:.2f} ms")


def test_the_health_check_is_the_grpc_health_protocol(stack):
    """A replica that drains answers NOT_SERVING while it still accepts
    connections and finishes its calls: the proxy's check (layer 7, L7OK
    while SERVING) takes it out, which a TCP check would not; the call in
    flight completes."""
    proxy, names, _ = stack
    status = proxy.check_status()
    live = sorted(n for n, s in names.items() if s.proc.poll() is None)
    assert len(live) == 2 and all(status[n] == ("UP", "L7OK") for n in live), status
    name = live[0]
    server = names[name]
    with open(CASE) as f:
        long = json_format.Parse(f.read(), pb.SolveRequest())
    long.grasp.id = "long-flow"
    long.options.method = pb.GRADIENT_FLOW
    long.options.max_iterations = 1000000
    long.options.trace_every = 5
    long.options.cold_start = True
    long.options.margin_floor = 0.0  # kept inside the cones: its ending is an answer
    with grpc.insecure_channel(server.address) as channel:
        stream = pb_grpc.GraspForceOptimizerStub(channel).StreamIterations(long, timeout=300)
        first = next(stream)  # admitted and running
        assert first.HasField("iteration")
        server.stopped_by_test = True
        server.proc.send_signal(signal.SIGTERM)
        # Not reading the stream meanwhile keeps the call in flight (HTTP/2
        # flow control holds graspd's writes), however fast the machine.
        down = proxy.wait_for(lambda s: s[name].startswith("DOWN"),
                              f"{name} (draining) marked DOWN")
        # Taken out while its port still accepts connections and the call runs.
        with socket.create_connection(("127.0.0.1", int(server.address.rsplit(":", 1)[1])),
                                      timeout=5):
            pass
        assert server.proc.poll() is None, "graspd finished draining before the check"
        check = proxy.check_status()[name][1]
        events = [first] + list(stream)
    assert events[-1].HasField("result") and events[-1].result.status in (
        pb.OPTIMAL, pb.ITERATION_LIMIT), events[-1]
    assert server.proc.wait(timeout=60) == 0
    assert check.startswith("L7"), check  # failed at layer 7: NOT_SERVING, not a refusal
    print(f"\ndrain: {name} DOWN by the gRPC health check while draining ({down[name]}, "
          f"{check}); "
          f"its call in flight completed ({len(events)} events)")
