"""graspclient.aio against a real graspd: the same answers as the blocking
client, from coroutines."""

import asyncio

import grpc
import numpy as np
import pytest

from graspclient import GraspClient, GraspError, Iteration, Solution
from graspclient import aio
from rpc_support import skip_if_unimplemented

from test_batch import box_grasps
from test_client import load_case


def run(coroutine):
    return asyncio.run(coroutine)


def test_solve_and_health_match_the_blocking_client(graspd):
    grasp, force, torque, options = load_case("paper_wrench_margin20.json")
    options = dict(options, coldStart=True)
    options.pop("method")
    with GraspClient(graspd) as client:
        expected = client.solve(grasp, force, torque, options=options)

    async def main():
        async with aio.GraspClient(graspd) as client:
            return await client.health(), await client.solve(grasp, force, torque, options=options)

    serving, s = run(main())
    assert serving == "SERVING"
    assert s.status == expected.status == "OPTIMAL" and s.safe
    np.testing.assert_allclose(s.forces, expected.forces, rtol=1e-9, atol=1e-12)


def test_concurrent_solves_from_one_loop(graspd):
    grasp, force, torque, _ = load_case("paper_gravity_margin0.json")
    # Fewer calls at once than graspd admits (--max-inflight: 4 per worker).
    loads = [np.array(force) * s for s in np.linspace(0.5, 2.0, 6)]

    async def main():
        async with aio.GraspClient(graspd) as client:
            return await asyncio.gather(*(client.solve(grasp, f, torque) for f in loads))

    solutions = run(main())
    assert all(s.safe for s in solutions)
    for f, s in zip(loads, solutions):
        np.testing.assert_allclose(s.object_forces.sum(axis=0), -f, atol=1e-8)


def test_stream_iterations(graspd):
    grasp, force, torque, options = load_case("paper_gravity_margin0.json")
    options = dict(options, method="gradient_flow", coldStart=True, traceEvery=5)

    async def main():
        async with aio.GraspClient(graspd) as client:
            return [e async for e in client.stream_iterations(grasp, force, torque,
                                                              options=options)]

    events = run(main())
    iterations = [e for e in events if isinstance(e, Iteration)]
    assert isinstance(events[-1], Solution) and events[-1].status == "CONE_VIOLATED"
    assert [e.phase for e in iterations].count("INITIAL") == 13
    assert [e.phase for e in iterations].count("OPTIMIZE") == 60


def test_errors_are_grasp_errors(graspd):
    grasp, force, torque, _ = load_case("paper_gravity_margin0.json")
    grasp.friction = [0.5, 0.5, -1.0, 0.5]

    async def main():
        async with aio.GraspClient(graspd) as client:
            with pytest.raises(GraspError) as e:
                await client.solve(grasp, force, torque)
            return e.value

    err = run(main())
    assert err.code == grpc.StatusCode.INVALID_ARGUMENT and "contact 2: friction" in err.message


def test_solve_many_matches_the_blocking_client(graspd):
    grasps = box_grasps(25, seed=9)
    options = {"reportQuality": True, "coldStart": True}

    async def main():
        async with aio.GraspClient(graspd, batch_limit=10) as client:
            return await client.solve_many(grasps, [0, 0, -5], options=options)

    with GraspClient(graspd) as client, skip_if_unimplemented("SolveBatch"):
        expected = client.solve_many(grasps, [0, 0, -5], options=options)
    got = run(main())
    assert [s.status for s in got] == [s.status for s in expected]
    for a, b in zip(got, expected):
        np.testing.assert_allclose(a.forces, b.forces, rtol=1e-9, atol=1e-12)
        assert a.quality == b.quality
