"""The client: grasps from arrays, solves over gRPC, numpy arrays back."""

from __future__ import annotations

import contextlib
import dataclasses
import json
from typing import Dict, Iterable, Iterator, List, NamedTuple, Optional, Sequence, Tuple, Union

import grpc
import numpy as np
from google.protobuf import json_format

from graspclient import wire
from graspclient._proto import health_pb2, health_pb2_grpc, pb, pb_grpc
from graspclient.wire import ContactArrays

ArrayLike = Union[Sequence[float], Sequence[Sequence[float]], np.ndarray]

_MODELS = {
    "soft": pb.SOFT_FINGER,
    "hard": pb.HARD_FINGER,
    "frictionless": pb.FRICTIONLESS,
}
_METHODS = {
    "newton": pb.NEWTON,
    "gradient_flow": pb.GRADIENT_FLOW,
    "initial_only": pb.INITIAL_ONLY,
}


# The trailer in which graspd returns a refused Solve's answer (a serialized
# SolveResponse without frames, timings or initial values).
REFUSED_ANSWER_KEY = "grasp-response-bin"


class GraspError(Exception):
    """A failed call: the gRPC status code and the server's message. A
    refused solve (INVALID_INPUT, INFEASIBLE_WRENCH, MARGIN_UNREACHABLE, ...)
    also has .solution: its answer as a Solution (status, message, quality
    when asked for, min_margin, warnings; no forces), else None."""

    def __init__(self, code: grpc.StatusCode, message: str,
                 solution: Optional["Solution"] = None):
        super().__init__(f"{code.name}: {message}")
        self.code = code
        self.message = message
        self.solution = solution

    @classmethod
    def from_rpc(cls, error: grpc.RpcError) -> "GraspError":
        """The error of a failed call, with the refused answer graspd sent."""
        solution = None
        trailers = getattr(error, "trailing_metadata", None)
        for key, value in (trailers() if callable(trailers) else None) or ():
            if key == REFUSED_ANSWER_KEY and isinstance(value, bytes):
                try:
                    solution = Solution.from_proto(pb.SolveResponse.FromString(value))
                except Exception:  # a trailer that does not parse is no answer
                    solution = None
        return cls(error.code(), error.details(), solution)


def _per_contact(value, k: int, name: str) -> Union[float, np.ndarray]:
    """A (k,) array, or a float for every contact (cheaper to check and to
    send)."""
    if type(value) is float:
        return value
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return float(arr)
    if arr.shape != (k,):
        raise ValueError(f"{name} must be a scalar or have {k} entries, got shape {arr.shape}")
    return arr


