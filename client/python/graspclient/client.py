"""The client: grasps from arrays, solves over gRPC, numpy arrays back."""

from __future__ import annotations

import dataclasses
from typing import Dict, Iterator, List, Optional, Sequence, Union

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


def _vec3(v) -> "pb.Vec3":
    x, y, z = (float(c) for c in v)
    return pb.Vec3(x=x, y=y, z=z)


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

    def to_proto(self) -> "pb.Grasp":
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
        grasp = pb.Grasp(id=self.id)
        for i in range(k):
            if models[i] not in _MODELS:
                raise ValueError(f"contact {i}: model must be one of {sorted(_MODELS)}")
            c = grasp.contacts.add(
                position=_vec3(positions[i]),
                normal=_vec3(normals[i]),
                model=_MODELS[models[i]],
                friction=friction[i],
                torsional_friction=torsion[i],
                max_normal_force=fmax[i],
            )
            if tangents is not None:
                c.tangent.CopyFrom(_vec3(tangents[i]))
            if bitangents is not None:
                c.bitangent.CopyFrom(_vec3(bitangents[i]))
        return grasp


def _forces(forces) -> np.ndarray:
    return np.array([[f.tangent, f.bitangent, f.normal, f.torsion] for f in forces], dtype=float).reshape(-1, 4)


def _margins(forces) -> np.ndarray:
    return np.array([f.margin for f in forces], dtype=float)


def _xyz(vectors) -> np.ndarray:
    return np.array([[v.x, v.y, v.z] for v in vectors], dtype=float).reshape(-1, 3)


_SAFE = ("OPTIMAL", "ITERATION_LIMIT")


@dataclasses.dataclass
class Solution:
    """A SolveResponse as numpy arrays.

    forces: k x 4, [t, tau, n, torsion] in each contact's frame; object_forces
    and object_moments: k x 3 in the object frame; frames: k x 3 x 3 (rows
    tangent, bitangent, normal). safe is False for every status but OPTIMAL
    and ITERATION_LIMIT (CONE_VIOLATED returns forces that must not be
    applied). warnings: likely mistakes in the request (outward normals) or a
    lowered default margin floor.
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
        return cls(
            status=pb.SolveStatus.Name(r.status),
            message=r.message,
            forces=_forces(r.forces),
            margins=_margins(r.forces),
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
            object_forces=_xyz([f.force for f in r.forces]),
            object_moments=_xyz([f.moment for f in r.forces]),
            frames=np.array([[[a.x, a.y, a.z] for a in (f.tangent, f.bitangent, f.normal)]
                             for f in r.frames], dtype=float).reshape(-1, 3, 3),
            friction_convention=pb.FrictionConvention.Name(r.friction_convention),
            margin_floor=r.margin_floor if r.HasField("margin_floor") else None,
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


class GraspClient:
    """A connection to graspd. Thread-safe; use as a context manager."""

    def __init__(self, address: str = "127.0.0.1:50051", *, timeout: float = 10.0,
                 token: Optional[str] = None, tls: bool = False,
                 root_certificates: Optional[bytes] = None):
        if tls or root_certificates is not None:
            credentials = grpc.ssl_channel_credentials(root_certificates=root_certificates)
            self._channel = grpc.secure_channel(address, credentials)
        else:
            self._channel = grpc.insecure_channel(address)
        self._stub = pb_grpc.GraspForceOptimizerStub(self._channel)
        self._health = health_pb2_grpc.HealthStub(self._channel)
        self._timeout = timeout
        self._metadata = [("authorization", f"Bearer {token}")] if token else []

    def __enter__(self) -> "GraspClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._channel.close()

    def _request(self, grasp: Grasp, force, torque, options) -> "pb.SolveRequest":
        return pb.SolveRequest(
            grasp=grasp.to_proto(),
            wrench=pb.Wrench(force=_vec3(force), torque=_vec3(torque)),
            options=_options(options),
        )

    def _call_metadata(self, grasp: Grasp):
        md = list(self._metadata)
        if grasp.id:
            md.append(("x-grasp-id", grasp.id))  # for affinity-aware proxies
        return md

    def solve(self, grasp: Grasp, force: ArrayLike = (0, 0, 0), torque: ArrayLike = (0, 0, 0), *,
              options: Union[None, dict, "pb.SolveOptions"] = None,
              timeout: Optional[float] = None) -> Solution:
        """Solves for the external wrench (force, torque): G f + f_e = 0.

        Raises GraspError (with .code and .message) when graspd rejects the
        request or cannot be reached.
        """
        request = self._request(grasp, force, torque, options)
        try:
            response = self._stub.Solve(request, timeout=timeout or self._timeout,
                                        metadata=self._call_metadata(grasp))
        except grpc.RpcError as e:
            raise GraspError(e.code(), e.details()) from None
        return Solution.from_proto(response)

    def stream_iterations(self, grasp: Grasp, force: ArrayLike = (0, 0, 0),
                          torque: ArrayLike = (0, 0, 0), *,
                          options: Union[None, dict, "pb.SolveOptions"] = None,
                          timeout: Optional[float] = None) -> Iterator[Union[Iteration, Solution]]:
        """Yields an Iteration per traced iterate, then the final Solution."""
        request = self._request(grasp, force, torque, options)
        call = self._stub.StreamIterations(request, timeout=timeout or self._timeout,
                                           metadata=self._call_metadata(grasp))
        try:
            for event in call:
                if event.HasField("iteration"):
                    it = event.iteration
                    yield Iteration(phase=pb.Phase.Name(it.phase), index=it.index,
                                    forces=_forces(it.forces), margins=_margins(it.forces),
                                    cost=it.cost, step=it.step)
                else:
                    yield Solution.from_proto(event.result)
        except grpc.RpcError as e:
            raise GraspError(e.code(), e.details()) from None
        finally:
            call.cancel()

    def health(self, service: str = "") -> str:
        """grpc.health.v1 status name, e.g. "SERVING"."""
        try:
            r = self._health.Check(health_pb2.HealthCheckRequest(service=service),
                                   timeout=self._timeout)
        except grpc.RpcError as e:
            raise GraspError(e.code(), e.details()) from None
        return health_pb2.HealthCheckResponse.ServingStatus.Name(r.status)
