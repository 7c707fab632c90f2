"""solve_stream (SolveStream) against a real graspd: answers in order with
statuses as data, warm starts along a trajectory, an item's own error, and
leaving early cancels the call; the same on grpc.aio."""

import asyncio
import time

import numpy as np
import pytest

from graspclient import Grasp, GraspClient, GraspError
from graspclient import aio

from conftest import running_graspd
from test_batch import box_grasps
from test_client import load_case

# Three fingers on the bottom face cannot hold a load pulling upwards.
BELOW = Grasp(positions=[[10, 0, -20], [-10, 10, -20], [-10, -10, -20]],
              normals=[[0, 0, 1]] * 3, friction=0.5, torsional_friction=1.0)


def mixed_items():
    paper, force, torque, _ = load_case("paper_gravity_margin0.json")
    items = [(paper, force, torque), (BELOW, [0, 0, 5]), (paper, force, torque)]
    items += [(g, [0, 0, -5]) for g in box_grasps(5)]
    return items


def test_answers_come_in_order_with_statuses_as_data(graspd):
    items = mixed_items()
    with GraspClient(graspd) as client:
        streamed = list(client.solve_stream(iter(items), options={"reportQuality": True}))
        many = client.solve_many([i[0] for i in items], [i[1] for i in items],
                                 [i[2] if len(i) == 3 else [0, 0, 0] for i in items],
                                 options={"reportQuality": True})
    assert len(streamed) == len(items)
    assert [s.status for s in streamed] == [s.status for s in many]
    assert streamed[0].status == "OPTIMAL" and streamed[1].status == "MARGIN_UNREACHABLE"
    assert not streamed[1].safe and streamed[1].quality.max_margin < 0
    for s, m in zip(streamed, many):
        assert s.quality.max_margin == pytest.approx(m.quality.max_margin, abs=1e-9)
        if s.safe:
            np.testing.assert_allclose(s.forces, m.forces, rtol=1e-6, atol=1e-9)


def test_a_trajectory_is_warm_started_along_the_stream(graspd):
    paper, force, torque, _ = load_case("paper_gravity_margin0.json")
    paper.id = "stream-trajectory"
    ticks = [(paper, np.asarray(force) * (1 + 0.01 * t), torque) for t in range(20)]
    with GraspClient(graspd) as client:
        answers = list(client.solve_stream(ticks))
    assert [a.status for a in answers] == ["OPTIMAL"] * 20
    assert not answers[0].warm_started
    assert all(a.warm_started for a in answers[1:])
    for (_, f, _), a in zip(ticks, answers):
        # Each answer balances its own tick's load.
        assert a.object_forces.sum(axis=0) == pytest.approx(-f, abs=1e-6)


def test_an_items_error_comes_after_the_answers_before_it(graspd):
    items = mixed_items()[:2] + [("not a grasp", [0, 0, -5])]
    answers = []
    with GraspClient(graspd) as client:
        with pytest.raises(TypeError, match="solve_stream item 2"):
            for a in client.solve_stream(items):
                answers.append(a)
        assert [a.status for a in answers] == ["OPTIMAL", "MARGIN_UNREACHABLE"]
        with pytest.raises(ValueError, match="item 0: force must have 3 entries"):
            list(client.solve_stream([(BELOW, [0, 5])]))


def test_leaving_early_cancels_the_call():
    with running_graspd() as server:
        leave_early(server)


def leave_early(server):
    paper, force, torque, _ = load_case("paper_gravity_margin0.json")

    def endless():
        while True:
            yield (paper, force, torque)

    def cancelled():
        return server.metric("graspd_requests_total", code="CANCELLED", rpc="SolveStream")

    before = cancelled()
    with GraspClient(server.address) as client:
        stream = client.solve_stream(endless())
        assert next(stream).status == "OPTIMAL"
        stream.close()
    for _ in range(100):
        if cancelled() == before + 1:
            break
        time.sleep(0.05)
    assert cancelled() == before + 1


def test_call_failures_are_grasp_errors():
    with GraspClient("127.0.0.1:1") as client:
        with pytest.raises(GraspError) as e:
            list(client.solve_stream([(BELOW, [0, 0, -5])], timeout=2.0))
    assert e.value.code.name in ("UNAVAILABLE", "DEADLINE_EXCEEDED")


def test_the_asyncio_client_streams_plain_and_async_items(graspd):
    items = mixed_items()

    async def run():
        async def ticks():
            for item in items:
                await asyncio.sleep(0)
                yield item

        async with aio.GraspClient(graspd) as client:
            plain = [s.status async for s in client.solve_stream(items)]
            fed = [s.status async for s in client.solve_stream(ticks())]
            with pytest.raises(TypeError, match="solve_stream item 1"):
                async for _ in client.solve_stream([items[0], "no"]):
                    pass
        return plain, fed

    plain, fed = asyncio.run(run())
    with GraspClient(graspd) as client:
        expected = [s.status for s in client.solve_stream(items)]
    assert plain == fed == expected
