"""solve_many (SolveBatch): request building and chunking, and against a real
graspd. The tests that need graspd's SolveBatch skip only while it answers
UNIMPLEMENTED."""

import os
import re
import subprocess
import sys

import grpc
import numpy as np
import pytest

from graspclient import DEFAULT_BATCH_LIMIT, Grasp, GraspClient, GraspError, Solution
from graspclient._proto import pb
from graspclient.client import Quality, batch_requests
from rpc_support import example, skip_if_unimplemented

from test_client import load_case

rank_candidates = example("rank_candidates")

# How Solve reports as an RPC error what SolveBatch reports as an item status.
REFUSALS = {
    grpc.StatusCode.INVALID_ARGUMENT: ("INVALID_INPUT",),
    grpc.StatusCode.FAILED_PRECONDITION: ("INFEASIBLE_WRENCH", "MARGIN_UNREACHABLE", "INITIAL_LIMIT"),
    grpc.StatusCode.INTERNAL: ("INTERNAL_ERROR",),
}


def box_grasps(n, seed=3, contacts=4):
    return rank_candidates.box_candidates(n, contacts, np.random.default_rng(seed), friction=0.5,
                                          torsional_friction=1.0)


def wrench(request):
    f, t = request.wrench.force, request.wrench.torque
    return [f.x, f.y, f.z], [t.x, t.y, t.z]


def test_batches_are_chunked_in_order():
    grasps = box_grasps(7)
    forces = np.arange(21, dtype=float).reshape(7, 3)
    batches = batch_requests(grasps, forces, None, {"reportQuality": True}, 3)
    assert [len(b.requests) for b in batches] == [3, 3, 1]
    items = [r for b in batches for r in b.requests]
    for i, r in enumerate(items):
        assert wrench(r) == (list(forces[i]), [0.0, 0.0, 0.0])
        assert r.grasp == grasps[i].to_proto()
        assert r.options.report_quality
    one = batch_requests(grasps, forces, None, None, DEFAULT_BATCH_LIMIT)
    assert len(one) == 1 and len(one[0].requests) == 7


def test_batches_stay_under_the_byte_limit():
    grasps = box_grasps(50, contacts=9)
    item = batch_requests(grasps[:1], [0, 0, -5], None, None, 10)[0].requests[0].ByteSize()
    limit = 5 * item + 40
    batches = batch_requests(grasps, [0, 0, -5], None, None, 1000, limit)
    assert len(batches) >= 10
    assert all(b.ByteSize() <= limit for b in batches)
    assert [r.grasp for b in batches for r in b.requests] == [g.to_proto() for g in grasps]
    # An item above the limit goes alone (graspd then answers for it).
    assert [len(b.requests) for b in batch_requests(grasps[:3], [0, 0, -5], None, None, 10, 1)] \
        == [1, 1, 1]


def test_batch_arguments_broadcast_and_per_item_options():
    grasps = box_grasps(4)
    # One force for every grasp, torques as lists.
    torques = [[0, 0, i] for i in range(4)]
    items = batch_requests(grasps, [0, 0, -5], torques, None, 10)[0].requests
    assert [wrench(r) for r in items] == [([0, 0, -5], [0, 0, i]) for i in range(4)]
    # One grasp under many wrenches.
    items = batch_requests(grasps[0], [[0, 0, -1], [0, 0, -2]], None, None, 10)[0].requests
    assert len(items) == 2 and all(r.grasp == grasps[0].to_proto() for r in items)
    # Options per item.
    items = batch_requests(grasps, [0, 0, -5], None,
                           [{"marginFloor": 0.1 * i} for i in range(4)], 10)[0].requests
    assert [r.options.margin_floor for r in items] == pytest.approx([0.0, 0.1, 0.2, 0.3])


