#!/usr/bin/env python3
"""Warm Solve against Health/Check throughput, the issue's way.

graspd pinned to CPU 0 with one worker (`taskset -c 0 graspd --workers=1`),
h2load pinned to CPU 1 (`taskset -c 1 h2load ...`) posting a pre-framed gRPC
body (5-byte header + serialized message): the paper's wrench case
(tests/data/paper_wrench_margin20.json, one grasp id, so warm-started after
the first call), then a Health/Check, in one run; the ratio of req/s, median
of --repeats rounds, with graspd's CPU and context switches per call.
Every call's gRPC status is checked on graspd's /metrics (h2load sees HTTP
200 for a refused call too).

Several graspd binaries (--graspd A --graspd B) are measured in turn within
each round, so that they share the machine's noise.

    /usr/bin/python3 tests/load/solve_check_ratio.py --build build [--graspd BIN ...]
"""

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
sys.path.insert(0, HERE)
from load_test import REQUEST, Graspd, cpu_seconds, framed_body, grpc_codes  # noqa: E402

CHECK = "/grpc.health.v1.Health/Check"
SOLVE = "/grasp.v1.GraspForceOptimizer/Solve"


def h2load(port, path, body, seconds, clients, streams=1, cpus="1"):
    """Closed loop: `clients` connections, `streams` calls in flight on each."""
    cmd = ["taskset", "-c", cpus, "h2load", "-c", str(clients), "-m", str(streams),
           "-D", f"{seconds:g}",
           "--warm-up-time", "1", "-H", "content-type: application/grpc", "-H", "te: trailers",
           "-d", body, f"http://127.0.0.1:{port}{path}"]
    out = subprocess.run(cmd, capture_output=True, text=True)
    m = re.search(r"finished in [\d.]+\w+, ([\d.]+) req/s", out.stdout)
    if not m:
        sys.exit("h2load reported no req/s:\n" + out.stdout[-2000:] + out.stderr[-2000:])
    return float(m.group(1)), " ".join(cmd)


def context_switches(pid):
    """graspd's context switches so far, summed over its live threads (a
    thread gRPC starts under the load counts from its start; the sync
    server's threads up to its pollers bound never exit meanwhile)."""
    total = 0
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/status") as f:
                total += sum(int(line.split()[1]) for line in f
                             if line.startswith(("voluntary_ctxt", "nonvoluntary_ctxt")))
        except FileNotFoundError:
            pass  # the thread ended
    return total


def loadavg():
    with open("/proc/loadavg") as f:
        return float(f.read().split()[0])


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--build", default=os.path.join(ROOT, "build"))
    parser.add_argument("--graspd", action="append", help="graspd binaries (default: the build's)")
    parser.add_argument("--seconds", type=float, default=5)
    parser.add_argument("--repeats", type=int, default=3)
    # At most --max-inflight (4 per worker: 4 here) calls in flight, so that
    # no Solve is refused for capacity.
    parser.add_argument("--clients", type=int, default=4)
    # More in flight (e.g. --clients 8 --streams 4 --max-inflight 64): each
    # connection's calls at once, and graspd's --max-inflight to admit them.
    parser.add_argument("--streams", type=int, default=1)
    parser.add_argument("--max-inflight", type=int, default=0)
    args = parser.parse_args()
    admitted = args.max_inflight or 4  # graspd's default: 4 per worker
    if args.clients * args.streams > admitted:
        sys.exit("solve_check_ratio: --max-inflight must admit --clients x --streams calls "
                 "(a refused Solve is a fast answer, not a solve)")
    if shutil.which("h2load") is None:
        sys.exit("solve_check_ratio: h2load is missing; install nghttp2-client "
                 "(deploy/install-deps.sh installs it)")
    binaries = args.graspd or [os.path.join(args.build, "server", "graspd")]
    tmp = tempfile.mkdtemp(prefix="ratio-")
    solve_body = framed_body(args.build, REQUEST, os.path.join(tmp, "solve.bin"))
    check_body = framed_body(args.build, None, os.path.join(tmp, "check.bin"))
    rows = {b: [] for b in binaries}
    command = ""
    for round_ in range(args.repeats):
        for binary in binaries:
            server = Graspd(binary, "--workers=1", f"--max-inflight={args.max_inflight}",
                            cpus="0")
            try:
                port = server.grpc_port
                r = {}
                for name, path, body in [("check", CHECK, check_body), ("solve", SOLVE, solve_body)]:
                    before_switches = context_switches(server.proc.pid)
                    before_cpu = cpu_seconds(server.proc.pid)
                    before = grpc_codes(server)
                    r[name], command = h2load(port, path, body, args.seconds, args.clients,
                                              args.streams)
                    r[name + "_cpu"] = cpu_seconds(server.proc.pid) - before_cpu
                    r[name + "_cs"] = ((context_switches(server.proc.pid) - before_switches)
                                       / (r[name] * (args.seconds + 1)))
                    after = grpc_codes(server)
                    # CANCELLED: h2load ends with calls in flight.
                    bad = {k: v - before.get(k, 0) for k, v in after.items()
                           if k[1] not in ("OK", "CANCELLED") and v - before.get(k, 0) > 0}
                    if name == "solve" and bad:
                        sys.exit(f"solve_check_ratio: calls failed during the Solve run: {bad}")
                    r[name + "_n"] = r[name] * args.seconds
                r["load"] = loadavg()
            finally:
                server.stop()
            rows[binary].append(r)
            # graspd's CPU per call (h2load's 1 s warm-up included: an estimate)
            r["check_us"] = 1e6 * r["check_cpu"] / (r["check"] * (args.seconds + 1))
            r["solve_us"] = 1e6 * r["solve_cpu"] / (r["solve"] * (args.seconds + 1))
            print(f"round {round_ + 1} {binary}: check {r['check']:.0f} req/s, solve "
                  f"{r['solve']:.0f} req/s, ratio {r['solve'] / r['check']:.2f}, graspd CPU per call "
                  f"check {r['check_us']:.0f} us, solve {r['solve_us']:.0f} us, load {r['load']:.1f}"
                  f", context switches per call check {r['check_cs']:.2f}, solve "
                  f"{r['solve_cs']:.2f}",
                  file=sys.stderr)
    shutil.rmtree(tmp, ignore_errors=True)
    print(f"h2load command (Solve): `{command}`")
    print()
    print("| graspd | Check req/s | Solve req/s | Solve / Check (each round) | median ratio | "
          "graspd CPU per Check / Solve (median) | load average | "
          "graspd context switches per Check / Solve (median) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for binary, rs in rows.items():
        ratios = [r["solve"] / r["check"] for r in rs]
        checks = ", ".join(f"{r['check']:.0f}" for r in rs)
        solves = ", ".join(f"{r['solve']:.0f}" for r in rs)
        each = ", ".join(f"{x:.2f}" for x in ratios)
        loads = ", ".join(f"{r['load']:.1f}" for r in rs)
        cpu = (f"{statistics.median(r['check_us'] for r in rs):.0f} µs / "
               f"{statistics.median(r['solve_us'] for r in rs):.0f} µs")
        loads += (f" | {statistics.median(r['check_cs'] for r in rs):.2f} / "
                  f"{statistics.median(r['solve_cs'] for r in rs):.2f}")
        print(f"| {binary} | {checks} | {solves} | {each} | **{statistics.median(ratios):.2f}** | "
              f"{cpu} | {loads} |")


if __name__ == "__main__":
    main()
