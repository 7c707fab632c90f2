"""graspclient.wire: solve_many's requests encoded with numpy are the bytes
protobuf writes for the same items, chunked alike, refused alike; and the
Solutions solve_many reads lazily hold what the eager decode reads."""

import dataclasses
import math

import numpy as np
import pytest

from graspclient import Grasp, GraspClient, Solution
from graspclient._proto import pb
from graspclient.client import batch_requests, encoded_batches
from graspclient.wire import varint
from rpc_support import skip_if_unimplemented

from test_batch import box_grasps
from test_client import load_case

IDS = ["", "mug", "grïff-手-🖐", "x" * 200, "é" * 100]  # 200 bytes: a two-byte length


def random_values(rng, shape, special):
    """Floats with zeros, negative zeros, negatives and, when special, NaN
    and infinities among them: what protobuf drops and what it keeps."""
    values = rng.normal(scale=30.0, size=shape)
    pick = rng.random(shape)
    values[pick < 0.15] = 0.0
    values[(pick >= 0.15) & (pick < 0.2)] = -0.0
    if special:
        values[(pick >= 0.2) & (pick < 0.23)] = np.nan
        values[(pick >= 0.23) & (pick < 0.25)] = -np.inf
    return values


def per_contact(rng, k, special):
    """A scalar for every contact or one value each, as Grasp takes them."""
    if rng.random() < 0.5:
        return float(random_values(rng, (), special))
    return random_values(rng, (k,), special) if rng.random() < 0.7 else list(
        random_values(rng, (k,), special))


def random_grasp(rng, special=False):
    k = int(rng.integers(3, 9))
    models = ["soft", "hard", "frictionless"]
    choice = rng.random()
    if choice < 0.4:
        model = models[int(rng.integers(0, 3))]
    else:
        model = [models[i] for i in rng.integers(0, 3, size=k)]
    soft = model == "soft" or (not isinstance(model, str) and "soft" in model)
    options = {}
    if soft or rng.random() < 0.5:
        options["torsional_friction"] = per_contact(rng, k, special)
    if rng.random() < 0.5:
        options["max_normal_force"] = per_contact(rng, k, special)
    if rng.random() < 0.4:
        options["tangents"] = random_values(rng, (k, 3), special)
    if rng.random() < 0.4:
        options["bitangents"] = random_values(rng, (k, 3), special).tolist()
    positions = random_values(rng, (k, 3), special)
    return Grasp(positions=positions if rng.random() < 0.7 else positions.tolist(),
                 normals=random_values(rng, (k, 3), special),
                 friction=per_contact(rng, k, special), model=model,
                 id=IDS[int(rng.integers(0, len(IDS)))], **options)


def random_items(rng, n, special=False):
    grasps = [random_grasp(rng, special) for _ in range(n)]
    forces = random_values(rng, (n, 3), special) if rng.random() < 0.7 else [0.0, 0.0, -5.0]
    torques = None if rng.random() < 0.3 else random_values(rng, (n, 3), special)
    shared = pb.SolveOptions(report_quality=True, margin_floor=0.0)
    options = [None, {"reportQuality": True, "marginFloor": 0.2}, "per item"][int(rng.integers(0, 3))]
    if options == "per item":
        options = [[None, {"method": "gradient_flow", "step": 0.5}, shared,
                    {"coldStart": True, "initialMargin": 0.0}][i % 4] for i in range(n)]
        options[-1] = {"method": "initial_only", "contactWeights": [
            {"force": [1, 2, 3, 4], "barrier": [1e-3] * 4}]}
    return grasps, forces, torques, options


def serialized(batches):
    return [b.SerializeToString() for b in batches]


@pytest.mark.parametrize("seed", range(12))
def test_the_bytes_are_protobufs(seed):
    rng = np.random.default_rng(seed)
    special = seed % 3 == 2
    grasps, forces, torques, options = random_items(rng, int(rng.integers(1, 40)), special)
    expected = batch_requests(grasps, forces, torques, options, 1000)
    encoded = encoded_batches(grasps, forces, torques, options, 1000)
    assert [b.data for b in encoded] == serialized(expected)
    assert [b.items for b in encoded] == [len(b.requests) for b in expected]
    for batch, message in zip(encoded, expected):
        parsed = pb.SolveBatchRequest.FromString(batch.data)
        if special:  # NaN is not equal to itself: compare what parsing kept
            assert parsed.SerializeToString() == message.SerializeToString()
        else:
            assert parsed == message


