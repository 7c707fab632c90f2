"""graspclient: a typed Python client for graspd (grasp.v1.GraspForceOptimizer).

    from graspclient import GraspClient, Grasp
    grasp = Grasp(positions=P, normals=N, friction=0.5, torsional_friction=0.3, id="mug")
    with GraspClient("127.0.0.1:50051") as client:
        solution = client.solve(grasp, force=[0, 0, -5])
        print(solution.forces[:, 2], solution.min_margin)

AffinityClient spreads grasp ids over several replicas, each id on one
replica (its warm starts), failing over when a replica is lost.
"""

from graspclient.affinity import AffinityClient
from graspclient.client import (
    Grasp,
    GraspClient,
    GraspError,
    Iteration,
    Solution,
)

__all__ = ["AffinityClient", "Grasp", "GraspClient", "GraspError", "Iteration", "Solution"]
