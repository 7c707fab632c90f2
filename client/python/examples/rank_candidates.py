#!/usr/bin/env python3
"""A grasp planner's inner loop: sample candidate grasps on a box, evaluate
them all with one solve_many (SolveBatch calls) asking for each grasp's
quality, and keep the best.

Each candidate puts --contacts soft fingers at random points of the box's
faces (inward normals), with Coulomb friction mu and torsional friction gamma
given explicitly; the load is the box's weight. quality.max_margin is the
largest smallest safety margin any balancing force reaches (negative: the
candidate cannot hold the load at all), so candidates rank by it, feasible
and infeasible ones from the same call.

    PYTHONPATH=build/python /usr/bin/python3 client/python/examples/rank_candidates.py \
        --server 127.0.0.1:50051 [--candidates 1000] [--contacts 4] [--seed 1]
"""

import argparse
import collections
import sys
import time

import numpy as np

from graspclient import Grasp, GraspClient, GraspError

# The box: half extents in mm, centred on the origin.
HALF = np.array([40.0, 30.0, 20.0])


def box_candidates(n: int, contacts: int, rng: np.random.Generator, *, friction: float,
                   torsional_friction: float, half=HALF):
    """n grasps of `contacts` soft fingers each on the box's faces.

    Faces are drawn with probability proportional to their area, points
    uniformly on them; each normal is the face's inward normal.
    """
    half = np.asarray(half, dtype=float)
    # Faces: (axis, sign); the face x = +half[0] has area 4 half[1] half[2].
    faces = [(axis, sign) for axis in range(3) for sign in (1.0, -1.0)]
    areas = np.array([np.prod(np.delete(half, axis)) for axis, _ in faces])
    grasps = []
    for _ in range(n):
        chosen = rng.choice(len(faces), size=contacts, p=areas / areas.sum())
        positions = rng.uniform(-half, half, size=(contacts, 3))
        normals = np.zeros((contacts, 3))
        for i, f in enumerate(chosen):
            axis, sign = faces[f]
            positions[i, axis] = sign * half[axis]
            normals[i, axis] = -sign  # into the box
        grasps.append(Grasp(positions=positions, normals=normals, friction=friction,
                            torsional_friction=torsional_friction))
    return grasps


def rank(server: str, candidates: int = 1000, contacts: int = 4, seed: int = 1,
         friction: float = 0.5, torsional_friction: float = 1.0, weight: float = 5.0):
    """Samples and evaluates the candidates; returns (grasps, solutions, seconds)."""
    rng = np.random.default_rng(seed)
    grasps = box_candidates(candidates, contacts, rng, friction=friction,
                            torsional_friction=torsional_friction)
    load = [0.0, 0.0, -weight]  # the box's weight, N
    with GraspClient(server, timeout=60.0) as client:
        start = time.perf_counter()
        solutions = client.solve_many(grasps, load, options={"reportQuality": True})
        seconds = time.perf_counter() - start
    return grasps, solutions, seconds


def best_candidate(solutions) -> int:
    """The safe candidate with the largest quality.max_margin (-1: none)."""
    safe = [i for i, s in enumerate(solutions) if s.safe and s.quality is not None]
    return max(safe, key=lambda i: solutions[i].quality.max_margin) if safe else -1


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--server", default="127.0.0.1:50051")
    p.add_argument("--candidates", type=int, default=1000)
    p.add_argument("--contacts", type=int, default=4)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--friction", type=float, default=0.5, help="Coulomb's mu")
    p.add_argument("--torsional-friction", type=float, default=1.0,
                   help="gamma, mm (torsional moment per unit normal force)")
    p.add_argument("--weight", type=float, default=5.0, help="the box's weight, N")
    a = p.parse_args(argv)
    try:
        grasps, solutions, seconds = rank(a.server, a.candidates, a.contacts, a.seed, a.friction,
                                          a.torsional_friction, a.weight)
    except GraspError as e:
        print(f"rank_candidates.py: {e}", file=sys.stderr)
        return 1
    dims = " x ".join(f"{2 * h:g}" for h in HALF)
    print(f"{len(solutions)} candidates: {a.contacts} soft fingers each on a {dims} mm box, "
          f"mu {a.friction:g}, gamma {a.torsional_friction:g} mm, load {a.weight:g} N down")
    counts = collections.Counter(s.status for s in solutions)
    print("statuses: " + ", ".join(f"{k} {v}" for k, v in counts.most_common()))
    margins = np.array([s.quality.max_margin for s in solutions if s.quality is not None])
    if margins.size:
        uncertain = sum(1 for s in solutions if s.quality is not None and not s.quality.certified)
        print(f"quality (max margin): {np.sum(margins > 0)} can hold the load, "
              f"median {np.median(margins):.4f}, max {margins.max():.4f}, "
              f"{uncertain} not certified to 1e-4")
    best = best_candidate(solutions)
    if best < 0:
        print("no candidate can hold the load")
    else:
        s, g = solutions[best], grasps[best]
        certainty = "certified" if s.quality.certified else "a lower bound"
        print(f"best: candidate {best}, max margin {s.quality.max_margin:.4f} ({certainty}), "
              f"status {s.status}, min margin of the forces {s.min_margin:.4f}")
        for i, (pos, n, f) in enumerate(zip(np.asarray(g.positions), np.asarray(g.normals),
                                            s.object_forces)):
            print(f"  contact {i}: at ({pos[0]:7.2f}, {pos[1]:7.2f}, {pos[2]:7.2f}) mm, "
                  f"normal ({n[0]:+.0f}, {n[1]:+.0f}, {n[2]:+.0f}), "
                  f"force ({f[0]:+.3f}, {f[1]:+.3f}, {f[2]:+.3f}) N")
    print(f"solve_many: {len(solutions)} candidates in {seconds:.3f} s, "
          f"{len(solutions) / seconds:.0f} candidates/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