def test_every_optional_field_and_long_lengths():
    # All doubles non-zero with both tangents: 145-byte contacts (a
    # two-byte length); a grasp of 600 contacts: three-byte lengths.
    k = 600
    rng = np.random.default_rng(4)
    full = Grasp(positions=rng.uniform(1, 2, (k, 3)), normals=rng.uniform(1, 2, (k, 3)),
                 tangents=rng.uniform(1, 2, (k, 3)), bitangents=rng.uniform(1, 2, (k, 3)),
                 friction=0.5, torsional_friction=rng.uniform(1, 2, k), max_normal_force=7.0,
                 model=["soft", "hard", "frictionless"] * (k // 3), id="α" * 300)
    bare = Grasp(positions=np.zeros((3, 3)), normals=np.zeros((3, 3)), friction=0.0,
                 model="hard")
    empty = Grasp(positions=np.zeros((0, 3)), normals=np.zeros((0, 3)), friction=0.5,
                  torsional_friction=1.0)
    grasps = [full, bare, empty, full]
    expected = batch_requests(grasps, np.zeros((4, 3)), None, None, 1000)
    encoded = encoded_batches(grasps, np.zeros((4, 3)), None, None, 1000)
    assert [b.data for b in encoded] == serialized(expected)
    assert len(expected[0].requests[0].grasp.contacts[0].SerializeToString()) == 145


@pytest.mark.parametrize("frames", [(), ("tangents",), ("bitangents",),
                                    ("tangents", "bitangents")])
def test_every_contact_layout(frames):
    # The Contact record leaves room for the frame vectors some grasp has.
    rng = np.random.default_rng(5)
    grasps = box_grasps(6)
    for g in grasps[::2]:
        for name in frames:
            setattr(g, name, rng.normal(size=(len(g), 3)))
    expected = batch_requests(grasps, [0, 0, -5], None, None, 10)
    assert [b.data for b in encoded_batches(grasps, [0, 0, -5], None, None, 10)] \
        == serialized(expected)


def test_an_id_given_as_utf8_bytes():
    grasp = box_grasps(1)[0]
    grasp.id = "grïff".encode()
    assert encoded_batches(grasp, [0, 0, -5], None, None, 10)[0].data == \
        batch_requests(grasp, [0, 0, -5], None, None, 10)[0].SerializeToString()


def test_one_grasp_under_many_wrenches():
    grasp = box_grasps(1)[0]
    forces = [[0, 0, -1], [0, 0, 0], [1, 2, 3]]
    encoded = encoded_batches(grasp, forces, None, {"reportQuality": True}, 10)
    assert [b.data for b in encoded] == serialized(
        batch_requests(grasp, forces, None, {"reportQuality": True}, 10))


@pytest.mark.parametrize("limit,bytes_limit", [(1, 10**9), (3, 10**9), (7, 10**9), (1000, 1),
                                               (1000, 2000), (5, 3000), (1000, 12000)])
def test_chunks_are_the_same(limit, bytes_limit):
    grasps, forces, torques, options = random_items(np.random.default_rng(7), 60)
    expected = batch_requests(grasps, forces, torques, options, limit, bytes_limit)
    encoded = encoded_batches(grasps, forces, torques, options, limit, bytes_limit)
    assert [b.items for b in encoded] == [len(b.requests) for b in expected]
    assert [b.data for b in encoded] == serialized(expected)
    assert len(encoded) > 1


BAD = [
    (ValueError, lambda g: [Grasp(np.zeros((3, 3)), np.zeros((2, 3)), friction=0.5)]),
    (ValueError, lambda g: [Grasp(np.zeros((3, 2)), np.zeros((3, 3)), friction=0.5)]),
    (ValueError, lambda g: [Grasp(np.zeros((3, 3)), np.zeros((3, 3)), friction=0.5,
                                  torsional_friction=1.0, tangents=np.zeros((2, 3)))]),
    (ValueError, lambda g: [Grasp(np.zeros((3, 3)), np.zeros((3, 3)), friction=0.5,
                                  torsional_friction=1.0, bitangents=np.zeros(3))]),
    (ValueError, lambda g: [Grasp(np.eye(3), np.eye(3), friction=None, model="hard")]),
    (ValueError, lambda g: [Grasp(np.eye(3), np.eye(3), friction=[0.5, 0.5], model="hard")]),
    (ValueError, lambda g: [g[0], Grasp(np.eye(3), np.eye(3), friction=0.5)]),
    (ValueError, lambda g: [Grasp(np.eye(3), np.eye(3), friction=0.5, model=["hard"] * 2)]),
    (ValueError, lambda g: [Grasp(np.eye(3), np.eye(3), friction=0.5, model="sticky")]),
    (ValueError, lambda g: [Grasp(np.eye(3), np.eye(3), friction=0.5,
                                  model=["hard", "soft", "sticky"], torsional_friction=1.0)]),
    (ValueError, lambda g: [Grasp(np.eye(3), np.eye(3), friction=0.5, model="hard",
                                  torsional_friction=[1, 2])]),
    (ValueError, lambda g: [Grasp(np.eye(3), np.eye(3), friction=0.5, model="hard",
                                  max_normal_force=np.ones((3, 1)))]),
    (TypeError, lambda g: [g[0], "box"]),
    (TypeError, lambda g: [Grasp(g[0].positions, g[0].normals, friction=0.5,
                                 torsional_friction=1.0, id=None)]),
    (TypeError, lambda g: [Grasp(g[0].positions, g[0].normals, friction=0.5,
                                 torsional_friction=1.0, id=7)]),
    (ValueError, lambda g: [Grasp(g[0].positions, g[0].normals, friction=0.5,
                                  torsional_friction=1.0, id="\ud800")]),
]


@pytest.mark.parametrize("case", range(len(BAD)))
def test_errors_are_unchanged(case):
    error, grasps = BAD[case]
    grasps = grasps(box_grasps(2))
    with pytest.raises(error) as expected:
        batch_requests(grasps, [0, 0, -5], None, None, 10)
    with pytest.raises(error) as got:
        encoded_batches(grasps, [0, 0, -5], None, None, 10)
    assert str(got.value) == str(expected.value)


@pytest.mark.parametrize("arguments", [
    dict(forces=np.zeros((3, 3))), dict(forces=[0, 0, -5], torques=np.zeros((2, 2))),
    dict(forces=[0, 0, -5], options=[None]), dict(forces=[0, 0, -5], options={"bogus": 1}),
    dict(forces=[0, 0, -5], options={"method": "fastest"}), dict(forces=[0, 0, -5], limit=0)])
def test_argument_errors_are_unchanged(arguments):
    grasps = box_grasps(2)
    arguments = dict(arguments)
    limit = arguments.pop("limit", 10)
    call = {"torques": None, "options": None, **arguments}
    with pytest.raises(Exception) as expected:
        batch_requests(grasps, call["forces"], call["torques"], call["options"], limit)
    with pytest.raises(type(expected.value)) as got:
        encoded_batches(grasps, call["forces"], call["torques"], call["options"], limit)
    assert str(got.value) == str(expected.value)


@pytest.mark.parametrize("value", [1, 127, 128, 300, 16383, 16384, 2**21, 2**31 - 1, 2**35,
                                   2**64 - 1])
def test_varints_are_protobufs(value):
    # TraceEvent.call_id is field 2, a uint64: key 0x10.
    assert b"\x10" + varint(value) == pb.TraceEvent(call_id=value).SerializeToString()
    assert varint(0) == b"\x00"


def arrays_from(r):
    """The answer's arrays read straight from the message."""
    vec = lambda v: [v.x, v.y, v.z]
    return dict(
        forces=np.array([[f.tangent, f.bitangent, f.normal, f.torsion] for f in r.forces]
                        ).reshape(-1, 4),
        margins=np.array([f.margin for f in r.forces]).reshape(-1),
        object_forces=np.array([vec(f.force) for f in r.forces]).reshape(-1, 3),
        object_moments=np.array([vec(f.moment) for f in r.forces]).reshape(-1, 3),
        initial_forces=np.array([[f.tangent, f.bitangent, f.normal, f.torsion]
                                 for f in r.initial.forces]).reshape(-1, 4),
        frames=np.array([[vec(f.tangent), vec(f.bitangent), vec(f.normal)] for f in r.frames]
                        ).reshape(-1, 3, 3))


def test_lazy_solutions_hold_what_the_eager_decode_reads(graspd):
    paper, force, torque, _ = load_case("paper_gravity_margin0.json")
    grasps = [paper] * 3 + box_grasps(12, seed=21)
    options = [{"method": "gradient_flow", "coldStart": True, "frictionConvention": "PAPER"},
               {"method": "initial_only"}, {"initialMargin": 0.99}] + \
        [{"reportQuality": True, "coldStart": True}] * 12
    forces = [force] * 3 + [[0, 0, -5]] * 12
    with GraspClient(graspd) as client, skip_if_unimplemented("SolveBatch"):
        lazy = client.solve_many(grasps, forces, options=options)
    statuses = {s.status for s in lazy}
    assert {"CONE_VIOLATED", "OPTIMAL", "MARGIN_UNREACHABLE"} <= statuses, statuses
    assert lazy[0].raw.violations  # the flow's violations are read lazily too
    names = [f.name for f in dataclasses.fields(Solution)]
    arrays = set(arrays_from(lazy[0].raw)) | {"violations", "warnings", "initializer"}
    for s in lazy:
        assert not arrays & set(vars(s)), "arrays decoded before first access"
        eager = Solution.from_proto(s.raw)
        for name in names:
            got, expected = getattr(s, name), getattr(eager, name)
            assert type(got) is type(expected), name
            if isinstance(expected, np.ndarray):
                assert got.shape == expected.shape and got.dtype == expected.dtype, name
                np.testing.assert_array_equal(got, expected, err_msg=name)
            elif isinstance(expected, float) and math.isnan(expected):
                assert math.isnan(got), name
            else:
                assert got == expected, name
        for name, expected in arrays_from(s.raw).items():
            np.testing.assert_array_equal(getattr(s, name), expected, err_msg=name)
        assert getattr(s, "forces") is s.forces  # decoded once, then kept
        np.testing.assert_array_equal(s.normal_forces, s.forces[:, 2])
        assert s.safe == (s.status in ("OPTIMAL", "ITERATION_LIMIT"))
    # The dataclass's own functions see every field of a lazy Solution.
    fresh = Solution.lazy(lazy[0].raw)
    copied = dataclasses.replace(fresh, status="X")
    np.testing.assert_array_equal(copied.frames, lazy[0].frames)
    assert dataclasses.asdict(Solution.lazy(lazy[0].raw))["violations"] == lazy[0].violations
    with pytest.raises(AttributeError):
        fresh.no_such_field
