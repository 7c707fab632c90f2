"""A stand-in for graspd that refuses the first calls as graspd does at
capacity, for the clients' retry tests: Solve and SolveBatch are answered
RESOURCE_EXHAUSTED `refusals` times (each attempt counted), with gRPC's "do
not retry" pushback when `final` is set (graspd's mark on refusals that
would fail again), then OPTIMAL. graspd itself cannot be made to refuse on
cue: its capacity refusals depend on timing.

    with RefusingServer(refusals=2) as s: ... s.address, s.attempts
"""

import threading
from concurrent import futures

import grpc

# The generated stubs: the installed client's, or the build's copy.
from graspclient._proto import pb

PUSHBACK = ("grpc-retry-pushback-ms", "-1")
MESSAGE = "server at capacity (stand-in for graspd's admission refusal)"


class RefusingServer:
    def __init__(self, refusals: int, final: bool = False):
        self.refusals, self.final = refusals, final
        self.attempts = {"Solve": 0, "SolveBatch": 0}
        self._lock = threading.Lock()
        service = pb.DESCRIPTOR.services_by_name["GraspForceOptimizer"].full_name
        handlers = {
            "Solve": grpc.unary_unary_rpc_method_handler(
                lambda request, context: self._answer("Solve", context, self._solved()),
                request_deserializer=pb.SolveRequest.FromString,
                response_serializer=pb.SolveResponse.SerializeToString),
            "SolveBatch": grpc.unary_unary_rpc_method_handler(
                lambda request, context: self._answer(
                    "SolveBatch", context,
                    pb.SolveBatchResponse(responses=[self._solved() for _ in request.requests])),
                request_deserializer=pb.SolveBatchRequest.FromString,
                response_serializer=pb.SolveBatchResponse.SerializeToString),
        }
        self._server = grpc.server(futures.ThreadPoolExecutor(max_workers=4))
        self._server.add_generic_rpc_handlers(
            (grpc.method_handlers_generic_handler(service, handlers),))
        self.port = self._server.add_insecure_port("127.0.0.1:0")
        self.address = f"127.0.0.1:{self.port}"

    @staticmethod
    def _solved():
        return pb.SolveResponse(status=pb.OPTIMAL, cost=1.0)

    def _answer(self, rpc, context, response):
        with self._lock:
            self.attempts[rpc] += 1
            refuse = self.attempts[rpc] <= self.refusals
        if refuse:
            if self.final:
                context.set_trailing_metadata((PUSHBACK,))
            context.abort(grpc.StatusCode.RESOURCE_EXHAUSTED, MESSAGE)
        return response

    def __enter__(self):
        self._server.start()
        return self

    def __exit__(self, *exc):
        self._server.stop(grace=None)

