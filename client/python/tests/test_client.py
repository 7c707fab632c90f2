"""graspclient against a real graspd."""

import json
import os
import subprocess

import grpc
import numpy as np
import pytest

from graspclient import Grasp, GraspClient, GraspError, Iteration, Solution

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "..", "..", "..", "tests", "data")
PAPER_CASES = ["paper_gravity_margin0.json", "paper_gravity_margin20.json",
               "paper_wrench_margin20.json"]


def load_case(name):
    with open(os.path.join(DATA, name)) as f:
        req = json.load(f)
    v = lambda d: [d.get("x", 0.0), d.get("y", 0.0), d.get("z", 0.0)]
    contacts = req["grasp"]["contacts"]
    grasp = Grasp(positions=[v(c["position"]) for c in contacts],
                  normals=[v(c["normal"]) for c in contacts],
                  tangents=[v(c["tangent"]) for c in contacts],
                  bitangents=[v(c["bitangent"]) for c in contacts],
                  friction=[c["friction"] for c in contacts],
                  torsional_friction=[c["torsionalFriction"] for c in contacts])
    return grasp, v(req["wrench"]["force"]), v(req["wrench"].get("torque", {})), req["options"]


@pytest.mark.parametrize("case", PAPER_CASES)
def test_paper_cases_match_the_cpp_client(graspd, graspctl, case):
    grasp, force, torque, options = load_case(case)
    options = dict(options, coldStart=True)
    options.pop("method")
    with GraspClient(graspd) as client:
        ours = client.solve(grasp, force, torque, options=options)
    out = subprocess.run([graspctl, "solve", "--server", graspd, "--json", "--request",
                          os.path.join(DATA, case)], check=True, capture_output=True, text=True)
    theirs = json.loads(out.stdout)
    assert ours.status == "OPTIMAL" == theirs["status"]
    expected = np.array([[f["tangent"], f["bitangent"], f["normal"], f["torsion"]]
                         for f in theirs["forces"]])
    assert ours.forces.shape == (4, 4)
    np.testing.assert_allclose(ours.forces, expected, rtol=1e-9, atol=1e-12)
    assert ours.initial_iterations == theirs["initial"]["iterations"]
    assert ours.margins.min() == pytest.approx(ours.min_margin)


def test_paper_initial_values_count(graspd):
    grasp, force, torque, options = load_case("paper_gravity_margin0.json")
    with GraspClient(graspd) as client:
        s = client.solve(grasp, force, torque, options=dict(options, method="initial_only"))
    assert s.initial_iterations == 65
    assert s.initializer == "PAPER_ITERATION"


def test_errors_are_exceptions_with_code_and_message(graspd):
    grasp, force, torque, _ = load_case("paper_gravity_margin0.json")
    grasp.friction = [0.5, 0.5, -1.0, 0.5]
    with GraspClient(graspd) as client:
        with pytest.raises(GraspError) as e:
            client.solve(grasp, force, torque)
        assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
        assert "contact 2: friction" in e.value.message
        good, force, torque, _ = load_case("paper_gravity_margin0.json")
        with pytest.raises(GraspError) as e:
            client.solve(good, force, torque, options={"initialMargin": 0.99})
        assert e.value.code == grpc.StatusCode.FAILED_PRECONDITION
        assert "MARGIN_UNREACHABLE" in e.value.message
    with GraspClient("127.0.0.1:1", timeout=2.0) as client:
        with pytest.raises(GraspError) as e:
            client.solve(good, force, torque)
        assert e.value.code == grpc.StatusCode.UNAVAILABLE


def test_bad_arrays_are_caught_before_sending():
    with pytest.raises(ValueError, match="normals"):
        Grasp(positions=np.zeros((3, 3)), normals=np.zeros((2, 3)), friction=0.5).to_proto()
    with pytest.raises(ValueError, match="model"):
        Grasp(positions=np.ones((2, 3)), normals=np.ones((2, 3)), friction=0.5, model="sticky").to_proto()


def test_stream_iterations(graspd):
    grasp, force, torque, options = load_case("paper_gravity_margin0.json")
    with GraspClient(graspd) as client:
        events = list(client.stream_iterations(
            grasp, force, torque, options=dict(options, method="gradient_flow", coldStart=True,
                                               traceEvery=5)))
    iterations = [e for e in events if isinstance(e, Iteration)]
    assert isinstance(events[-1], Solution)
    assert [e.phase for e in iterations].count("INITIAL") == 13  # 5, 10, ..., 65
    assert [e.phase for e in iterations].count("OPTIMIZE") == 60
    assert iterations[0].forces.shape == (4, 4)


def test_health(graspd):
    with GraspClient(graspd) as client:
        assert client.health() == "SERVING"
        assert client.health("grasp.v1.GraspForceOptimizer") == "SERVING"


def test_planner_trajectory_is_warm_started(graspd):
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        "planner", os.path.join(HERE, "..", "examples", "planner.py"))
    planner = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(planner)
    import io
    out = io.StringIO()
    results = planner.run(graspd, 12, grasp_id="pytest-trajectory", out=out)
    assert not results[0].warm_started
    assert all(r.warm_started for r in results[1:]), out.getvalue()
    assert all(r.min_margin >= 0.1 - 1e-12 for r in results)
    cold = results[0].iterations
    assert np.mean([r.iterations for r in results[1:]]) < cold
    assert len(out.getvalue().splitlines()) == 12


def test_no_physical_defaults_are_invented():
    with pytest.raises(TypeError):
        Grasp(positions=np.ones((3, 3)), normals=np.ones((3, 3)))  # no friction
    with pytest.raises(ValueError, match="torsional_friction is required"):
        Grasp(positions=np.ones((3, 3)), normals=np.ones((3, 3)), friction=0.5).to_proto()
    hard = Grasp(positions=np.ones((3, 3)), normals=np.ones((3, 3)), friction=0.5, model="hard")
    assert hard.to_proto().contacts[0].torsional_friction == 0.0


def test_an_unsafe_ending_is_not_safe(graspd):
    grasp, force, torque, options = load_case("paper_gravity_margin0.json")
    with GraspClient(graspd) as client:
        s = client.solve(grasp, force, torque,
                         options=dict(options, method="gradient_flow", coldStart=True))
    assert s.status == "CONE_VIOLATED"
    assert not s.safe
    assert s.forces.shape == (4, 4)  # the paper's experiment is still returned
    assert s.friction_convention == "PAPER"


def test_object_frame_forces_and_warnings(graspd):
    grasp, force, torque, options = load_case("paper_gravity_margin0.json")
    with GraspClient(graspd) as client:
        s = client.solve(grasp, force, torque, options={"coldStart": True})
        assert s.safe and s.friction_convention == "COULOMB" and s.margin_floor == 0.1
        assert np.allclose(s.object_forces.sum(axis=0) + force, 0.0, atol=1e-9)
        assert s.frames.shape == (4, 3, 3)
        assert s.warnings == []
        outward = Grasp(positions=grasp.positions, normals=-np.asarray(grasp.normals),
                        friction=grasp.friction, torsional_friction=grasp.torsional_friction)
        try:
            w = client.solve(outward, force, torque).warnings
        except GraspError as e:  # outward normals rarely hold anything
            w = [e.message]
        assert any("point away" in x for x in w), w

