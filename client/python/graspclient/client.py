"""The client: grasps from arrays, solves over gRPC, numpy arrays back."""

from __future__ import annotations

import dataclasses
from typing import Dict, Iterator, List, Optional, Sequence, Tuple, Union

import grpc
import numpy as np
from google.protobuf import json_format

from graspclient._proto import health_pb2, health_pb2_grpc, pb, pb_grpc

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


class GraspError(Exception):
    """A failed call: the gRPC status code and the server's message."""

    def __init__(self, code: grpc.StatusCode, message: str):
        super().__init__(f"{code.name}: {message}")
        self.code = code
        self.message = message


def _per_contact(value, k: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(k, float(arr))
    if arr.shape != (k,):
        raise ValueError(f"{name} must be a scalar or have {k} entries, got shape {arr.shape}")
    return arr


def _vectors(value, k: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (k, 3):
        raise ValueError(f"{name} must have shape ({k}, 3), got {arr.shape}")
    return arr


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

    def to_proto(self, out: Optional["pb.Grasp"] = None) -> "pb.Grasp":
        """The grasp.v1.Grasp message; filled into `out` (returned) when given."""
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
            torsion = np.zeros(k)
        else:
            torsion = _per_contact(self.torsional_friction, k, "torsional_friction")
        fmax = _per_contact(self.max_normal_force, k, "max_normal_force")
        grasp = pb.Grasp() if out is None else out
        grasp.id = self.id
        self.fill_proto(grasp, models, positions.tolist(), normals.tolist(), friction.tolist(),
                        torsion.tolist(), fmax.tolist(),
                        None if tangents is None else tangents.tolist(),
                        None if bitangents is None else bitangents.tolist())
        return grasp

    @staticmethod
    def fill_proto(grasp, models, positions, normals, friction, torsion, fmax, tangents,
                   bitangents) -> None:
        # Field by field on plain Python floats: planners send thousands of
        # these per call, and building sub-messages to copy them in costs
        # several times more.
        for i, model in enumerate(models):
            if model not in _MODELS:
                raise ValueError(f"contact {i}: model must be one of {sorted(_MODELS)}")
            c = grasp.contacts.add()
            p = c.position
            p.x, p.y, p.z = positions[i]
            n = c.normal
            n.x, n.y, n.z = normals[i]
            c.model = _MODELS[model]
            c.friction = friction[i]
            c.torsional_friction = torsion[i]
            c.max_normal_force = fmax[i]
            if tangents is not None:
                t = c.tangent
                t.x, t.y, t.z = tangents[i]
            if bitangents is not None:
                b = c.bitangent
                b.x, b.y, b.z = bitangents[i]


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


@dataclasses.dataclass(frozen=True)
class Quality:
    """SolveResponse.quality (options report_quality): max_margin is the
    largest achievable smallest safety margin for the wrench, in the
    request's friction convention; negative when no force inside the cones
    balances it."""

    max_margin: float


@dataclasses.dataclass
class Solution:
    """A SolveResponse as numpy arrays.

    forces: k x 4, [t, tau, n, torsion] in each contact's frame; object_forces
    and object_moments: k x 3 in the object frame; frames: k x 3 x 3 (rows
    tangent, bitangent, normal). safe is False for every status but OPTIMAL
    and ITERATION_LIMIT (CONE_VIOLATED returns forces that must not be
    applied); refusals (INVALID_INPUT, INFEASIBLE_WRENCH, MARGIN_UNREACHABLE,
    ...) from solve_many carry no forces: empty arrays. warnings: likely
    mistakes in the request (outward normals) or a lowered default margin
    floor. quality: a Quality when the options asked for report_quality
    (MARGIN_UNREACHABLE items too), else None.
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
    def from_proto(cls, r: "pb.SolveResponse") -> "Solution":
        # One pass over the contacts for the forces, margins and object-frame
        # vectors (solve_many reads thousands of these).
        rows = []
        for f in r.forces:
            o, m = f.force, f.moment
            rows.append((f.tangent, f.bitangent, f.normal, f.torsion, f.margin,
                         o.x, o.y, o.z, m.x, m.y, m.z))
        contacts = np.array(rows, dtype=float).reshape(-1, 11)
        return cls(
            status=pb.SolveStatus.Name(r.status),
            message=r.message,
            forces=contacts[:, 0:4].copy(),
            margins=contacts[:, 4].copy(),
            initial_forces=_forces(r.initial.forces),
            initial_iterations=r.initial.iterations,
            initializer=pb.Initializer.Name(r.initial.initializer),
            cost=r.cost,
            iterations=r.iterations,
            min_margin=r.min_margin,
            equilibrium_residual=r.equilibrium_residual,
            warm_started=r.warm_started,
            violations=[json_format.MessageToDict(v) for v in r.violations],
            warnings=list(r.warnings),
            object_forces=contacts[:, 5:8].copy(),
            object_moments=contacts[:, 8:11].copy(),
            frames=np.array([[[a.x, a.y, a.z] for a in (f.tangent, f.bitangent, f.normal)]
                             for f in r.frames], dtype=float).reshape(-1, 3, 3),
            friction_convention=pb.FrictionConvention.Name(r.friction_convention),
            margin_floor=r.margin_floor if r.HasField("margin_floor") else None,
            quality=Quality(r.quality.max_margin) if r.HasField("quality") else None,
            grasp_id=r.grasp_id,
            raw=r,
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
    f.x, f.y, f.z = (float(c) for c in force)
    t.x, t.y, t.z = (float(c) for c in torque)
    request.options.CopyFrom(_options(options))
    return request


def _per_item_vectors(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape == (3,):
        return np.broadcast_to(arr, (n, 3))
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3) (or (3,) for all), got {arr.shape}")
    return arr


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
    """
    if isinstance(grasps, Grasp):
        n = np.asarray(forces, dtype=float).reshape(-1, 3).shape[0]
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
    batches: List["pb.SolveBatchRequest"] = []
    size = 0
    forces = forces.tolist()
    torques = torques.tolist()
    for i in range(n):
        if not batches or len(batches[-1].requests) >= batch_limit:
            batches.append(pb.SolveBatchRequest())
            size = 0
        # Built in place in the batch (a message appended would be copied);
        # moved to a new batch in the rare case it overflows the bytes.
        request = solve_request(grasps[i], forces[i], torques[i], opts[i],
                                out=batches[-1].requests.add())
        item = request.ByteSize() + 6  # the field's tag and length
        if size + item > batch_bytes and len(batches[-1].requests) > 1:
            moved = pb.SolveBatchRequest()
            moved.requests.add().CopyFrom(request)
            del batches[-1].requests[-1]
            batches.append(moved)
            size = 0
        size += item
    return batches


def batch_solutions(request: "pb.SolveBatchRequest",
                    response: "pb.SolveBatchResponse") -> List[Solution]:
    if len(response.responses) != len(request.requests):
        raise GraspError(grpc.StatusCode.INTERNAL,
                         f"SolveBatch answered {len(response.responses)} items "
                         f"for {len(request.requests)} requests")
    return [Solution.from_proto(r) for r in response.responses]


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


class ClientBase:
    """What the blocking and the asyncio clients share: the channel (from
    grpc or grpc.aio), the stubs, the deadline, the token, the batch limits."""

    def _connect(self, channels, address: str, timeout: float, token: Optional[str], tls: bool,
                 root_certificates: Optional[bytes], batch_limit: int, batch_bytes: int) -> None:
        credentials = channel_credentials(tls, root_certificates)
        if credentials is not None:
            self._channel = channels.secure_channel(address, credentials, options=CHANNEL_OPTIONS)
        else:
            self._channel = channels.insecure_channel(address, options=CHANNEL_OPTIONS)
        self._stub = pb_grpc.GraspForceOptimizerStub(self._channel)
        self._health = health_pb2_grpc.HealthStub(self._channel)
        self._timeout = timeout
        self._token = token
        self.batch_limit = check_batch_limit(batch_limit)
        self.batch_bytes = check_batch_limit(batch_bytes, "batch_bytes")

    def _batches(self, grasps, forces, torques, options) -> List["pb.SolveBatchRequest"]:
        return batch_requests(grasps, forces, torques, options, self.batch_limit,
                              self.batch_bytes)


class GraspClient(ClientBase):
    """A connection to graspd. Thread-safe; use as a context manager.

    batch_limit, batch_bytes: the most items and serialized bytes that
    solve_many sends in one SolveBatch call (graspd's limits per batch;
    defaults 1000 and 4 000 000).
    """

    def __init__(self, address: str = "127.0.0.1:50051", *, timeout: float = 10.0,
                 token: Optional[str] = None, tls: bool = False,
                 root_certificates: Optional[bytes] = None,
                 batch_limit: int = DEFAULT_BATCH_LIMIT,
                 batch_bytes: int = DEFAULT_BATCH_BYTES):
        self._connect(grpc, address, timeout, token, tls, root_certificates, batch_limit,
                      batch_bytes)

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
            raise GraspError(e.code(), e.details()) from None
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
                response = self._stub.SolveBatch(batch, timeout=timeout or self._timeout,
                                                 metadata=call_metadata(self._token))
            except grpc.RpcError as e:
                raise GraspError(e.code(), e.details()) from None
            solutions.extend(batch_solutions(batch, response))
        return solutions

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
            raise GraspError(e.code(), e.details()) from None
        finally:
            call.cancel()

    def health(self, service: str = "") -> str:
        """grpc.health.v1 status name, e.g. "SERVING"."""
        try:
            r = self._health.Check(health_request(service), timeout=self._timeout)
        except grpc.RpcError as e:
            raise GraspError(e.code(), e.details()) from None
        return health_name(r)
