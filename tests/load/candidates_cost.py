#!/usr/bin/env python3
"""The core's time per candidate, by status, from graspd's own timings.

The 1 000 candidates of candidates_bench.py in one SolveBatch on a graspd
with one worker, without and with quality; each answer's
timings.total_seconds summed by status (the solve itself: no RPC, no
Python). Several graspd binaries (--graspd A --graspd B) are served side by
side and called in turn, --rounds times, so that they share the machine's
noise; medians over the rounds. Also checks that the binaries agree: the
same statuses, and qualities within --quality-tolerance.

A benchmark, not a test.

    PYTHONPATH=build/python /usr/bin/python3 tests/load/candidates_cost.py \\
        --graspd /tmp/graspd.before --graspd build/server/graspd
"""

import argparse
import collections
import os
import statistics
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from candidates_bench import LOAD, candidates, start_graspd  # noqa: E402

from graspclient import GraspClient  # noqa: E402
from graspclient._proto import pb  # noqa: E402
from graspclient.client import batch_requests  # noqa: E402

MODES = (("without quality", {}), ("with quality", {"reportQuality": True}))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--graspd", action="append", help="a graspd binary (repeat to compare)")
    p.add_argument("--candidates", type=int, default=1000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--quality-tolerance", type=float, default=1e-4)
    args = p.parse_args(argv)
    binaries = args.graspd or ["build/server/graspd"]
    grasps = candidates(args.candidates, args.seed)
    batches = {mode: batch_requests(grasps, LOAD, None, options, 10000)
               for mode, options in MODES}
    for mode, chunks in batches.items():
        if len(chunks) != 1:
            raise SystemExit(f"{mode}: the candidates need {len(chunks)} calls; use fewer")
    # seconds[binary][mode][status] = one sum per round
    seconds = {b: {m: collections.defaultdict(list) for m, _ in MODES} for b in range(len(binaries))}
    counts = {}
    answers = {}
    servers, clients = [], []
    try:
        for binary in binaries:
            proc, address = start_graspd(binary, 1)
            servers.append(proc)
            clients.append(GraspClient(address, timeout=300.0))
        for _ in range(args.rounds):
            for b, client in enumerate(clients):
                for mode, _ in MODES:
                    responses = client._stub.SolveBatch(batches[mode][0], timeout=300).responses
                    answers[(b, mode)] = responses
                    sums = collections.defaultdict(float)
                    for r in responses:
                        sums[pb.SolveStatus.Name(r.status)] += r.timings.total_seconds
                    for status, total in sums.items():
                        seconds[b][mode][status].append(total)
                    counts[(b, mode)] = collections.Counter(
                        pb.SolveStatus.Name(r.status) for r in responses)
    finally:
        for client in clients:
            client.close()
        for proc in servers:
            proc.terminate()
            proc.wait()
    for b, binary in enumerate(binaries):
        print(binary)
        for mode, _ in MODES:
            parts = []
            total = 0.0
            for status, sums in sorted(seconds[b][mode].items()):
                n = counts[(b, mode)][status]
                median = statistics.median(sums)
                total += median
                parts.append(f"{status} {n}: {1e6 * median / n:.0f} us")
            print(f"  {mode:16s} {1e3 * total:7.1f} ms in all; " + ", ".join(parts))
    disagree = 0
    for b in range(1, len(binaries)):
        for mode, _ in MODES:
            for x, y in zip(answers[(0, mode)], answers[(b, mode)]):
                if x.status != y.status or (
                        x.HasField("quality") and
                        abs(x.quality.max_margin - y.quality.max_margin) > args.quality_tolerance):
                    disagree += 1
    if len(binaries) > 1:
        print(f"answers that disagree with the first binary's: {disagree}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
