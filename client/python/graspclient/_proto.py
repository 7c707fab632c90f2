"""Loads the stubs generated from proto/grasp/v1/grasp.proto at build time.

The build writes them to graspclient/_generated/ (protoc with Debian's
grpc_python_plugin); the generated modules import each other as the
top-level package ``grasp.v1``, so that folder goes on sys.path here.
"""

import os
import sys

_GENERATED = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_generated")
if not os.path.isdir(os.path.join(_GENERATED, "grasp", "v1")):
    raise ImportError(
        "graspclient's generated stubs are missing: build the 'graspclient' target "
        "(cmake --build build --target graspclient) and use build/python on PYTHONPATH")
if _GENERATED not in sys.path:
    sys.path.insert(0, _GENERATED)

from grasp.v1 import grasp_pb2 as pb  # noqa: E402
from grasp.v1 import grasp_pb2_grpc as pb_grpc  # noqa: E402
from grpc_health.v1 import health_pb2, health_pb2_grpc  # noqa: E402

__all__ = ["pb", "pb_grpc", "health_pb2", "health_pb2_grpc"]
