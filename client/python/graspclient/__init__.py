"""graspclient: a typed Python client for graspd (grasp.v1.GraspForceOptimizer).

    from graspclient import GraspClient, Grasp
    grasp = Grasp(positions=P, normals=N, friction=0.5, torsional_friction=0.3, id="mug")
    with GraspClient("127.0.0.1:50051") as client:
        solution = client.solve(grasp, force=[0, 0, -5])
        print(solution.forces[:, 2], solution.min_margin)
"""

from graspclient.client import (
    Grasp,
    GraspClient,
    GraspError,
    Iteration,
    Solution,
)

__all__ = ["Grasp", "GraspClient", "GraspError", "Iteration", "Solution"]
