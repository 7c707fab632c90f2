"""Grasp-id affinity over several graspd replicas, on the client side.

Each replica keeps its own warm-start cache, so a grasp id should keep
landing on one replica. AffinityClient ranks the replicas for every id by
rendezvous (highest-random-weight) hashing: the same id always ranks them the
same way, and when a replica is lost only the ids it held move, each to its
next-ranked replica, where it pays one cold start. Solve is idempotent (a
warm start changes the path to the optimum, not the optimum), so a call that
finds its replica UNAVAILABLE is retried on the next one.

Use it where planners see the replicas' addresses (e.g. the headless Service
graspd-replicas in deploy/k8s) and no proxy is wanted; behind HAProxy
(deploy/haproxy/haproxy.cfg, the default in deploy/) plain GraspClient is
enough: HAProxy hashes the x-grasp-id header itself (docs/deploy.md).
"""

from __future__ import annotations

import hashlib
import itertools
import threading
import time
from typing import Dict, Iterable, Iterator, List, Optional, Union

import grpc

from graspclient.client import GraspClient, GraspError, Grasp, Iteration, Solution


def _weight(address: str, grasp_id: str) -> int:
    digest = hashlib.blake2b(f"{address}\0{grasp_id}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big")


class AffinityClient:
    """Solves each grasp on the replica its id hashes to; fails over on loss.

    addresses: the replicas ("host:port"); client_options go to each
    GraspClient (timeout, token, tls, ...). A replica that answered
    UNAVAILABLE is skipped for `retry_after` seconds, then tried again.
    """

    def __init__(self, addresses: Iterable[str], *, retry_after: float = 5.0,
                 **client_options):
        self._addresses: List[str] = list(dict.fromkeys(addresses))
        if not self._addresses:
            raise ValueError("AffinityClient needs at least one replica address")
        self._clients: Dict[str, GraspClient] = {
            a: GraspClient(a, **client_options) for a in self._addresses}
        self._retry_after = retry_after
        self._down_until: Dict[str, float] = {}
        self._lock = threading.Lock()
        self._round_robin = itertools.cycle(self._addresses)  # ids left empty

    def __enter__(self) -> "AffinityClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for client in self._clients.values():
            client.close()

    def ranking(self, grasp_id: str) -> List[str]:
        """Every replica, best first, for this id (the same on every client)."""
        if not grasp_id:
            with self._lock:
                first = next(self._round_robin)
            return [first] + [a for a in self._addresses if a != first]
        return sorted(self._addresses, key=lambda a: _weight(a, grasp_id), reverse=True)

    def replica_for(self, grasp_id: str) -> str:
        """The replica a call for this id goes to now (skipping replicas down)."""
        return self._candidates(grasp_id)[0]

    def _candidates(self, grasp_id: str) -> List[str]:
        ranked = self.ranking(grasp_id)
        now = time.monotonic()
        with self._lock:
            up = [a for a in ranked if self._down_until.get(a, 0.0) <= now]
        # All marked down: try them anyway, best first (one may be back).
        return up or ranked

    def _mark(self, address: str, up: bool) -> None:
        with self._lock:
            if up:
                self._down_until.pop(address, None)
            else:
                self._down_until[address] = time.monotonic() + self._retry_after

    @staticmethod
    def _unreachable(failures: List[str]) -> GraspError:
        return GraspError(grpc.StatusCode.UNAVAILABLE,
                          "no graspd replica reachable (" + "; ".join(failures) + ")")

    def solve(self, grasp: Grasp, force=(0, 0, 0), torque=(0, 0, 0), *,
              options=None, timeout: Optional[float] = None) -> Solution:
        """GraspClient.solve on the id's replica; the next one if it is lost."""
        failures = []
        for address in self._candidates(grasp.id):
            try:
                solution = self._clients[address].solve(grasp, force, torque,
                                                        options=options, timeout=timeout)
            except GraspError as e:
                if e.code != grpc.StatusCode.UNAVAILABLE:
                    raise  # the request's own fault, or a deadline: not retried
                self._mark(address, up=False)
                failures.append(f"{address}: {e.message}")
                continue
            self._mark(address, up=True)
            return solution
        raise self._unreachable(failures)

    def stream_iterations(self, grasp: Grasp, force=(0, 0, 0), torque=(0, 0, 0), *,
                          options=None, timeout: Optional[float] = None
                          ) -> Iterator[Union[Iteration, Solution]]:
        """GraspClient.stream_iterations on the id's replica. A replica found
        UNAVAILABLE before its first event is replaced by the next one; once
        events have arrived, a failure is raised (a restarted stream would
        repeat them)."""
        failures = []
        for address in self._candidates(grasp.id):
            stream = self._clients[address].stream_iterations(
                grasp, force, torque, options=options, timeout=timeout)
            try:
                first = next(stream)
            except StopIteration:
                return
            except GraspError as e:
                if e.code != grpc.StatusCode.UNAVAILABLE:
                    raise
                self._mark(address, up=False)
                failures.append(f"{address}: {e.message}")
                continue
            self._mark(address, up=True)
            yield first
            yield from stream
            return
        raise self._unreachable(failures)
