"""graspclient on grpc.aio, for planners that are asyncio programs.

The same API as graspclient.GraspClient, with coroutines:

    from graspclient import Grasp
    from graspclient.aio import GraspClient

    async def rank(grasps, load):
        async with GraspClient("127.0.0.1:50051") as client:
            return await client.solve_many(grasps, load, options={"reportQuality": True})

Create the client inside the running event loop (grpc.aio channels belong
to one loop).
"""

from __future__ import annotations

from typing import AsyncIterable, AsyncIterator, Iterable, List, Optional, Sequence, Union

import grpc
import grpc.aio

from graspclient.client import (
    DEFAULT_BATCH_BYTES,
    DEFAULT_BATCH_LIMIT,
    DEFAULT_RETRIES,
    ArrayLike,
    ClientBase,
    Grasp,
    GraspError,
    Iteration,
    ManyOptions,
    Options,
    Solution,
    StreamItem,
    StreamRequests,
    batch_solutions,
    call_metadata,
    health_name,
    health_request,
    iteration_or_solution,
    solve_request,
)

__all__ = ["GraspClient"]


class GraspClient(ClientBase):
    """An asyncio connection to graspd; use as an async context manager."""

    def __init__(self, address: str = "127.0.0.1:50051", *, timeout: float = 10.0,
                 token: Optional[str] = None, tls: bool = False,
                 root_certificates: Optional[bytes] = None,
                 batch_limit: int = DEFAULT_BATCH_LIMIT,
                 batch_bytes: int = DEFAULT_BATCH_BYTES, retries: int = DEFAULT_RETRIES):
        self._connect(grpc.aio, address, timeout, token, tls, root_certificates, batch_limit,
                      batch_bytes, retries)

    async def __aenter__(self) -> "GraspClient":
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    async def close(self) -> None:
        await self._channel.close()

    async def solve(self, grasp: Grasp, force: ArrayLike = (0, 0, 0),
                    torque: ArrayLike = (0, 0, 0), *, options: Options = None,
                    timeout: Optional[float] = None) -> Solution:
        """As graspclient.GraspClient.solve."""
        request = solve_request(grasp, force, torque, options)
        try:
            response = await self._stub.Solve(request, timeout=timeout or self._timeout,
                                              metadata=call_metadata(self._token, grasp.id))
        except grpc.RpcError as e:
            raise GraspError.from_rpc(e) from None
        return Solution.from_proto(response)

    async def solve_many(self, grasps: Union[Grasp, Sequence[Grasp]], forces: ArrayLike,
                         torques: Optional[ArrayLike] = None, *, options: ManyOptions = None,
                         timeout: Optional[float] = None) -> List[Solution]:
        """As graspclient.GraspClient.solve_many: one SolveBatch call per
        batch_limit items, a Solution per item in order."""
        solutions: List[Solution] = []
        for batch in self._batches(grasps, forces, torques, options):
            try:
                response = await self._solve_batch(batch.data, timeout=timeout or self._timeout,
                                                   metadata=call_metadata(self._token))
            except grpc.RpcError as e:
                raise GraspError.from_rpc(e) from None
            solutions.extend(batch_solutions(batch.items, response))
        return solutions

    async def solve_stream(self, items: Union[Iterable[StreamItem], AsyncIterable[StreamItem]],
                           *, options: Options = None,
                           timeout: Optional[float] = None) -> AsyncIterator[Solution]:
        """As graspclient.GraspClient.solve_stream; items may be an async
        iterable too."""
        requests = StreamRequests(items, options)
        call = self._stub.SolveStream(requests.__aiter__(), timeout=timeout,
                                      metadata=call_metadata(self._token))
        try:
            async for response in call:
                yield Solution.lazy(response)
        except grpc.RpcError as e:
            raise GraspError.from_rpc(e) from None
        finally:
            call.cancel()
        requests.raise_failure()

    async def stream_iterations(self, grasp: Grasp, force: ArrayLike = (0, 0, 0),
                                torque: ArrayLike = (0, 0, 0), *, options: Options = None,
                                timeout: Optional[float] = None
                                ) -> AsyncIterator[Union[Iteration, Solution]]:
        """Yields an Iteration per traced iterate, then the final Solution."""
        request = solve_request(grasp, force, torque, options)
        call = self._stub.StreamIterations(request, timeout=timeout or self._timeout,
                                           metadata=call_metadata(self._token, grasp.id))
        try:
            async for event in call:
                yield iteration_or_solution(event)
        except grpc.RpcError as e:
            raise GraspError.from_rpc(e) from None
        finally:
            call.cancel()

    async def health(self, service: str = "") -> str:
        """grpc.health.v1 status name, e.g. "SERVING"."""
        try:
            r = await self._health.Check(health_request(service), timeout=self._timeout)
        except grpc.RpcError as e:
            raise GraspError.from_rpc(e) from None
        return health_name(r)