def test_bad_batch_arguments_are_caught_before_sending():
    grasps = box_grasps(3)
    # No graspd behind this address: each error comes before any call.
    with GraspClient("127.0.0.1:1", timeout=2.0) as client:
        with pytest.raises(ValueError, match=r"forces must have shape \(3, 3\)"):
            client.solve_many(grasps, np.zeros((2, 3)))
        with pytest.raises(ValueError, match="torques"):
            client.solve_many(grasps, [0, 0, -5], torques=np.zeros((3, 2)))
        with pytest.raises(TypeError, match=r"grasps\[1\]"):
            client.solve_many([grasps[0], "box", grasps[2]], [0, 0, -5])
        with pytest.raises(ValueError, match="options"):
            client.solve_many(grasps, [0, 0, -5], options=[None, None])
        with pytest.raises(ValueError, match=r"grasps\[0\]: friction is required"):
            client.solve_many([Grasp(np.eye(3), np.eye(3), friction=None, model="hard")],
                              [0, 0, -5])
        # A malformed candidate is named by its index (it used to be anonymous).
        bad = Grasp(positions=np.zeros((3, 3)), normals=np.zeros((4, 3)), friction=0.5,
                    torsional_friction=1.0)
        with pytest.raises(ValueError, match=r"grasps\[1\]: normals must have shape \(3, 3\)"):
            client.solve_many([grasps[0], bad, grasps[2]], [0, 0, -5])
        with pytest.raises(ValueError, match=r"forces must have shape \(n, 3\)"):
            client.solve_many(grasps[0], np.zeros(7))
        with pytest.raises(ValueError, match="force must have 3 entries"):
            client.solve(grasps[0], [0, -5])
        with pytest.raises(ValueError, match="torque must have 3 entries"):
            client.solve(grasps[0], [0, 0, -5], [[0, 0, 0]])
        # The call itself fails (nothing listens): one GraspError.
        with pytest.raises(GraspError) as e:
            client.solve_many(grasps, [0, 0, -5])
        assert e.value.code == grpc.StatusCode.UNAVAILABLE
    for bad in (0, -1, 2.5):
        with pytest.raises(ValueError, match="batch_limit"):
            GraspClient("127.0.0.1:1", batch_limit=bad)


def test_a_refused_item_without_forces_is_a_solution():
    r = pb.SolveResponse(status=pb.MARGIN_UNREACHABLE, grasp_id="box-7",
                         message="no equilibrium force reaches the safety margin 0.3",
                         quality=pb.GraspQuality(max_margin=0.0625))
    s = Solution.from_proto(r)
    assert (s.status, s.safe, s.grasp_id) == ("MARGIN_UNREACHABLE", False, "box-7")
    assert s.message == r.message and s.quality.max_margin == 0.0625
    assert s.quality.certified is False  # not set on the wire: not certified
    certified = Solution.from_proto(pb.SolveResponse(
        quality=pb.GraspQuality(max_margin=0.5, certified=True))).quality
    assert certified == Quality(0.5, True)
    assert s.forces.shape == (0, 4) and s.object_forces.shape == (0, 3)
    assert s.frames.shape == (0, 3, 3) and s.margins.shape == (0,)
    assert s.warnings == [] and s.margin_floor is None
    assert Solution.from_proto(pb.SolveResponse(status=pb.INVALID_INPUT)).quality is None


def test_infeasible_wrench_items_rank_with_the_rest(graspd):
    # Three frictionless contacts: G has rank 3, so no force balances a
    # sideways pull; with the quality asked for the item still has one (-1,
    # certified), and a planner sorts the whole batch by it.
    line = Grasp(positions=[[10, 0, -20], [-10, 10, -20], [-10, -10, -20]],
                 normals=[[0, 0, 1]] * 3, friction=0.5, model="frictionless")
    grasps = [line] + box_grasps(3)
    forces = [[5, 0, 0]] + [[0, 0, -5]] * 3
    with GraspClient(graspd) as client:
        with skip_if_unimplemented("SolveBatch"):
            batch = client.solve_many(grasps, forces, options={"reportQuality": True})
    assert batch[0].status == "INFEASIBLE_WRENCH" and not batch[0].safe
    assert batch[0].quality.max_margin == -1.0 and batch[0].quality.certified
    ranked = sorted(batch, key=lambda s: s.quality.max_margin, reverse=True)
    assert ranked[-1].quality.max_margin == batch[0].quality.max_margin


