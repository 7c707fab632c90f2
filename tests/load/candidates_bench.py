#!/usr/bin/env python3
"""Candidates per second from Python: 1000 random candidate grasps (boxes,
spheres and cylinders, 3-6 soft fingers, some unable to hold the load), each
with quality, evaluated four ways:

- one Solve each;
- one solve_many (SolveBatch calls);
- one SolveStream (requests streamed, answers read in order);
- the in-process core on 2 workers: graspctl --local solve --requests, two
  processes on half the candidates each (JSON in and out included).

A benchmark, not a test: it prints the rates. It starts its own graspd.

    PYTHONPATH=build/python /usr/bin/python3 tests/load/candidates_bench.py \\
        --graspd build/server/graspd --graspctl build/client/graspctl/graspctl
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from google.protobuf import json_format

from graspclient import Grasp, GraspClient, GraspError
from graspclient.client import solve_request

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "client", "python",
                                "examples"))
from rank_candidates import box_candidates  # noqa: E402

OPTIONS = {"reportQuality": True}
LOAD = [0.0, 0.0, -5.0]


def sphere_candidate(contacts, rng, radius=30.0):
    directions = rng.normal(size=(contacts, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return Grasp(positions=radius * directions, normals=-directions, friction=0.5,
                 torsional_friction=1.0)


def cylinder_candidate(contacts, rng, radius=25.0, half_height=40.0):
    angles = rng.uniform(0, 2 * np.pi, size=contacts)
    radial = np.stack([np.cos(angles), np.sin(angles), np.zeros(contacts)], axis=1)
    positions = radius * radial
    positions[:, 2] = rng.uniform(-half_height, half_height, size=contacts)
    return Grasp(positions=positions, normals=-radial, friction=0.5, torsional_friction=1.0)


def candidates(n, seed):
    rng = np.random.default_rng(seed)
    grasps = []
    for i in range(n):
        contacts = int(rng.integers(3, 7))
        shape = i % 3
        if shape == 0:
            grasps.append(box_candidates(1, contacts, rng, friction=0.5,
                                         torsional_friction=1.0)[0])
        elif shape == 1:
            grasps.append(sphere_candidate(contacts, rng))
        else:
            grasps.append(cylinder_candidate(contacts, rng))
    return grasps


def start_graspd(binary, workers):
    ready = tempfile.NamedTemporaryFile(suffix=".json", delete=False).name
    os.unlink(ready)
    proc = subprocess.Popen([binary, "--listen=127.0.0.1:0", "--metrics-listen=off",
                             f"--workers={workers}", f"--ready-file={ready}",
                             "--log-level=error"])
    for _ in range(400):
        if os.path.exists(ready):
            with open(ready) as f:
                return proc, f"127.0.0.1:{json.load(f)['grpc_port']}"
        time.sleep(0.05)
    proc.kill()
    raise RuntimeError("graspd did not start")


def one_solve_each(client, grasps):
    statuses = []
    for g in grasps:
        try:
            statuses.append(client.solve(g, LOAD, options=OPTIONS).status)
        except GraspError as e:
            statuses.append(str(e.code))
    return statuses


def solve_stream(address, grasps):
    with GraspClient(address) as client:
        return [s.status for s in client.solve_stream(((g, LOAD) for g in grasps),
                                                      options=OPTIONS, timeout=120)]


def in_process(graspctl, grasps, workers):
    """graspctl --local on `workers` processes, each on a share of the
    candidates; returns the wall time of all of them."""
    files = []
    for w in range(workers):
        f = tempfile.NamedTemporaryFile("w", suffix=".jsonl", delete=False)
        for g in grasps[w::workers]:
            f.write(json_format.MessageToJson(solve_request(g, LOAD, (0, 0, 0), OPTIONS),
                                              indent=None) + "\n")
        f.close()
        files.append(f.name)
    start = time.perf_counter()
    procs = [subprocess.Popen([graspctl, "solve", "--local", "--requests", name],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for name in files]
    for p in procs:
        p.wait()
    seconds = time.perf_counter() - start
    for name in files:
        os.unlink(name)
    return seconds


def breakdown(client, grasps, repeats=7):
    """Prints the medians of solve_many's three parts for these candidates:
    encoding the requests, the SolveBatch calls on those bytes (answers
    parsed), reading the answers into Solutions; then, for reference, the
    same calls with bytes in and bytes out (no parsing), and decoding every
    answer's forces (what the Solutions leave to first access)."""
    from graspclient.client import _SOLVE_BATCH, batch_solutions, encoded_batches
    unparsed = client._channel.unary_unary(_SOLVE_BATCH)
    parts = {"encode the requests": [], "SolveBatch calls": [], "read the answers": [],
             "(calls, bytes only)": [], "(every answer's forces)": []}
    for _ in range(repeats):
        t0 = time.perf_counter()
        batches = encoded_batches(grasps, LOAD, None, OPTIONS, 10000)
        t1 = time.perf_counter()
        responses = [client._solve_batch(b.data, timeout=120) for b in batches]
        t2 = time.perf_counter()
        solutions = [s for b, r in zip(batches, responses) for s in batch_solutions(b.items, r)]
        t3 = time.perf_counter()
        for b in batches:
            unparsed(b.data, timeout=120)
        t4 = time.perf_counter()
        for s in solutions:
            s.forces
        t5 = time.perf_counter()
        for name, seconds in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)):
            parts[name].append(seconds)
    for name, seconds in parts.items():
        print(f"  solve_many: {name:24s} {1e3 * sorted(seconds)[repeats // 2]:8.1f} ms")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--graspd", default="build/server/graspd")
    p.add_argument("--graspctl", default="build/client/graspctl/graspctl")
    p.add_argument("--candidates", type=int, default=1000)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--no-quality", action="store_true",
                   help="leave options.reportQuality off (the solve alone)")
    p.add_argument("--breakdown", action="store_true",
                   help="also time solve_many's parts: encoding the requests, the SolveBatch "
                        "calls, reading the answers (medians of 7), and for reference the calls "
                        "on bytes alone and decoding every answer's forces")
    args = p.parse_args(argv)
    if args.no_quality:
        OPTIONS.clear()
    grasps = candidates(args.candidates, args.seed)
    proc, address = start_graspd(args.graspd, args.workers)
    rates = {}

    def timed(name, run, repeats=3):
        # The median of a few passes: one pass is at the mercy of this
        # shared machine's scheduling.
        seconds = []
        for _ in range(repeats):
            t = time.perf_counter()
            result = run()
            seconds.append(time.perf_counter() - t)
        rates[name] = len(grasps) / sorted(seconds)[len(seconds) // 2]
        return result
    try:
        with GraspClient(address, timeout=120.0) as client:
            client.solve_many(grasps[:50], LOAD, options=OPTIONS)  # warm up the channel
            singles = timed("one Solve each", lambda: one_solve_each(client, grasps))
            many = timed("solve_many", lambda: client.solve_many(grasps, LOAD, options=OPTIONS))
            if args.breakdown:
                breakdown(client, grasps)
        streamed = timed("SolveStream", lambda: solve_stream(address, grasps))
    finally:
        proc.terminate()
        proc.wait()
    rates[f"in-process core, {args.workers} workers"] = len(grasps) / in_process(
        args.graspctl, grasps, args.workers)
    counts = {n: streamed.count(n) for n in sorted(set(streamed))}
    assert [s.status for s in many] == streamed, "solve_many and SolveStream disagree"
    print(f"{len(grasps)} candidates: {counts}")
    for name, rate in rates.items():
        print(f"{name:32s} {rate:10.0f} candidates/s")
    print(f"solve_many / one Solve each: {rates['solve_many'] / rates['one Solve each']:.1f}x; "
          f"solve_many / in-process: "
          f"{rates['solve_many'] / rates[f'in-process core, {args.workers} workers']:.2f}x")
    return 0 if len(singles) == len(grasps) else 1


if __name__ == "__main__":
    sys.exit(main())
