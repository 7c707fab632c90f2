# graspclient: the Python package, assembled in ${CMAKE_BINARY_DIR}/python
# (sources plus stubs generated from the proto by Debian's protoc and
# grpc_python_plugin). Use it with PYTHONPATH=build/python.
find_program(GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(NOT GRPC_PYTHON_PLUGIN)
  message(STATUS "grpc_python_plugin not found: the Python client is not built")
  return()
endif()

set(PY_OUT ${CMAKE_BINARY_DIR}/python)
set(PY_GEN ${PY_OUT}/graspclient/_generated)
set(PY_SOURCES
  ${CMAKE_CURRENT_SOURCE_DIR}/graspclient/__init__.py
  ${CMAKE_CURRENT_SOURCE_DIR}/graspclient/affinity.py
  ${CMAKE_CURRENT_SOURCE_DIR}/graspclient/_proto.py
  ${CMAKE_CURRENT_SOURCE_DIR}/graspclient/client.py)
# The health proto is generated under grpc_health/ so that its Python
# package does not shadow grpcio's own 'grpc' (the proto package stays
# grpc.health.v1 on the wire).
set(HEALTH_COPY ${CMAKE_CURRENT_BINARY_DIR}/protos/grpc_health/v1/health.proto)

add_custom_command(
  OUTPUT ${PY_GEN}/grasp/v1/grasp_pb2.py ${PY_GEN}/grasp/v1/grasp_pb2_grpc.py
         ${PY_GEN}/grpc_health/v1/health_pb2.py ${PY_GEN}/grpc_health/v1/health_pb2_grpc.py
  COMMAND ${CMAKE_COMMAND} -E make_directory ${PY_GEN} ${CMAKE_CURRENT_BINARY_DIR}/protos/grpc_health/v1
  COMMAND ${CMAKE_COMMAND} -E copy ${GRPC_PROTO_DIR}/grpc/health/v1/health.proto ${HEALTH_COPY}
  COMMAND protobuf::protoc --proto_path=${CMAKE_SOURCE_DIR}/proto
          --python_out=${PY_GEN} --grpc_python_out=${PY_GEN}
          --plugin=protoc-gen-grpc_python=${GRPC_PYTHON_PLUGIN}
          ${CMAKE_SOURCE_DIR}/proto/grasp/v1/grasp.proto
  COMMAND protobuf::protoc --proto_path=${CMAKE_CURRENT_BINARY_DIR}/protos
          --python_out=${PY_GEN} --grpc_python_out=${PY_GEN}
          --plugin=protoc-gen-grpc_python=${GRPC_PYTHON_PLUGIN}
          ${HEALTH_COPY}
  DEPENDS ${CMAKE_SOURCE_DIR}/proto/grasp/v1/grasp.proto ${GRPC_PROTO_DIR}/grpc/health/v1/health.proto
  COMMENT "Generating Python stubs for graspclient")

add_custom_command(
  OUTPUT ${PY_OUT}/graspclient/client.py
  COMMAND ${CMAKE_COMMAND} -E make_directory ${PY_OUT}/graspclient
  COMMAND ${CMAKE_COMMAND} -E copy ${PY_SOURCES} ${PY_OUT}/graspclient/
  DEPENDS ${PY_SOURCES}
  COMMENT "Assembling the graspclient package")

add_custom_target(graspclient ALL
  DEPENDS ${PY_OUT}/graspclient/client.py ${PY_GEN}/grasp/v1/grasp_pb2.py)
