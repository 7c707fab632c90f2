#!/usr/bin/env python3
"""Load test of graspd on this machine; writes docs/load-test.md.

Starts graspd, finds the saturation throughput of Solve and, as the baseline
on the same server, of grpc.health.v1.Health/Check (the cheapest RPC), with
`graspctl bench`; cross-checks Solve with an outside load generator (h2load
posting a pre-framed gRPC request); measures latency in open loop at 50 % and
90 % of Solve's saturation, the CPU split between server and load generator,
and RSS over a soak with many distinct grasp ids.

    /usr/bin/python3 tests/load/load_test.py --build build [--soak-seconds 600]
"""

import argparse
import datetime
import json
import os
import platform
import re
import resource
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
REQUEST = os.path.join(ROOT, "tests", "data", "paper_wrench_margin20.json")


def rss_kib(pid):
    with open(f"/proc/{pid}/status") as f:
        return int(re.search(r"VmRSS:\s+(\d+)", f.read()).group(1))


def cpu_seconds(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def children_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


class Graspd:
    def __init__(self, binary, *args, cpus=None):
        self.dir = tempfile.mkdtemp(prefix="graspd-load-")
        ready = os.path.join(self.dir, "ready.json")
        pin = ["taskset", "-c", cpus] if cpus else []
        self.proc = subprocess.Popen(
            pin + [binary, "--listen=127.0.0.1:0", "--metrics-listen=127.0.0.1:0",
             f"--ready-file={ready}", "--log-level=warn", *args],
            stdout=subprocess.DEVNULL, stderr=open(os.path.join(self.dir, "log"), "w"))
        deadline = time.time() + 20
        while not os.path.exists(ready):
            if self.proc.poll() is not None or time.time() > deadline:
                raise RuntimeError("graspd did not start")
            time.sleep(0.02)
        with open(ready) as f:
            ports = json.load(f)
        self.address = f"127.0.0.1:{ports['grpc_port']}"
        self.grpc_port = ports["grpc_port"]
        self.metrics_port = ports["metrics_port"]

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        code = self.proc.wait(timeout=30)
        shutil.rmtree(self.dir, ignore_errors=True)
        return code


WARMUP = 2  # seconds of the same load before each measurement, not counted
REPEATS = 3  # open-loop runs at half of saturation; the report quotes medians


def bench(graspctl, server, seconds, rpc="solve", concurrency=8, rate=0, ids=1, cpus=None):
    cmd = (["taskset", "-c", cpus] if cpus else []) + [graspctl, "bench", "--server", server, "--request", REQUEST, "--rpc", rpc,
           "--concurrency", str(concurrency), "--duration", str(seconds), "--ids", str(ids),
           "--warmup", str(WARMUP), "--json"]
    if rate:
        cmd += ["--rate", str(rate)]
    out = subprocess.run(cmd, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def h2load_solve(build, server, requests=20000):
    body = framed_body(build, REQUEST, tempfile.mktemp(suffix=".bin"))
    before = grpc_codes(server)
    out = subprocess.run(
        ["h2load", "-n", str(requests), "-c", "4", "-m", "2",
         "-H", "content-type: application/grpc", "-H", "te: trailers",
         "-d", body, f"http://127.0.0.1:{server.grpc_port}/grasp.v1.GraspForceOptimizer/Solve"],
        capture_output=True, text=True)
    os.unlink(body)
    rps = re.search(r"finished in [\d.]+\w+, ([\d.]+) req/s", out.stdout)
    ok = re.search(r"status codes: (\d+) 2xx", out.stdout)
    if not rps:
        sys.exit("load test: h2load reported no req/s:\n" + out.stdout[-2000:] + out.stderr[-2000:])
    return {"rps": float(rps.group(1)), "2xx": int(ok.group(1)) if ok else None,
            "requests": requests, "codes": codes_since(server, before, "Solve")}


def codes_since(server, before, rpc):
    """gRPC codes of rpc's calls since `before` (a grpc_codes() reading)."""
    return {code: int(n - before.get((r, code), 0)) for (r, code), n in grpc_codes(server).items()
            if r == rpc and n - before.get((r, code), 0) > 0}


def h2load_open_loop(build, server, rate, seconds, log_path, clients=8, streams=16):
    """An outside open-loop generator: h2load sends rate/clients requests per
    second on each of `clients` connections (--rps), up to `streams` in
    flight on each, and logs every request's latency (--log-file: from when
    h2load sent it to its response's end). h2load posts one body only, so
    the body asks for a cold start (options.coldStart): every call is a
    full solve from the safe initial values and a cache store, the work a
    new grasp id costs. gRPC codes come from graspd's metrics (h2load sees
    HTTP 200 for a refused call too)."""
    body = framed_body(build, REQUEST, tempfile.mktemp(suffix=".bin"), cold_start=True)
    before = grpc_codes(server)
    cmd = ["h2load", "-c", str(clients), "-m", str(streams), "--rps", f"{rate / clients:g}",
           "-D", f"{seconds:g}", "--warm-up-time", str(WARMUP),
           "-H", "content-type: application/grpc", "-H", "te: trailers", "-d", body,
           "--log-file", log_path,
           f"http://127.0.0.1:{server.grpc_port}/grasp.v1.GraspForceOptimizer/Solve"]
    out = subprocess.run(cmd, capture_output=True, text=True)
    os.unlink(body)
    m = re.search(r"finished in [\d.]+\w+, ([\d.]+) req/s", out.stdout)
    if not m:
        sys.exit("load test: h2load reported no req/s:\n" + out.stdout[-2000:] + out.stderr[-2000:])
    with open(log_path) as f:
        latencies = sorted(int(line.split("\t")[2]) * 1e-6 for line in f if line.strip())
    q = lambda x: latencies[min(len(latencies) - 1, int(x * len(latencies)))] if latencies else 0.0
    cmd[cmd.index("-d") + 1] = "BODY"
    cmd[-1] = "http://127.0.0.1:PORT/grasp.v1.GraspForceOptimizer/Solve"
    cmd[cmd.index("--log-file") + 1] = "LOG"
    return {"rps": float(m.group(1)), "n": len(latencies), "command": " ".join(
                f"'{c}'" if " " in c else c for c in cmd),
            "latency_seconds": {"p50": q(0.5), "p90": q(0.9), "p99": q(0.99), "p99_9": q(0.999)},
            "codes": codes_since(server, before, "Solve")}


def framed_body(build, request_path, out_path, cold_start=False):
    """A gRPC request body for h2load -d: the 5-byte length prefix and the
    serialized message (request_path's SolveRequest; None: an empty
    HealthCheckRequest). Returns out_path."""
    payload = b""
    if request_path is not None:
        sys.path.insert(0, os.path.join(build, "python"))
        from graspclient._proto import pb
        from google.protobuf import json_format
        with open(request_path) as f:
            message = json_format.Parse(f.read(), pb.SolveRequest())
        if cold_start:
            message.options.cold_start = True
        payload = message.SerializeToString()
    with open(out_path, "wb") as f:
        f.write(b"\x00" + struct.pack(">I", len(payload)) + payload)
    return out_path


def grpc_codes(server):
    """graspd's graspd_requests_total by (rpc, gRPC code): what h2load, which
    sees HTTP 200 for every gRPC answer, cannot tell."""
    import urllib.request
    text = urllib.request.urlopen(f"http://127.0.0.1:{server.metrics_port}/metrics").read().decode()
    codes = {}
    for m in re.finditer(r'^graspd_requests_total\{code="([^"]+)",rpc="([^"]+)"\} (\S+)$', text, re.M):
        codes[(m.group(2), m.group(1))] = float(m.group(3))
    return codes


def us(x):
    return f"{x * 1e6:.0f} µs"


def repeated_runs_table(w, runs_by_rpc):
    """Writes p50 and p99 of each run per RPC; returns the median p99 per RPC."""
    w("| RPC | p50 of each run | p99 of each run | median p99 |")
    w("| --- | --- | --- | --- |")
    median = {}
    for rpc in ["solve", "check"]:
        runs = runs_by_rpc[rpc]
        p99s = sorted(r["latency_seconds"]["p99"] for r in runs)
        median[rpc] = p99s[len(p99s) // 2]
        w(f"| {rpc} | {', '.join(us(r['latency_seconds']['p50']) for r in runs)} | "
          f"{', '.join(us(r['latency_seconds']['p99']) for r in runs)} | {us(median[rpc])} |")
    return median


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--build", default=os.path.join(ROOT, "build"))
    parser.add_argument("--seconds", type=float, default=10)
    parser.add_argument("--soak-seconds", type=float, default=600)
    parser.add_argument("--soak-ids", type=int, default=100000)
    parser.add_argument("--report", default=os.path.join(ROOT, "docs", "load-test.md"))
    args = parser.parse_args()
    if shutil.which("h2load") is None:
        # The outside generator is what tells the server's tail from the
        # load generator's: without it the report would be half a report.
        sys.exit("load test: h2load is missing; install nghttp2-client "
                 "(deploy/install-deps.sh installs it)")
    graspd_bin = os.path.join(args.build, "server", "graspd")
    graspctl = os.path.join(args.build, "client", "graspctl", "graspctl")

    server = Graspd(graspd_bin)
    rss_start = rss_kib(server.proc.pid)
    results = {}
    for rpc in ["check", "solve"]:
        cpu0, client0 = cpu_seconds(server.proc.pid), children_cpu()
        r = bench(graspctl, server.address, args.seconds, rpc=rpc)
        r["server_cpu"] = cpu_seconds(server.proc.pid) - cpu0
        r["client_cpu"] = children_cpu() - client0
        results[rpc] = r
        print(f"{rpc}: {r['rps']:.0f} req/s", file=sys.stderr)
    saturation = results["solve"]["rps"]
    open_loop = {}
    for share in [0.5, 0.9]:
        open_loop[share] = bench(graspctl, server.address, args.seconds, rate=int(share * saturation))
        print(f"open loop {share}: p99 {open_loop[share]['latency_seconds']['p99']}", file=sys.stderr)
    # Half of saturation again, Solve and Check alternating at the same rate:
    # Check's tail is what this machine and gRPC give without any solving.
    half_rate = int(0.5 * saturation)
    repeats = {"solve": [open_loop[0.5]], "check": []}
    for i in range(2 * REPEATS - 1):
        rpc = "check" if i % 2 == 0 else "solve"
        repeats[rpc].append(bench(graspctl, server.address, args.seconds, rpc=rpc, rate=half_rate))
    floor = bench(graspctl, server.address, args.seconds, rpc="check", rate=1000)
    h2 = h2load_solve(args.build, server)
    rss_before_soak = rss_kib(server.proc.pid)

    # The soak's own saturation: with more ids than the cache holds every
    # call is a cold solve (~41 µs of graspd time against ~12 µs warm), so half of the
    # warm saturation above is about all of this (the first reports soaked
    # at that rate and measured a backlog of seconds).
    many = bench(graspctl, server.address, args.seconds, ids=args.soak_ids)
    soak_rate = int(0.5 * many["rps"])
    print(f"saturation with {args.soak_ids} ids: {many['rps']:.0f} req/s", file=sys.stderr)
    # Soak: many distinct ids at half of their saturation, open loop
    # (asynchronous sends at the scheduled times); RSS sampled as it runs.
    soak = subprocess.Popen(
        [graspctl, "bench", "--server", server.address, "--request", REQUEST,
         "--concurrency", "8", "--duration", str(args.soak_seconds), "--ids", str(args.soak_ids),
         "--rate", str(soak_rate), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    samples = []
    t0 = time.time()
    while soak.poll() is None:
        samples.append((time.time() - t0, rss_kib(server.proc.pid)))
        time.sleep(min(30, max(1, args.soak_seconds / 20)))
    soak_result = json.loads(soak.stdout.read().strip().splitlines()[-1])
    samples.append((time.time() - t0, rss_kib(server.proc.pid)))
    rss_end = rss_kib(server.proc.pid)
    # The same rate from an outside open-loop generator (cold solves).
    outside_seconds = min(args.soak_seconds, 60)
    with tempfile.TemporaryDirectory() as tmp:
        outside = h2load_open_loop(args.build, server, soak_rate, outside_seconds,
                                   os.path.join(tmp, "h2load.log"))
    exit_code = server.stop()

    # The same measurements with the CPUs split: graspd (one worker) on CPU 0,
    # the load generator on CPU 1, so that neither takes the other's core.
    pinned = Graspd(graspd_bin, "--workers=1", cpus="0")
    split = {rpc: bench(graspctl, pinned.address, args.seconds, rpc=rpc, cpus="1")
             for rpc in ["check", "solve"]}
    split_half = int(0.5 * split["solve"]["rps"])
    split_runs = {"solve": [], "check": []}
    for i in range(2 * REPEATS):
        rpc = "solve" if i % 2 == 0 else "check"
        split_runs[rpc].append(bench(graspctl, pinned.address, args.seconds, rpc=rpc,
                                     rate=split_half, cpus="1"))
    pinned.stop()

    ratio = results["solve"]["rps"] / results["check"]["rps"]
    half = [s for s in samples if s[0] >= args.soak_seconds / 2]
    growth = (half[-1][1] - half[0][1]) if len(half) >= 2 else 0
    lines = []
    w = lines.append
    w("# Load test: graspd on 2 cores")
    w("")
    w(f"Run on {datetime.date.today()} on this machine ({os.cpu_count()} cores, "
      f"{platform.platform()}), graspd with its defaults (workers = cores), the load "
      "generator on the same machine:")
    w("")
    w("```sh")
    w(f"/usr/bin/python3 tests/load/load_test.py --build build --seconds {args.seconds:g} "
      f"--soak-seconds {args.soak_seconds:g} --soak-ids {args.soak_ids}")
    w("```")
    w("")
    w("Request: `tests/data/paper_wrench_margin20.json` (the paper's §5.2 case, Newton, one grasp "
      "id: warm-started after the first call). Timings on this shared machine are noisy; the ratio "
      "in one run is the robust figure.")
    w("")
    w(f"## Saturation (closed loop, 8 connections, after {WARMUP} s of warm-up)")
    w("")
    w("| RPC | req/s | p50 | p99 | server CPU | load generator CPU |")
    w("| --- | --- | --- | --- | --- | --- |")
    for rpc, name in [("check", "grpc.health.v1.Health/Check (baseline)"), ("solve", "Solve")]:
        r = results[rpc]
        w(f"| {name} | {r['rps']:.0f} | {us(r['latency_seconds']['p50'])} | "
          f"{us(r['latency_seconds']['p99'])} | {r['server_cpu']:.1f} s | {r['client_cpu']:.1f} s |")
    w("")
    w(f"**Solve / Check = {ratio:.2f}** (target ≥ 0.8: the optimizer is not the bottleneck; "
      "the two RPCs cost the same gRPC work, and a warm-started solve adds microseconds).")
    cpu_total = results["solve"]["server_cpu"] + results["solve"]["client_cpu"]
    if cpu_total > 0:
        w(f"CPU during the Solve run: server {100 * results['solve']['server_cpu'] / cpu_total:.0f} %, "
          f"load generator {100 * results['solve']['client_cpu'] / cpu_total:.0f} % of the "
          f"{cpu_total:.1f} CPU-seconds spent: on 2 cores the client takes a large share, so "
          "these throughputs are lower bounds for a server with its own cores.")
    w("")
    w(f"Outside load generator: `h2load -n {h2['requests']} -c 4 -m 2` posting a pre-framed "
      f"Solve (5-byte gRPC header + message): **{h2['rps']:.0f} req/s**, "
      f"{h2['2xx']} of {h2['requests']} with HTTP 200; gRPC codes on graspd's metrics: "
      f"{h2['codes']}.")
    w("")
    w(f"## Latency in open loop (8 connections, fixed rate, latency from the scheduled time, "
      f"after {WARMUP} s of warm-up)")
    w("")
    w("| load | rate | achieved | p50 | p90 | p99 | p99.9 | errors |")
    w("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for share, r in open_loop.items():
        q = r["latency_seconds"]
        w(f"| {int(share * 100)} % of saturation | {r['rate']:.0f} | {r['rps']:.0f} | {us(q['p50'])} | "
          f"{us(q['p90'])} | {us(q['p99'])} | {us(q['p99_9'])} | {sum(r['errors'].values())} |")
    w("")
    w(f"Half of saturation ({half_rate} req/s), {REPEATS} runs each, Solve and Check alternating "
      "on the same server:")
    w("")
    median = repeated_runs_table(w, repeats)
    w("")
    fq = floor["latency_seconds"]
    w(f"Check alone at 1000 req/s (a tenth of saturation or less): p50 {us(fq['p50'])}, "
      f"p99 {us(fq['p99'])}, p99.9 {us(fq['p99_9'])}.")
    w("")
    w(f"Median p99 of Solve at half of saturation: {us(median['solve'])} (target ≤ 2 ms: "
      f"{'met' if median['solve'] <= 0.002 else 'missed'}); Check at the same rate: "
      f"{us(median['check'])}.")
    w("")
    w("## CPUs split: graspd on CPU 0 (`--workers=1`), the load generator on CPU 1")
    w("")
    w("`taskset -c 0 graspd --workers=1` and `taskset -c 1 graspctl bench ...`: the load "
      "generator no longer competes with the server for a core.")
    w("")
    w(f"Saturation: Check {split['check']['rps']:.0f} req/s, Solve {split['solve']['rps']:.0f} "
      f"req/s (Solve / Check = {split['solve']['rps'] / split['check']['rps']:.2f}), on one core.")
    w("")
    w(f"Half of saturation ({split_half} req/s), {REPEATS} runs each, alternating:")
    w("")
    split_median = repeated_runs_table(w, split_runs)
    w("")
    w(f"Median p99 of Solve at half of saturation with the CPUs split: "
      f"{us(split_median['solve'])} (target ≤ 2 ms: "
      f"{'met' if split_median['solve'] <= 0.002 else 'missed'}).")
    w("")
    w(f"## Soak: {args.soak_seconds:g} s, {args.soak_ids} distinct grasp ids, "
      f"{soak_rate} req/s (half of their saturation)")
    w("")
    w(f"Saturation with {args.soak_ids} ids (closed loop, 8 connections): {many['rps']:.0f} req/s "
      f"(one id: {saturation:.0f}): with more ids than the cache holds, every call is a cold "
      "solve. The soak runs at half of that, open loop (`graspctl bench --rate`: asynchronous "
      "sends at the scheduled times, latency counted from them):")
    w("")
    w("```sh")
    w(f"graspctl bench --server ADDR --request tests/data/paper_wrench_margin20.json "
      f"--concurrency 8 --duration {args.soak_seconds:g} --ids {args.soak_ids} --rate {soak_rate} --json")
    w("```")
    w("")
    sq, lag = soak_result["latency_seconds"], soak_result.get("send_lag_seconds", {})
    w("| generator | duration | rate | achieved | p50 | p90 | p99 | p99.9 | errors | sent late (p99 / max) |")
    w("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    w(f"| graspctl bench, {args.soak_ids} ids | {args.soak_seconds:g} s | {soak_rate} | "
      f"{soak_result['rps']:.0f} | {us(sq['p50'])} | {us(sq['p90'])} | {us(sq['p99'])} | "
      f"{us(sq['p99_9'])} | {soak_result['errors'] or 0} | "
      f"{us(lag.get('p99', 0))} / {us(lag.get('max', 0))} |")
    oq = outside["latency_seconds"]
    w(f"| h2load --rps, cold starts | {outside_seconds:g} s | {soak_rate} | {outside['rps']:.0f} | "
      f"{us(oq['p50'])} | {us(oq['p90'])} | {us(oq['p99'])} | {us(oq['p99_9'])} | "
      f"{ {k: v for k, v in outside['codes'].items() if k != 'OK'} or 0} | — |")
    w("")
    w(f"h2load (cannot vary its body, so every request carries `coldStart`: the same solve as "
      f"a new id): `{outside['command']}`; {outside['n']} requests logged, gRPC codes on "
      f"graspd's metrics: {outside['codes']}.")
    w("")
    w("The warm-start cache holds at most 10 000 entries (least recently used evicted), so "
      "with more ids RSS must level off.")
    w("")
    w("| time | RSS |")
    w("| --- | --- |")
    for t, kib in samples:
        w(f"| {t:.0f} s | {kib / 1024:.1f} MiB |")
    w("")
    w(f"RSS at start {rss_start / 1024:.1f} MiB, before the soak {rss_before_soak / 1024:.1f} MiB, "
      f"after {rss_end / 1024:.1f} MiB; change over the second half of the soak: "
      f"{growth / 1024:+.1f} MiB ({'flat' if abs(growth) < 8 * 1024 else 'growing'}). "
      f"graspd exited with {exit_code} after SIGTERM.")
    with open(args.report, "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
