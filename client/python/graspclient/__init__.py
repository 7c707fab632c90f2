"""graspclient: a typed Python client for graspd (grasp.v1.GraspForceOptimizer).

    from graspclient import GraspClient, Grasp
    grasp = Grasp(positions=P, normals=N, friction=0.5, torsional_friction=0.3, id="mug")
    with GraspClient("127.0.0.1:50051") as client:
        solution = client.solve(grasp, force=[0, 0, -5])
        print(solution.forces[:, 2], solution.min_margin)

solve_many evaluates many candidates per call (SolveBatch), each with its
own status: refusals are data, not exceptions. graspclient.aio has the same
API on grpc.aio for asyncio programs.

AffinityClient spreads grasp ids over several replicas, each id on one
replica (its warm starts), failing over when a replica is lost.
"""

__version__ = "0.5.0"

from graspclient.affinity import AffinityClient  # noqa: E402
from graspclient.client import (  # noqa: E402
    DEFAULT_BATCH_LIMIT,
    Grasp,
    GraspClient,
    GraspError,
    Iteration,
    Quality,
    Solution,
)

__all__ = ["AffinityClient", "DEFAULT_BATCH_LIMIT", "Grasp", "GraspClient", "GraspError",
           "Iteration", "Quality", "Solution", "__version__"]
