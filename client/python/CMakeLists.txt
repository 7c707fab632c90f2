# graspclient: the Python package, assembled in ${CMAKE_BINARY_DIR}/python
# (sources plus stubs that stubgen.py generates from the proto with Debian's
# protoc and grpc_python_plugin into the private package graspclient._pb, as
# pip install does). Use it with PYTHONPATH=build/python.
find_program(GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(NOT GRPC_PYTHON_PLUGIN)
  message(STATUS "grpc_python_plugin not found: the Python client is not built")
  return()
endif()
find_program(GRASP_PYTHON3 NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT GRASP_PYTHON3)
  find_program(GRASP_PYTHON3 NAMES python3)
endif()
if(NOT GRASP_PYTHON3)
  # The container image's build stage has the compilers but no Python.
  message(STATUS "python3 not found: the Python client is not built")
  return()
endif()

set(PY_OUT ${CMAKE_BINARY_DIR}/python)
set(PY_PB ${PY_OUT}/graspclient/_pb)
file(GLOB PY_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/graspclient/*.py)

add_custom_command(
  OUTPUT ${PY_PB}/grasp/v1/grasp_pb2.py ${PY_PB}/grasp/v1/grasp_pb2_grpc.py
         ${PY_PB}/grpc/health/v1/health_pb2.py ${PY_PB}/grpc/health/v1/health_pb2_grpc.py
  COMMAND ${GRASP_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/stubgen.py --out ${PY_PB}
          --protoc $<TARGET_FILE:protobuf::protoc> --plugin ${GRPC_PYTHON_PLUGIN}
          --grasp-proto-root ${CMAKE_SOURCE_DIR}/proto --health-proto-root ${GRPC_PROTO_DIR}
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/stubgen.py ${CMAKE_SOURCE_DIR}/proto/grasp/v1/grasp.proto
          ${GRPC_PROTO_DIR}/grpc/health/v1/health.proto
  COMMENT "Generating Python stubs for graspclient (graspclient._pb)")

add_custom_command(
  OUTPUT ${PY_OUT}/graspclient/client.py
  COMMAND ${CMAKE_COMMAND} -E make_directory ${PY_OUT}/graspclient
  COMMAND ${CMAKE_COMMAND} -E copy ${PY_SOURCES} ${PY_OUT}/graspclient/
  DEPENDS ${PY_SOURCES}
  COMMENT "Assembling the graspclient package")

add_custom_target(graspclient ALL
  DEPENDS ${PY_OUT}/graspclient/client.py ${PY_PB}/grasp/v1/grasp_pb2.py)
