"""Retries of calls refused at capacity: the clients' policy against a
stand-in that refuses on cue (graspd's capacity refusals depend on timing),
and graspd's "do not retry" mark on refusals that would fail again."""

import asyncio

import grpc
import pytest

import graspclient.aio
from graspclient import Grasp, GraspClient, GraspError
from refusing_server import RefusingServer
from conftest import running_graspd

from test_client import load_case

GRASP = Grasp(positions=[[1, 0, 0], [-1, 0, 0], [0, 1, 0]],
              normals=[[-1, 0, 0], [1, 0, 0], [0, -1, 0]], friction=0.5, torsional_friction=1.0)


def test_a_solve_refused_at_capacity_is_sent_again_until_answered():
    with RefusingServer(refusals=2) as server, GraspClient(server.address) as client:
        assert client.solve(GRASP, [0, 0, -1]).status == "OPTIMAL"
        assert server.attempts["Solve"] == 3


def test_a_batch_refused_at_capacity_is_sent_again_until_answered():
    with RefusingServer(refusals=3) as server, GraspClient(server.address) as client:
        answers = client.solve_many([GRASP] * 3, [0, 0, -1])
        assert [a.status for a in answers] == ["OPTIMAL"] * 3
        assert server.attempts["SolveBatch"] == 4


def test_retries_stop_after_the_fifth_attempt_with_the_refusal():
    with RefusingServer(refusals=100) as server, GraspClient(server.address) as client:
        with pytest.raises(GraspError) as e:
            client.solve(GRASP, [0, 0, -1])
        assert e.value.code == grpc.StatusCode.RESOURCE_EXHAUSTED
        assert "at capacity" in e.value.message
        assert server.attempts["Solve"] == 5


def test_no_retries_when_asked_for_none():
    with RefusingServer(refusals=1) as server, \
            GraspClient(server.address, retries=0) as client:
        with pytest.raises(GraspError) as e:
            client.solve(GRASP, [0, 0, -1])
        assert e.value.code == grpc.StatusCode.RESOURCE_EXHAUSTED
        assert server.attempts["Solve"] == 1


def test_a_refusal_marked_do_not_retry_is_not_sent_again():
    with RefusingServer(refusals=1, final=True) as server, GraspClient(server.address) as client:
        with pytest.raises(GraspError):
            client.solve(GRASP, [0, 0, -1])
        with pytest.raises(GraspError):
            client.solve_many([GRASP], [0, 0, -1])
        assert server.attempts == {"Solve": 1, "SolveBatch": 1}


def test_the_asyncio_client_retries_as_the_blocking_one():
    async def main(address):
        async with graspclient.aio.GraspClient(address) as client:
            return (await client.solve(GRASP, [0, 0, -1])).status

    with RefusingServer(refusals=2) as server:
        assert asyncio.run(main(server.address)) == "OPTIMAL"
        assert server.attempts["Solve"] == 3


@pytest.mark.parametrize("retries", [-1, 5, 1.0, True, "2"])
def test_retries_must_be_an_integer_from_0_to_4(retries):
    with pytest.raises(ValueError, match="retries must be an integer from 0 to 4"):
        GraspClient("127.0.0.1:1", retries=retries)


# graspd marks a refusal that would fail again; the client, retrying
# RESOURCE_EXHAUSTED, sends each once (before the mark, five times each).
def test_graspd_refusals_that_would_fail_again_are_sent_once():
    grasp, force, torque, _ = load_case("paper_gravity_margin20.json")
    long_flow = {"coldStart": True, "method": "GRADIENT_FLOW", "maxIterations": 1000000}
    with running_graspd("--max-batch-items=2", "--max-solve-seconds=0.05") as server, \
            GraspClient(server.address, batch_limit=3) as client:
        with pytest.raises(GraspError) as e:
            client.solve_many([grasp] * 3, force, [torque] * 3)
        assert "--max-batch-items" in e.value.message
        with pytest.raises(GraspError) as e:
            client.solve(grasp, force, torque, options=long_flow)
        assert "--max-solve-seconds" in e.value.message
        for rpc in ("SolveBatch", "Solve"):
            assert server.metric("graspd_requests_total", rpc=rpc,
                                 code="RESOURCE_EXHAUSTED") == 1, server.log()