def _vectors(value, k: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (k, 3):
        # positions set k (their length); the others must match them
        expected = "(k, 3)" if name == "positions" else f"({k}, 3), as positions"
        raise ValueError(f"{name} must have shape {expected}, one row per contact; "
                         f"got {arr.shape}")
    return arr


def _vector3(value, name: str) -> List[float]:
    """A 3-vector of floats, or a ValueError naming the argument."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have 3 entries (x, y, z), got shape {arr.shape}")
    return arr.tolist()


@dataclasses.dataclass
class Grasp:
    """k contacts on an object, in the object frame.

    positions, normals: (k, 3) arrays (normals point into the object).
    friction: Coulomb's mu (|f_t| <= mu f3) unless the request's options set
        frictionConvention "PAPER"; required, a scalar or a (k,) array.
    torsional_friction: soft fingers only, required for them: a length
        (gamma, |f4| <= gamma f3) under Coulomb, mu_t under "PAPER".
    max_normal_force: scalars or (k,) arrays (0: no limit).
    model: "soft", "hard" or "frictionless", or one per contact.
    tangents, bitangents: optional (k, 3) frames (built by graspd if absent).
    id: the grasp's identity across calls, for warm starts ("" = none).
    """

    positions: ArrayLike
    normals: ArrayLike
    friction: Union[float, ArrayLike]
    torsional_friction: Optional[Union[float, ArrayLike]] = None
    model: Union[str, Sequence[str]] = "soft"
    tangents: Optional[ArrayLike] = None
    bitangents: Optional[ArrayLike] = None
    max_normal_force: Union[float, ArrayLike] = 0.0
    id: str = ""

    def __len__(self) -> int:
        return int(np.asarray(self.positions).shape[0])

    def contacts(self) -> ContactArrays:
        """The contacts as checked arrays, or the ValueError that says what is
        wrong; what to_proto and solve_many's encoder both send."""
        k = len(self)
        positions = _vectors(self.positions, k, "positions")
        normals = _vectors(self.normals, k, "normals")
        tangents = None if self.tangents is None else _vectors(self.tangents, k, "tangents")
        bitangents = None if self.bitangents is None else _vectors(self.bitangents, k, "bitangents")
        if self.friction is None:
            raise ValueError("friction is required (Coulomb's mu per contact)")
        friction = _per_contact(self.friction, k, "friction")
        models = [self.model] * k if isinstance(self.model, str) else list(self.model)
        if len(models) != k:
            raise ValueError(f"model must be one string or {k} strings")
        if self.torsional_friction is None:
            if "soft" in models:
                raise ValueError("torsional_friction is required for soft fingers "
                                 "(a length under Coulomb's convention)")
            torsion = 0.0
        else:
            torsion = _per_contact(self.torsional_friction, k, "torsional_friction")
        fmax = _per_contact(self.max_normal_force, k, "max_normal_force")
        return ContactArrays(positions, normals, tangents, bitangents, _model_numbers(models),
                             friction, torsion, fmax)

    def to_proto(self, out: Optional["pb.Grasp"] = None) -> "pb.Grasp":
        """The grasp.v1.Grasp message; filled into `out` (returned) when given."""
        contacts = self.contacts()
        grasp = pb.Grasp() if out is None else out
        grasp.id = self.id
        # Field by field on plain Python floats: building sub-messages to
        # copy them in costs several times more.
        k = len(contacts.models)
        positions, normals, tangents, bitangents = (
            None if a is None else a.tolist()
            for a in (contacts.positions, contacts.normals, contacts.tangents,
                      contacts.bitangents))
        friction, torsion, fmax = (
            [a] * k if isinstance(a, float) else a.tolist()
            for a in (contacts.friction, contacts.torsion, contacts.max_normal_force))
        for i, model in enumerate(contacts.models):
            c = grasp.contacts.add()
            p = c.position
            p.x, p.y, p.z = positions[i]
            n = c.normal
            n.x, n.y, n.z = normals[i]
            c.model = model
            c.friction = friction[i]
            c.torsional_friction = torsion[i]
            c.max_normal_force = fmax[i]
            if tangents is not None:
                t = c.tangent
                t.x, t.y, t.z = tangents[i]
            if bitangents is not None:
                b = c.bitangent
                b.x, b.y, b.z = bitangents[i]
        return grasp


def _model_numbers(models: List[str]) -> List[int]:
    first = _MODELS.get(models[0]) if models else None
    if first is not None and models.count(models[0]) == len(models):  # one model for all
        return [first] * len(models)
    numbers = [_MODELS.get(model) for model in models]
    if None in numbers:
        raise ValueError(f"contact {numbers.index(None)}: model must be one of {sorted(_MODELS)}")
    return numbers


def _forces(forces) -> np.ndarray:
    return np.array([[f.tangent, f.bitangent, f.normal, f.torsion] for f in forces], dtype=float).reshape(-1, 4)


def _margins(forces) -> np.ndarray:
    return np.array([f.margin for f in forces], dtype=float)


_SAFE = ("OPTIMAL", "ITERATION_LIMIT")

# graspd's item limit per SolveBatch call (graspd --help); solve_many splits
# longer lists into calls of at most this many items, and of at most
# DEFAULT_BATCH_BYTES serialized bytes (graspd's --max-message-bytes is
# 4 MiB by default).
DEFAULT_BATCH_LIMIT = 1000
DEFAULT_BATCH_BYTES = 4_000_000
# Answers can be larger than requests (forces, frames): no client-side cap.
CHANNEL_OPTIONS = [("grpc.max_receive_message_length", -1)]
# Retries of a Solve or SolveBatch graspd refused at capacity
# (RESOURCE_EXHAUSTED), by gRPC's own retry policy: exponential backoff with
# jitter, inside each call's deadline, and throttled per server address in
# the process (past ~5 failures more than successes allow, no retry until
# successes refill the bucket). graspd marks the refusals that would fail
# again (a batch over --max-batch-items, a solve over --max-solve-seconds)
# "do not retry".
DEFAULT_RETRIES = 4
# A retried call's request is kept until it is answered: room for a batch of
# DEFAULT_BATCH_BYTES (gRPC's default, 256 KiB, holds ~600 items), and no
# more than graspd's default --max-message-bytes, so that gRPC's own
# size refusal (which graspd cannot mark "do not retry") is never resent.
RETRY_BUFFER_BYTES = 4 << 20


def check_retries(value: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= 4:
        raise ValueError(f"retries must be an integer from 0 to 4 (gRPC makes at most 5 "
                         f"attempts), got {value!r}")
    return value


def channel_options(retries: int) -> List[Tuple[str, object]]:
    """CHANNEL_OPTIONS, with the retry policy for `retries` retries."""
    if retries == 0:
        return CHANNEL_OPTIONS + [("grpc.enable_retries", 0)]
    service = pb.DESCRIPTOR.services_by_name["GraspForceOptimizer"].full_name
    config = {
        "methodConfig": [{
            "name": [{"service": service, "method": "Solve"},
                     {"service": service, "method": "SolveBatch"}],
            "retryPolicy": {
                "maxAttempts": retries + 1,
                "initialBackoff": "0.05s",
                "maxBackoff": "1s",
                "backoffMultiplier": 2,
                "retryableStatusCodes": ["RESOURCE_EXHAUSTED"],
            },
        }],
        "retryThrottling": {"maxTokens": 10, "tokenRatio": 0.1},
    }
    return CHANNEL_OPTIONS + [("grpc.enable_retries", 1),
                              ("grpc.service_config", json.dumps(config)),
                              ("grpc.per_rpc_retry_buffer_size", RETRY_BUFFER_BYTES)]


@dataclasses.dataclass(frozen=True)
class Quality:
    """SolveResponse.quality (options report_quality): max_margin is the
    largest achievable smallest safety margin for the wrench, in the
    request's friction convention; negative when no force inside the cones
    balances it. certified: max_margin is certain to 1e-4 (a dual proof);
    False where it is only a force's margin, a lower bound usually a few
    1e-4 (at times ~1e-3) below the largest margin."""

    max_margin: float
    certified: bool


@dataclasses.dataclass
class Solution:
    """A SolveResponse as numpy arrays (solve_many's read on first access).

    forces: k x 4, [t, tau, n, torsion] in each contact's frame; object_forces
    and object_moments: k x 3 in the object frame; frames: k x 3 x 3 (rows
    tangent, bitangent, normal). safe is False for every status but OPTIMAL
    and ITERATION_LIMIT (CONE_VIOLATED returns forces that must not be
    applied); refusals (INVALID_INPUT, INFEASIBLE_WRENCH, MARGIN_UNREACHABLE,
    ...) from solve_many carry no forces: empty arrays. warnings: likely
    mistakes in the request (outward normals), a lowered default margin
    floor, or a normal force over 100 times the load. quality: a Quality
    when the options asked for report_quality (MARGIN_UNREACHABLE items
    too), else None.
    """

    status: str
    message: str
    forces: np.ndarray
    margins: np.ndarray
    initial_forces: np.ndarray
    initial_iterations: int
    initializer: str
    cost: float
    iterations: int
    min_margin: float
    equilibrium_residual: float
    warm_started: bool
    violations: List[Dict[str, int]]
    warnings: List[str]
    object_forces: np.ndarray
    object_moments: np.ndarray
    frames: np.ndarray
    friction_convention: str
    margin_floor: Optional[float]
    quality: Optional[Quality]
    grasp_id: str
    raw: "pb.SolveResponse"

    @property
    def normal_forces(self) -> np.ndarray:
        return self.forces[:, 2]

    @property
    def safe(self) -> bool:
        """Balanced and inside every friction cone: safe to apply."""
        return self.status in _SAFE

    @classmethod
    def lazy(cls, r: "pb.SolveResponse") -> "Solution":
        """The scalars read now; the arrays, the initial values, violations
        and warnings on first access, then kept (solve_many answers
        thousands of items, which planners mostly rank by status and
        quality before reading a few's forces)."""
        solution = cls.__new__(cls)
        solution.__dict__ = _scalars(r)
        return solution

    @classmethod
    def from_proto(cls, r: "pb.SolveResponse") -> "Solution":
        solution = cls.lazy(r)
        for decode, _ in _DECODERS:
            solution.__dict__.update(decode(r))
        return solution

    def __getattr__(self, name: str):
        # Python calls this only for attributes not set yet: a lazy
        # Solution's arrays, decoded with the others of their pass.
        for decode, names in _DECODERS:
            if name in names and "raw" in self.__dict__:
                self.__dict__.update(decode(self.raw))
                return self.__dict__[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")


def _enum_names(enum) -> Dict[int, str]:
    return {v.number: v.name for v in enum.DESCRIPTOR.values}


_STATUS_NAMES = _enum_names(pb.SolveStatus)
_INITIALIZER_NAMES = _enum_names(pb.Initializer)
_CONVENTION_NAMES = _enum_names(pb.FrictionConvention)


def _scalars(r: "pb.SolveResponse") -> dict:
    status = r.status
    convention = r.friction_convention
    return {
        # A number unknown to these stubs: the enum's own error.
        "status": _STATUS_NAMES.get(status) or pb.SolveStatus.Name(status),
        "message": r.message,
        "cost": r.cost,
        "iterations": r.iterations,
        "min_margin": r.min_margin,
        "equilibrium_residual": r.equilibrium_residual,
        "warm_started": r.warm_started,
        "friction_convention": (_CONVENTION_NAMES.get(convention)
                                or pb.FrictionConvention.Name(convention)),
        "margin_floor": r.margin_floor if r.HasField("margin_floor") else None,
        "quality": (Quality(r.quality.max_margin, r.quality.certified)
                    if r.HasField("quality") else None),
        "grasp_id": r.grasp_id,
        "raw": r,
    }


def _initial(r: "pb.SolveResponse") -> dict:
    initial = r.initial
    return dict(initial_forces=_forces(initial.forces), initial_iterations=initial.iterations,
                initializer=(_INITIALIZER_NAMES.get(initial.initializer)
                             or pb.Initializer.Name(initial.initializer)))


def _contact_forces(r: "pb.SolveResponse") -> dict:
    # One pass over the contacts for the forces, margins and object-frame
    # vectors.
    rows = []
    for f in r.forces:
        o, m = f.force, f.moment
        rows.append((f.tangent, f.bitangent, f.normal, f.torsion, f.margin,
                     o.x, o.y, o.z, m.x, m.y, m.z))
    contacts = np.array(rows, dtype=float).reshape(-1, 11)
    return dict(forces=contacts[:, 0:4].copy(), margins=contacts[:, 4].copy(),
                object_forces=contacts[:, 5:8].copy(), object_moments=contacts[:, 8:11].copy())


def _frames(r: "pb.SolveResponse") -> dict:
    return dict(frames=np.array([[[a.x, a.y, a.z] for a in (f.tangent, f.bitangent, f.normal)]
                                 for f in r.frames], dtype=float).reshape(-1, 3, 3))


# Solution's fields that Solution.lazy leaves to first access, by the decoder
# that reads them from the SolveResponse.
_DECODERS = (
    (_contact_forces, ("forces", "margins", "object_forces", "object_moments")),
    (_frames, ("frames",)),
    (_initial, ("initial_forces", "initial_iterations", "initializer")),
    (lambda r: dict(violations=[json_format.MessageToDict(v) for v in r.violations],
                    warnings=list(r.warnings)), ("violations", "warnings")),
)


@dataclasses.dataclass
class Iteration:
    """One streamed iterate: phase "INITIAL" or "OPTIMIZE"."""

    phase: str
    index: int
    forces: np.ndarray
    margins: np.ndarray
    cost: float
    step: float


def _options(options: Union[None, dict, "pb.SolveOptions"]) -> "pb.SolveOptions":
    if options is None:
        return pb.SolveOptions()
    if isinstance(options, pb.SolveOptions):
        return options
    opts = dict(options)
    method = opts.pop("method", None)
    message = json_format.ParseDict(opts, pb.SolveOptions())
    if method is not None:
        # "newton" or the proto's own name ("NEWTON"), as in request JSON files.
        if not isinstance(method, str) or method.lower() not in _METHODS:
            raise ValueError(f"method must be one of {sorted(_METHODS)}")
        message.method = _METHODS[method.lower()]
    return message


Options = Union[None, dict, "pb.SolveOptions"]
# solve_many: one Options for every item, or one per item.
ManyOptions = Union[Options, Sequence[Options]]


def solve_request(grasp: Grasp, force, torque, options: Options,
                  out: Optional["pb.SolveRequest"] = None) -> "pb.SolveRequest":
    """The SolveRequest for one grasp and external wrench (force, torque);
    filled into `out` (returned) when given, e.g. an item of a batch."""
    request = pb.SolveRequest() if out is None else out
    grasp.to_proto(request.grasp)
    f, t = request.wrench.force, request.wrench.torque
    f.x, f.y, f.z = _vector3(force, "force")
    t.x, t.y, t.z = _vector3(torque, "torque")
    request.options.CopyFrom(_options(options))
    return request


# solve_stream's items: (grasp, force) or (grasp, force, torque).
StreamItem = Union[Tuple[Grasp, ArrayLike], Tuple[Grasp, ArrayLike, ArrayLike]]


def stream_request(index: int, item: StreamItem,
                   options: "pb.SolveOptions") -> "pb.SolveRequest":
    """solve_stream's request for its item number `index` (named in errors)."""
    if not isinstance(item, tuple) or len(item) not in (2, 3) or not isinstance(item[0], Grasp):
        raise TypeError(f"solve_stream item {index} must be (grasp, force) or "
                        f"(grasp, force, torque), not {type(item).__name__}")
    torque = item[2] if len(item) == 3 else (0, 0, 0)
    with _naming(f"solve_stream item {index}"):
        return solve_request(item[0], item[1], torque, options)


class StreamRequests:
    """The requests of one solve_stream call, made from its items as gRPC
    takes them. An item that cannot be sent ends the requests (graspd then
    answers those before it and ends the call) and is kept to be raised on
    the caller's side once they are read: gRPC would only cancel the call."""

    def __init__(self, items, options: Options):
        self._items = items
        self._options = _options(options)
        self.failure: Optional[Exception] = None

    def _request(self, index: int, item) -> Optional["pb.SolveRequest"]:
        try:
            return stream_request(index, item, self._options)
        except Exception as e:  # raised by the caller's loop instead
            self.failure = e
            return None

    def __iter__(self):
        for index, item in enumerate(self._items):
            request = self._request(index, item)
            if request is None:
                return
            yield request

    async def __aiter__(self):
        # Items from a plain or an async iterable.
        if not hasattr(self._items, "__aiter__"):
            for request in self:
                yield request
            return
        index = 0
        async for item in self._items:
            request = self._request(index, item)
            if request is None:
                return
            index += 1
            yield request

    def raise_failure(self) -> None:
        """Raises the item error that ended the requests, if one did."""
        if self.failure is not None:
            raise self.failure


def _per_item_vectors(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape == (3,):
        return np.broadcast_to(arr, (n, 3))
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3) (or (3,) for all), got {arr.shape}")
    return arr


class _BatchItems(NamedTuple):
    grasps: List[Grasp]
    forces: np.ndarray  # (n, 3)
    torques: np.ndarray
    options: List["pb.SolveOptions"]


def _batch_items(grasps: Union[Grasp, Sequence[Grasp]], forces: ArrayLike,
                 torques: Optional[ArrayLike], options: ManyOptions,
                 batch_limit: int) -> _BatchItems:
    """solve_many's arguments checked and broadcast to one entry per item."""
    if isinstance(grasps, Grasp):
        shape = np.shape(forces)
        if shape == (3,):
            n = 1
        elif len(shape) == 2 and shape[1] == 3:
            n = shape[0]
        else:
            raise ValueError(f"forces must have shape (n, 3) (or (3,) for one), got {shape}")
        grasps = [grasps] * n
    else:
        grasps = list(grasps)
        n = len(grasps)
        for i, g in enumerate(grasps):
            if not isinstance(g, Grasp):
                raise TypeError(f"grasps[{i}] is a {type(g).__name__}, not a Grasp")
    forces = _per_item_vectors(forces, n, "forces")
    torques = _per_item_vectors((0.0, 0.0, 0.0) if torques is None else torques, n, "torques")
    if isinstance(options, (list, tuple)):
        if len(options) != n:
            raise ValueError(f"options must be one for all items or a list of {n}, "
                             f"got a list of {len(options)}")
        opts = [_options(o) for o in options]
    else:
        opts = [_options(options)] * n
    check_batch_limit(batch_limit)
    return _BatchItems(grasps, forces, torques, opts)


# A SolveBatchRequest.requests field's tag and length take at most this many
# bytes besides the item's own.
_ITEM_FRAMING = 6


def _chunks(sizes: Sequence[int], batch_limit: int, batch_bytes: int) -> List[range]:
    """Consecutive items, at most batch_limit of them and batch_bytes of
    their sizes a chunk; an item larger than batch_bytes goes alone."""
    chunks: List[range] = []
    start, size = 0, 0
    for i, item in enumerate(sizes):
        if i > start and (i - start >= batch_limit or size + item > batch_bytes):
            chunks.append(range(start, i))
            start, size = i, 0
        size += item
    if len(sizes) > start:
        chunks.append(range(start, len(sizes)))
    return chunks


def batch_requests(grasps: Union[Grasp, Sequence[Grasp]], forces: ArrayLike,
                   torques: Optional[ArrayLike], options: ManyOptions,
                   batch_limit: int, batch_bytes: int = DEFAULT_BATCH_BYTES
                   ) -> List["pb.SolveBatchRequest"]:
    """The SolveBatchRequests for solve_many: item i is grasps[i] under
    (forces[i], torques[i]), in chunks of at most batch_limit items and
    batch_bytes serialized bytes (an item larger than that goes alone).

    grasps: a sequence of Grasp, or one Grasp for every wrench. forces,
    torques: (n, 3) arrays or lists, or one 3-vector for every grasp;
    torques None: zero. options: one (dict or SolveOptions) for every item,
    or a list of n.

    solve_many sends encoded_batches, the same messages already serialized.
    """
    items = _batch_items(grasps, forces, torques, options, batch_limit)
    requests = []
    for i, (g, f, t, o) in enumerate(zip(items.grasps, items.forces.tolist(),
                                         items.torques.tolist(), items.options)):
        with _naming(f"grasps[{i}]"):
            requests.append(solve_request(g, f, t, o))
    batches = []
    for chunk in _chunks([r.ByteSize() + _ITEM_FRAMING for r in requests], batch_limit,
                         batch_bytes):
        batch = pb.SolveBatchRequest()
        batch.requests.extend(requests[chunk.start:chunk.stop])
        batches.append(batch)
    return batches


@contextlib.contextmanager
def _naming(item: str):
    """A malformed item's ValueError or TypeError, prefixed with the item
    ("grasps[3]", "solve_stream item 2"); nothing of it is sent."""
    try:
        yield
    except (ValueError, TypeError) as e:
        kind = TypeError if isinstance(e, TypeError) else ValueError
        raise kind(f"{item}: {e}") from None


class EncodedBatch(NamedTuple):
    data: bytes  # a serialized SolveBatchRequest
    items: int


def _id_bytes(grasp_id) -> bytes:
    if type(grasp_id) is str:
        try:
            return grasp_id.encode()
        except UnicodeEncodeError:
            pass
    message = pb.Grasp()
    message.id = grasp_id  # protobuf's own checks and errors (a constructor would take None)
    return message.id.encode()


def encoded_batches(grasps: Union[Grasp, Sequence[Grasp]], forces: ArrayLike,
                    torques: Optional[ArrayLike], options: ManyOptions,
                    batch_limit: int, batch_bytes: int = DEFAULT_BATCH_BYTES
                    ) -> List[EncodedBatch]:
    """batch_requests' chunks as the bytes SerializeToString writes for
    them, built by graspclient.wire at a fraction of the cost."""
    items = _batch_items(grasps, forces, torques, options, batch_limit)
    # One check per Grasp object and one serialization per options object:
    # one grasp under many wrenches, one options message for every item.
    checked = {}
    contacts, ids = [], []
    for i, g in enumerate(items.grasps):
        known = checked.get(id(g))
        if known is None:
            with _naming(f"grasps[{i}]"):
                known = checked[id(g)] = (g.contacts(), _id_bytes(g.id))
        contacts.append(known[0])
        ids.append(known[1])
    serialized = {}
    for o in items.options:
        if id(o) not in serialized:
            serialized[id(o)] = o.SerializeToString()
    requests = wire.SolveRequests(contacts, ids, np.asarray(items.forces),
                                  np.asarray(items.torques),
                                  [serialized[id(o)] for o in items.options])
    return [EncodedBatch(requests.batch(chunk), len(chunk))
            for chunk in _chunks([size + _ITEM_FRAMING for size in requests.sizes], batch_limit,
                                 batch_bytes)]


def batch_solutions(requested: int, response: "pb.SolveBatchResponse") -> List[Solution]:
    """A SolveBatch call's answers, read lazily (Solution.lazy)."""
    if len(response.responses) != requested:
        raise GraspError(grpc.StatusCode.INTERNAL,
                         f"SolveBatch answered {len(response.responses)} items "
                         f"for {requested} requests")
    return [Solution.lazy(r) for r in response.responses]


def iteration_or_solution(event: "pb.SolveEvent") -> Union[Iteration, Solution]:
    """A StreamIterations event as an Iteration, or the final Solution."""
    if event.HasField("iteration"):
        it = event.iteration
        return Iteration(phase=pb.Phase.Name(it.phase), index=it.index,
                         forces=_forces(it.forces), margins=_margins(it.forces),
                         cost=it.cost, step=it.step)
    return Solution.from_proto(event.result)


def health_request(service: str) -> "health_pb2.HealthCheckRequest":
    return health_pb2.HealthCheckRequest(service=service)


def health_name(response: "health_pb2.HealthCheckResponse") -> str:
    return health_pb2.HealthCheckResponse.ServingStatus.Name(response.status)


def channel_credentials(tls: bool, root_certificates: Optional[bytes]):
    """TLS credentials, or None for a plaintext channel."""
    if tls or root_certificates is not None:
        return grpc.ssl_channel_credentials(root_certificates=root_certificates)
    return None


def call_metadata(token: Optional[str], grasp_id: str = "") -> List[Tuple[str, str]]:
    md = [("authorization", f"Bearer {token}")] if token else []
    if grasp_id:
        md.append(("x-grasp-id", grasp_id))  # for affinity-aware proxies
    return md


def check_batch_limit(value: int, name: str = "batch_limit") -> int:
    if not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return value


_SOLVE_BATCH = "/{}/SolveBatch".format(
    pb.DESCRIPTOR.services_by_name["GraspForceOptimizer"].full_name)


class ClientBase:
    """What the blocking and the asyncio clients share: the channel (from
    grpc or grpc.aio), the stubs, the deadline, the token, the batch limits."""

    def _connect(self, channels, address: str, timeout: float, token: Optional[str], tls: bool,
                 root_certificates: Optional[bytes], batch_limit: int, batch_bytes: int,
                 retries: int) -> None:
        credentials = channel_credentials(tls, root_certificates)
        options = channel_options(check_retries(retries))
        if credentials is not None:
            self._channel = channels.secure_channel(address, credentials, options=options)
        else:
            self._channel = channels.insecure_channel(address, options=options)
        self._stub = pb_grpc.GraspForceOptimizerStub(self._channel)
        # SolveBatch on requests already serialized (encoded_batches): with
        # no serializer grpc sends the bytes as they are.
        self._solve_batch = self._channel.unary_unary(
            _SOLVE_BATCH, response_deserializer=pb.SolveBatchResponse.FromString)
        self._health = health_pb2_grpc.HealthStub(self._channel)
        self._timeout = timeout
        self._token = token
        self.batch_limit = check_batch_limit(batch_limit)
        self.batch_bytes = check_batch_limit(batch_bytes, "batch_bytes")

    def _batches(self, grasps, forces, torques, options) -> List[EncodedBatch]:
        return encoded_batches(grasps, forces, torques, options, self.batch_limit,
                               self.batch_bytes)


class GraspClient(ClientBase):
    """A connection to graspd. Thread-safe; use as a context manager.

    batch_limit, batch_bytes: the most items and serialized bytes that
    solve_many sends in one SolveBatch call (graspd's limits per batch;
    defaults 1000 and 4 000 000).

    retries: how many times a Solve or SolveBatch that graspd refused at
    capacity (RESOURCE_EXHAUSTED) is sent again, after about 50, 100, 200
    and 400 ms (gRPC's backoff, +-20 % jitter, within the call's timeout);
    0 to 4, default 4. Refusals that would fail again are not retried.
    """

    def __init__(self, address: str = "127.0.0.1:50051", *, timeout: float = 10.0,
                 token: Optional[str] = None, tls: bool = False,
                 root_certificates: Optional[bytes] = None,
                 batch_limit: int = DEFAULT_BATCH_LIMIT,
                 batch_bytes: int = DEFAULT_BATCH_BYTES, retries: int = DEFAULT_RETRIES):
        self._connect(grpc, address, timeout, token, tls, root_certificates, batch_limit,
                      batch_bytes, retries)

    def __enter__(self) -> "GraspClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._channel.close()

    def solve(self, grasp: Grasp, force: ArrayLike = (0, 0, 0), torque: ArrayLike = (0, 0, 0), *,
              options: Options = None, timeout: Optional[float] = None) -> Solution:
        """Solves for the external wrench (force, torque): G f + f_e = 0.

        Raises GraspError (with .code and .message) when graspd rejects the
        request or cannot be reached.
        """
        request = solve_request(grasp, force, torque, options)
        try:
            response = self._stub.Solve(request, timeout=timeout or self._timeout,
                                        metadata=call_metadata(self._token, grasp.id))
        except grpc.RpcError as e:
            raise GraspError.from_rpc(e) from None
        return Solution.from_proto(response)

    def solve_many(self, grasps: Union[Grasp, Sequence[Grasp]], forces: ArrayLike,
                   torques: Optional[ArrayLike] = None, *, options: ManyOptions = None,
                   timeout: Optional[float] = None) -> List[Solution]:
        """Solves many candidates, one SolveBatch call per batch_limit items.

        Item i is grasps[i] under (forces[i], torques[i]); see batch_requests
        for the shapes. Returns a Solution per item, in order; a refused item
        (INFEASIBLE_WRENCH, MARGIN_UNREACHABLE, INVALID_INPUT, ...) is a
        Solution with that status and message, never an exception. Raises
        GraspError only when a call fails (unreachable, authentication,
        draining, graspd's size limits, the deadline: timeout per call).
        """
        solutions: List[Solution] = []
        for batch in self._batches(grasps, forces, torques, options):
            try:
                response = self._solve_batch(batch.data, timeout=timeout or self._timeout,
                                             metadata=call_metadata(self._token))
            except grpc.RpcError as e:
                raise GraspError.from_rpc(e) from None
            solutions.extend(batch_solutions(batch.items, response))
        return solutions

    def solve_stream(self, items: Iterable[StreamItem], *, options: Options = None,
                     timeout: Optional[float] = None) -> Iterator[Solution]:
        """One SolveStream call: a Solution per item, in order, as graspd
        answers them.

        items: (grasp, force) or (grasp, force, torque) tuples, each solved
        with `options`, taken from the iterable as the call goes (a wrench
        per control tick, say): graspd reads a request once it has written
        the answer before it, and warm-starts each from the last answer for
        the same grasp.id. Statuses are data, as in solve_many. timeout: the
        whole call's deadline in seconds (None: none, the call lasts as long
        as the items). Raises GraspError when the call fails (unreachable,
        authentication, draining, the deadline), and an item's own error
        (TypeError, ValueError) after the answers before it. Leaving the
        loop early cancels the call.
        """
        requests = StreamRequests(items, options)
        call = self._stub.SolveStream(iter(requests), timeout=timeout,
                                      metadata=call_metadata(self._token))
        try:
            for response in call:
                yield Solution.lazy(response)
        except grpc.RpcError as e:
            raise GraspError.from_rpc(e) from None
        finally:
            call.cancel()
        requests.raise_failure()

    def stream_iterations(self, grasp: Grasp, force: ArrayLike = (0, 0, 0),
                          torque: ArrayLike = (0, 0, 0), *, options: Options = None,
                          timeout: Optional[float] = None) -> Iterator[Union[Iteration, Solution]]:
        """Yields an Iteration per traced iterate, then the final Solution."""
        request = solve_request(grasp, force, torque, options)
        call = self._stub.StreamIterations(request, timeout=timeout or self._timeout,
                                           metadata=call_metadata(self._token, grasp.id))
        try:
            for event in call:
                yield iteration_or_solution(event)
        except grpc.RpcError as e:
            raise GraspError.from_rpc(e) from None
        finally:
            call.cancel()

    def health(self, service: str = "") -> str:
        """grpc.health.v1 status name, e.g. "SERVING"."""
        try:
            r = self._health.Check(health_request(service), timeout=self._timeout)
        except grpc.RpcError as e:
            raise GraspError.from_rpc(e) from None
        return health_name(r)