def test_mixed_items_in_one_batch_match_solve_one_by_one(graspd):
    paper, force, torque, _ = load_case("paper_gravity_margin0.json")
    bad = load_case("paper_gravity_margin0.json")[0]
    bad.friction = [0.5, 0.5, -1.0, 0.5]
    # Three fingers on the bottom face cannot hold a load pulling upwards.
    below = Grasp(positions=[[10, 0, -20], [-10, 10, -20], [-10, -10, -20]],
                  normals=[[0, 0, 1]] * 3, friction=0.5, torsional_friction=1.0)
    grasps = [paper, bad, below, paper] + box_grasps(6)
    forces = [force, force, [0, 0, 5], force] + [[0, 0, -5]] * 6
    torques = [torque] * 4 + [[0, 0, 0]] * 6
    # The paper's sphere reaches far more than 0.3; most box grasps do not.
    options = {"marginFloor": 0.3, "coldStart": True, "reportQuality": True}
    with GraspClient(graspd) as client:
        with skip_if_unimplemented("SolveBatch"):
            batch = client.solve_many(grasps, forces, torques, options=options)
        assert len(batch) == len(grasps)
        assert batch[0].status == batch[3].status == "OPTIMAL" and batch[0].safe
        assert batch[1].status == "INVALID_INPUT" and "contact 2: friction" in batch[1].message
        assert batch[2].status in ("INFEASIBLE_WRENCH", "MARGIN_UNREACHABLE")
        assert not batch[2].safe and batch[2].forces.shape == (0, 4)
        assert batch[2].quality is not None and batch[2].quality.max_margin < 0
        statuses = {s.status for s in batch}
        assert "MARGIN_UNREACHABLE" in statuses, statuses
        for g, f, t, b in zip(grasps, forces, torques, batch):
            try:
                one = client.solve(g, f, t, options=options)
            except GraspError as e:  # the same refusal, as an RPC error
                assert b.message in e.message, (b.message, e.message)
                assert b.status in REFUSALS[e.code], (b.status, e.code)
                assert b.forces.shape == (0, 4) and not b.safe
                # ... with its answer (from graspd's trailer): the quality too.
                assert e.solution is not None and e.solution.status == b.status
                assert e.solution.message == b.message and not e.solution.safe
                if b.quality is not None:
                    assert e.solution.quality == b.quality
                continue
            assert (b.status, b.safe) == (one.status, one.safe)
            np.testing.assert_allclose(b.forces, one.forces, rtol=1e-9, atol=1e-12)
            assert b.quality.max_margin == pytest.approx(one.quality.max_margin, abs=1e-9)
            assert b.min_margin >= 0.3 - 1e-9


def largest_margin_by_bisection(client, grasp, force, tolerance=2e-5):
    """The largest margin the initial phase reaches, by bisection on
    initialMargin: reachable when the start is found, refused otherwise."""
    def reachable(margin):
        try:
            client.solve(grasp, force, options={"method": "initial_only", "coldStart": True,
                                                "initialMargin": margin})
            return True
        except GraspError as e:
            assert e.code == grpc.StatusCode.FAILED_PRECONDITION, e
            return False
    lo, hi = 0.0, 1.0  # graspd takes initialMargin in [0, 1)
    if not reachable(lo):
        return None
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if reachable(mid) else (lo, mid)
    return 0.5 * (lo + hi)


def test_quality_matches_a_bisection_on_the_margin(graspd):
    grasps = box_grasps(40, seed=11)
    with GraspClient(graspd) as client:
        with skip_if_unimplemented("SolveBatch"):
            batch = client.solve_many(grasps, [0, 0, -5], options={"reportQuality": True})
        assert all(s.quality is not None for s in batch)
        # graspd says which qualities a dual proof certifies: nearly all.
        assert sum(s.quality.certified for s in batch) >= len(batch) - 2
        feasible = [i for i, s in enumerate(batch) if s.quality.max_margin > 1e-3][:8]
        assert len(feasible) >= 3, [s.status for s in batch]
        for i in feasible:
            expected = largest_margin_by_bisection(client, grasps[i], [0, 0, -5])
            assert batch[i].quality.max_margin == pytest.approx(expected, abs=2e-4), i
        for g, s in zip(grasps, batch):
            if s.quality.max_margin < 0:  # no force inside the cones: refused
                assert not s.safe and s.forces.shape == (0, 4), (s.status, s.quality)
                assert largest_margin_by_bisection(client, g, [0, 0, -5]) is None


def test_lists_longer_than_the_limit_go_in_several_calls_in_order(graspd):
    n = DEFAULT_BATCH_LIMIT + 37
    base = box_grasps(1, seed=5)[0]
    grasps = [Grasp(base.positions, base.normals, friction=0.5, torsional_friction=1.0,
                    id=f"chunk-{i}") for i in range(n)]
    loads = np.column_stack([np.zeros(n), np.zeros(n), -np.linspace(1, 10, n)])
    with GraspClient(graspd, timeout=60.0) as client:
        with skip_if_unimplemented("SolveBatch"):
            batch = client.solve_many(grasps, loads)
        assert [s.grasp_id for s in batch] == [g.id for g in grasps]
        # The same grasp under a growing load: forces grow with it.
        safe = [(i, s) for i, s in enumerate(batch) if s.safe]
        for i, s in safe:
            np.testing.assert_allclose(s.object_forces.sum(axis=0), -loads[i], atol=1e-8)
        small = GraspClient(graspd, batch_limit=7)
        try:
            again = small.solve_many(grasps[:30], loads[:30])
        finally:
            small.close()
        assert [s.grasp_id for s in again] == [g.id for g in grasps[:30]]
        assert [s.status for s in again] == [s.status for s in batch[:30]]


