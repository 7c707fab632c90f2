"""Grasp-id affinity over three real graspd replicas, and what losing one costs.

Each id follows a trajectory (the wrench turns a little every step). With
affinity every step after the first is warm-started on the id's replica.
Killing a replica (SIGKILL: a crash, not a drain) moves only the ids it held;
each pays one cold start on its next replica, and every answer stays the
cold-start optimum computed by a reference replica without a cache.
"""

import math
import signal

import grpc
import numpy as np
import pytest

from conftest import running_graspd
from graspclient import AffinityClient, GraspClient, GraspError
from test_client import load_case

IDS = [f"part-{i:03d}" for i in range(45)]


def wrench(step, i):
    """Gravity on the paper's object plus a small force turning with the step."""
    angle = 0.15 * step + 0.4 * i
    return [0.8 * math.cos(angle), 0.8 * math.sin(angle), -10.0], [0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def replicas():
    with running_graspd() as a, running_graspd() as b, running_graspd() as c, \
            running_graspd("--cache-capacity=0") as reference:
        yield [a, b, c], reference


def solve_all(client, grasp, options, step):
    out = {}
    for i, grasp_id in enumerate(IDS):
        grasp.id = grasp_id
        force, torque = wrench(step, i)
        out[grasp_id] = client.solve(grasp, force, torque, options=options)
    return out


def check_against_reference(reference, grasp, options, step, solutions):
    with GraspClient(reference.address) as ref:
        for i, grasp_id in enumerate(IDS):
            grasp.id = grasp_id
            force, torque = wrench(step, i)
            cold = ref.solve(grasp, force, torque, options=options)
            s = solutions[grasp_id]
            assert not cold.warm_started
            assert s.status == "OPTIMAL" == cold.status, (grasp_id, s.message)
            scale = np.abs(cold.forces).max()
            np.testing.assert_allclose(s.forces, cold.forces, rtol=0, atol=1e-6 * scale,
                                       err_msg=f"{grasp_id} at step {step}")
            assert s.cost == pytest.approx(cold.cost, rel=1e-8)


def test_each_id_stays_on_one_replica_and_a_loss_costs_only_warm_starts(replicas):
    servers, reference = replicas
    grasp, _, _, options = load_case("paper_gravity_margin20.json")
    addresses = [s.address for s in servers]
    with AffinityClient(addresses, retry_after=60.0) as client:
        home = {i: client.replica_for(i) for i in IDS}
        held = {a: [i for i in IDS if home[i] == a] for a in addresses}
        # Rendezvous hashing spreads 45 ids over 3 replicas, none empty.
        assert all(len(ids) >= 5 for ids in held.values()), {a: len(v) for a, v in held.items()}

        first = solve_all(client, grasp, options, step=0)
        assert not any(s.warm_started for s in first.values())
        second = solve_all(client, grasp, options, step=1)
        assert all(s.warm_started for s in second.values())  # affinity: the same replica
        check_against_reference(reference, grasp, options, 1, second)

        lost = servers[1]
        lost.stopped_by_test = True
        lost.proc.send_signal(signal.SIGKILL)
        lost.proc.wait(timeout=10)
        moved = set(held[lost.address])

        third = solve_all(client, grasp, options, step=2)
        cold = {i for i, s in third.items() if not s.warm_started}
        assert cold == moved  # exactly the lost replica's ids pay a cold start
        for i in IDS:
            expected = home[i] if i not in moved else client.ranking(i)[1]
            if expected == lost.address:
                expected = client.ranking(i)[2]
            assert client.replica_for(i) == expected
        check_against_reference(reference, grasp, options, 2, third)

        fourth = solve_all(client, grasp, options, step=3)
        assert all(s.warm_started for s in fourth.values())  # re-homed, warm again
        check_against_reference(reference, grasp, options, 3, fourth)

        warm_iterations = np.median([s.iterations for i, s in third.items() if i not in moved])
        cold_iterations = np.median([third[i].iterations for i in moved])
        print(f"\naffinity: {len(IDS)} ids on 3 replicas {[len(v) for v in held.values()]}; "
              f"lost one: {len(moved)} ids moved ({len(moved) / len(IDS):.0%}), each one cold "
              f"start; Newton iterations median warm {warm_iterations:.0f}, cold "
              f"{cold_iterations:.0f} (cold includes {np.median([third[i].initial_iterations for i in moved]):.0f} "
              f"initial-value steps)")


def test_all_replicas_lost_is_unavailable_with_every_address():
    with running_graspd() as a:
        address = a.address
    grasp, force, torque, options = load_case("paper_gravity_margin20.json")
    grasp.id = "nowhere"
    with AffinityClient([address], timeout=2.0) as client:
        with pytest.raises(GraspError) as error:
            client.solve(grasp, force, torque, options=options)
    assert error.value.code == grpc.StatusCode.UNAVAILABLE
    assert address in error.value.message and "no graspd replica reachable" in error.value.message


def test_streams_follow_the_id_and_fail_over_before_the_first_event(replicas):
    servers, _ = replicas
    grasp, force, torque, options = load_case("paper_gravity_margin20.json")
    live = [s.address for s in servers if s.proc.poll() is None]
    with running_graspd() as doomed:
        addresses = live + [doomed.address]
        # An id whose first choice is the replica about to stop.
        with AffinityClient(addresses) as probe:
            grasp.id = next(f"stream-{i}" for i in range(1000)
                            if probe.ranking(f"stream-{i}")[0] == doomed.address)
    with AffinityClient(addresses) as client:
        events = list(client.stream_iterations(grasp, force, torque, options=options))
        assert client.replica_for(grasp.id) == client.ranking(grasp.id)[1]
    assert events and events[-1].status == "OPTIMAL"
    assert all(e.phase in ("INITIAL", "OPTIMIZE") for e in events[:-1])


def test_bad_requests_are_not_retried_elsewhere(replicas):
    servers, _ = replicas
    grasp, force, torque, _ = load_case("paper_gravity_margin20.json")
    grasp.id = "bad"
    with AffinityClient([s.address for s in servers if s.proc.poll() is None]) as client:
        with pytest.raises(GraspError) as error:
            client.solve(grasp, force, torque, options={"maxIterations": -1})
    assert error.value.code == grpc.StatusCode.INVALID_ARGUMENT


def test_needs_an_address():
    with pytest.raises(ValueError):
        AffinityClient([])
