"""The stubs generated from proto/grasp/v1/grasp.proto and the gRPC health
proto, in the private package graspclient._pb (stubgen.py writes it at build
time: pip install, or the CMake target 'graspclient' for build/python)."""

try:
    from graspclient._pb.grasp.v1 import grasp_pb2 as pb
    from graspclient._pb.grasp.v1 import grasp_pb2_grpc as pb_grpc
    from graspclient._pb.grpc.health.v1 import health_pb2, health_pb2_grpc
except ImportError as e:  # a source checkout used without building
    raise ImportError(
        "graspclient's generated stubs are missing: pip install ./client/python, or build "
        "the 'graspclient' target (cmake --build build --target graspclient) and use "
        "build/python on PYTHONPATH") from e

__all__ = ["pb", "pb_grpc", "health_pb2", "health_pb2_grpc"]
