#!/usr/bin/env python3
"""A planner carrying an object along a short trajectory with graspd.

Four soft fingers hold the paper's 50 mm, 5 N sphere; the object is moved
along an arc, so the wrench (gravity plus inertial force and torque) changes
a little every step. Every step is one Solve for the same grasp id, so from
the second step on graspd warm-starts from its previous answer.

    PYTHONPATH=build/python /usr/bin/python3 client/python/examples/planner.py \
        --server 127.0.0.1:50051 [--steps 20]
"""

import argparse
import math
import sys

import numpy as np

from graspclient import Grasp, GraspClient, GraspError


def paper_grasp(grasp_id: str) -> Grasp:
    positions = [[-35.3553, 0, 35.3553], [0, 50, 0], [-25.0, -43.3013, 0],
                 [30.6186, 17.6777, 35.3553]]
    normals = [[0.7071, 0, -0.7071], [0, -1, 0], [0.5, 0.866, 0],
               [-0.6124, -0.3536, -0.7071]]
    return Grasp(positions=positions, normals=normals, friction=0.5,
                 torsional_friction=0.3, id=grasp_id)


def wrench_at(step: int, steps: int):
    """Gravity plus the inertial load of an arc-shaped move (N, N mm)."""
    t = step / max(1, steps - 1)
    accel = 0.6 * math.sin(2 * math.pi * t)
    force = np.array([-accel, 0.3 * math.cos(math.pi * t), -5.0 - 0.5 * accel])
    torque = np.array([0.2 * accel, -0.1 * accel, 0.05 * math.sin(math.pi * t)])
    return force, torque


def run(server: str, steps: int, grasp_id: str = "planner-sphere", out=sys.stdout):
    grasp = paper_grasp(grasp_id)
    results = []
    with GraspClient(server, timeout=5.0) as client:
        for step in range(steps):
            force, torque = wrench_at(step, steps)
            # The paper's sphere, with its coefficients read as the paper does.
            solution = client.solve(grasp, force, torque,
                                    options={"frictionConvention": "PAPER",
                                             "initialMargin": 0.2, "marginFloor": 0.1})
            results.append(solution)
            normals = " ".join(f"{f:7.3f}" for f in solution.normal_forces)
            print(f"step {step:3d}  f3=[{normals}]  min margin {solution.min_margin:.3f}  "
                  f"iterations {solution.iterations:3d}  "
                  f"{'warm' if solution.warm_started else 'cold'}", file=out)
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--server", default="127.0.0.1:50051")
    parser.add_argument("--steps", type=int, default=20)
    args = parser.parse_args()
    try:
        run(args.server, args.steps)
    except GraspError as e:
        print(f"planner: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
