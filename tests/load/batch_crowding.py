#!/usr/bin/env python3
"""Do SolveBatch loops crowd out other callers' Solves?

Starts a graspd (2 workers, default limits), then for --seconds runs
--loops clients each looping solve_many over the 1 000 candidates of
candidates_bench.py (with quality), beside one client calling Solve every
2 ms. Prints, per graspd binary given, the batches answered and refused
and the Solves answered and refused at capacity, and the Solves' median
latency.

A benchmark, not a test.

    PYTHONPATH=build/python /usr/bin/python3 tests/load/batch_crowding.py \\
        --graspd /tmp/graspd.before --graspd build/server/graspd
"""

import argparse
import collections
import os
import statistics
import sys
import threading
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from candidates_bench import LOAD, candidates, start_graspd  # noqa: E402

from graspclient import GraspClient, GraspError  # noqa: E402


def crowd(binary, loops, seconds, grasps):
    proc, address = start_graspd(binary, 2)
    forces = np.tile(LOAD, (len(grasps), 1))
    counts = collections.Counter()
    latencies = []
    lock = threading.Lock()
    stop = time.monotonic() + seconds

    def count(key, latency=None):
        with lock:
            counts[key] += 1
            if latency is not None:
                latencies.append(latency)

    def batch_loop():
        client = GraspClient(address)
        while time.monotonic() < stop:
            try:
                client.solve_many(grasps, forces, options={"reportQuality": True})
                count("batches answered")
            except GraspError:
                count("batches refused")
                time.sleep(0.001)

    def solve_loop():
        client = GraspClient(address)
        i = 0
        while time.monotonic() < stop:
            start = time.perf_counter()
            try:
                client.solve(grasps[i % len(grasps)], LOAD)
                count("solves answered", time.perf_counter() - start)
            except GraspError as e:
                if "capacity" in e.message:
                    count("solves refused at capacity")
                else:  # an infeasible candidate's status: answered all the same
                    count("solves answered", time.perf_counter() - start)
            i += 1
            time.sleep(0.002)

    try:
        threads = [threading.Thread(target=batch_loop) for _ in range(loops)]
        threads.append(threading.Thread(target=solve_loop))
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        proc.terminate()
        proc.wait()
    solves = counts["solves answered"] + counts["solves refused at capacity"]
    refused = 100.0 * counts["solves refused at capacity"] / max(1, solves)
    median = 1e3 * statistics.median(latencies) if latencies else float("nan")
    print(f"{binary}: {dict(counts)}; Solves refused {refused:.0f} %, "
          f"answered in {median:.1f} ms (median)")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--graspd", action="append", default=None,
                   help="a graspd binary (repeat to compare; default build/server/graspd)")
    p.add_argument("--loops", type=int, default=10, help="clients looping solve_many")
    p.add_argument("--seconds", type=float, default=8.0)
    args = p.parse_args(argv)
    grasps = candidates(1000, 3)
    for binary in args.graspd or ["build/server/graspd"]:
        crowd(binary, args.loops, args.seconds, grasps)


if __name__ == "__main__":
    main()
