"""What WatchTraces costs the planners: Solve req/s from `graspctl bench`
with no watcher, with a watcher that reads (`graspctl watch`), with one that
has stopped reading (the same process, SIGSTOPped), and -- with --baseline --
from a graspd built without the trace hub, all in one run, alternating.

  /usr/bin/python3 tests/load/watch_overhead.py --build build \
      [--baseline OTHER_BUILD/server/graspd] [--seconds 5] [--repeats 3]

Prints a Markdown table (the medians of --repeats runs) for docs/load-test.md.
"""

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import time
import urllib.request

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "support"))
os.environ.setdefault("GRASPD_BINARY", "")
from graspd_process import running_graspd  # noqa: E402

REQUEST = os.path.join(HERE, "..", "data", "paper_gravity_margin20.json")


def bench(graspctl, server, seconds, cold):
    out = subprocess.run(
        [graspctl, "bench", "--server", server.address, "--request", REQUEST, "--concurrency", "4",
         "--duration", str(seconds), "--warmup", "1", "--ids", "64", "--json",
         *(["--cold-start"] if cold else [])], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def dropped(server):
    with urllib.request.urlopen(f"http://127.0.0.1:{server.metrics_port}/metrics") as r:
        for line in r.read().decode().splitlines():
            if line.startswith("graspd_trace_events_dropped_total "):
                return float(line.split()[1])
    return 0.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default="build")
    ap.add_argument("--baseline", help="a graspd without WatchTraces, for comparison")
    ap.add_argument("--seconds", type=float, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    graspd = os.path.join(args.build, "server", "graspd")
    graspctl = os.path.join(args.build, "client", "graspctl", "graspctl")
    flags = ("--workers=2", "--stall-timeout=600")
    rows = {}

    def record(name, r):
        rows.setdefault(name, []).append(r)

    for cold in (False, True):
        for _ in range(args.repeats):
            if args.baseline:
                os.environ["GRASPD_BINARY"] = args.baseline
                with running_graspd(*flags) as server:
                    record((cold, "graspd without the trace hub"), bench(graspctl, server, args.seconds, cold))
            os.environ["GRASPD_BINARY"] = graspd
            with running_graspd(*flags) as server:
                record((cold, "no watcher"), bench(graspctl, server, args.seconds, cold))
                watch = subprocess.Popen([graspctl, "watch", "--server", server.address],
                                         stdout=subprocess.DEVNULL)
                time.sleep(0.5)
                record((cold, "a watcher reading everything"), bench(graspctl, server, args.seconds, cold))
                watch.send_signal(signal.SIGSTOP)
                before = dropped(server)
                r = bench(graspctl, server, args.seconds, cold)
                r["dropped"] = dropped(server) - before
                record((cold, "a watcher that stopped reading"), r)
                watch.send_signal(signal.SIGCONT)
                watch.send_signal(signal.SIGINT)
                watch.wait(timeout=30)
                record((cold, "no watcher (after)"), bench(graspctl, server, args.seconds, cold))

    print("| requests | graspd | Solve req/s (median) | each run | p50 | p99 | events dropped |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for (cold, name), runs in rows.items():
        rps = [r["rps"] for r in runs]
        p50 = statistics.median(r["latency_seconds"]["p50"] for r in runs) * 1e6
        p99 = statistics.median(r["latency_seconds"]["p99"] for r in runs) * 1e6
        drops = ", ".join(f"{r['dropped']:.0f}" for r in runs) if "dropped" in runs[0] else ""
        errors = sum(sum(r["errors"].values()) for r in runs)
        assert errors == 0, (name, [r["errors"] for r in runs])
        print(f"| {'cold (--cold-start)' if cold else 'warm-started'} | {name} | "
              f"{statistics.median(rps):.0f} | {', '.join(f'{x:.0f}' for x in rps)} | "
              f"{p50:.0f} µs | {p99:.0f} µs | {drops} |")


if __name__ == "__main__":
    main()