def test_box_candidates_touch_the_faces_with_inward_normals():
    grasps = box_grasps(200, seed=2, contacts=5)
    half = rank_candidates.HALF
    for g in grasps:
        p, n = np.asarray(g.positions), np.asarray(g.normals)
        assert p.shape == n.shape == (5, 3)
        assert np.all(np.abs(p) <= half + 1e-12)
        on_face = np.isclose(np.abs(p), half)  # one coordinate on its face
        assert np.all(on_face.sum(axis=1) >= 1)
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
        assert np.all(np.einsum("ij,ij->i", n, -p) > 0)  # towards the centre
        assert g.friction == 0.5 and g.torsional_friction == 1.0
    faces = {tuple(n) for g in grasps for n in np.asarray(g.normals)}
    assert len(faces) == 6


def test_rank_candidates_example(graspd):
    script = os.path.join(os.path.dirname(rank_candidates.__file__), "rank_candidates.py")
    out = subprocess.run([sys.executable, script, "--server", graspd, "--candidates", "1000"],
                         capture_output=True, text=True)
    if out.returncode != 0 and "UNIMPLEMENTED" in out.stderr:
        pytest.skip("this graspd answers SolveBatch with UNIMPLEMENTED: " + out.stderr.strip())
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("1000 candidates: 4 soft fingers"), lines
    assert re.fullmatch(r"solve_many: 1000 candidates in [0-9.]+ s, [0-9]+ candidates/s",
                        lines[-1]), lines[-1]
    # The same candidates (same seed) evaluated here: the printed best is the
    # safe candidate of the largest quality.
    grasps, solutions, _ = rank_candidates.rank(graspd, candidates=1000)
    assert len(solutions) == 1000 and all(s.quality is not None for s in solutions)
    best = rank_candidates.best_candidate(solutions)
    assert best >= 0
    margins = [s.quality.max_margin for s in solutions if s.safe]
    assert solutions[best].quality.max_margin == max(margins)
    assert f"best: candidate {best}, max margin {max(margins):.4f}" in out.stdout
    uncertain = sum(1 for s in solutions if not s.quality.certified)
    assert f"{uncertain} not certified to 1e-4" in out.stdout
    assert sum(1 for s in solutions if s.quality.max_margin < 0) > 0  # some cannot hold it
    assert f"OPTIMAL {sum(s.status == 'OPTIMAL' for s in solutions)}" in out.stdout


def test_a_refused_solve_carries_its_answer_within_the_trailer_bound(graspd):
    # n frictionless contacts on a circle, normals outward: G has rank 2
    # (INFEASIBLE_WRENCH for gravity) and the outward-normals warning lists
    # every contact (~5 bytes each). The warnings travel in the status
    # message and the answer in a trailer, and gRPC's clients refuse more
    # than 8 KiB of metadata in all: graspd cuts the message at 3 KiB and
    # drops the trailer's warnings past 3 KiB, so the call still ends with
    # its own status and answer. (770 contacts, ~4 KB of each, came back as
    # RESOURCE_EXHAUSTED "received initial metadata size exceeds limit".)
    with GraspClient(graspd, timeout=60) as client:
        for n in (300, 600, 770, 1024):
            a = np.linspace(0, 2 * np.pi, n, endpoint=False)
            d = np.stack([np.cos(a), np.sin(a), 0 * a], axis=1)
            circle = Grasp(positions=30 * d, normals=d, friction=0.5, model="frictionless")
            with pytest.raises(GraspError) as e:
                client.solve(circle, [0, 0, -5], options={"reportQuality": True})
            assert e.value.code == grpc.StatusCode.FAILED_PRECONDITION, (n, e.value)
            assert len(e.value.message) <= 3072
            assert e.value.solution.status == "INFEASIBLE_WRENCH"
            assert e.value.solution.quality == Quality(-1.0, True)
            if n == 300:  # small enough to keep its warnings
                assert any("point away" in w for w in e.value.solution.warnings)
        # In a batch the same item keeps its warnings (no metadata there).
        with skip_if_unimplemented("SolveBatch"):
            [item] = client.solve_many([circle], [0, 0, -5], options={"reportQuality": True})
        assert item.status == "INFEASIBLE_WRENCH" and len(" ".join(item.warnings)) > 4096
