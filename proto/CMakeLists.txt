# grasp::proto — code generated from grasp/v1/grasp.proto (messages and the
# gRPC service), in one library so that it is generated and compiled once.
find_program(GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)

set(GRASP_PROTO ${CMAKE_CURRENT_SOURCE_DIR}/grasp/v1/grasp.proto)
set(GEN_DIR ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(GEN_SRCS
  ${GEN_DIR}/grasp/v1/grasp.pb.cc
  ${GEN_DIR}/grasp/v1/grasp.grpc.pb.cc)
set(GEN_HDRS
  ${GEN_DIR}/grasp/v1/grasp.pb.h
  ${GEN_DIR}/grasp/v1/grasp.grpc.pb.h)

add_custom_command(
  OUTPUT ${GEN_SRCS} ${GEN_HDRS}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${GEN_DIR}
  COMMAND protobuf::protoc
    --proto_path=${CMAKE_CURRENT_SOURCE_DIR}
    --cpp_out=${GEN_DIR}
    --grpc_out=${GEN_DIR}
    --plugin=protoc-gen-grpc=${GRPC_CPP_PLUGIN}
    ${GRASP_PROTO}
  DEPENDS ${GRASP_PROTO}
  COMMENT "Generating C++ code from grasp/v1/grasp.proto")

# The standard health-checking protocol, for graspctl health and the tests
# (Debian's grpc-proto package).
find_path(GRPC_PROTO_DIR grpc/health/v1/health.proto
  PATHS /usr/share/grpc-proto REQUIRED)
set(HEALTH_PROTO ${GRPC_PROTO_DIR}/grpc/health/v1/health.proto)
set(HEALTH_SRCS
  ${GEN_DIR}/grpc/health/v1/health.pb.cc
  ${GEN_DIR}/grpc/health/v1/health.grpc.pb.cc)
add_custom_command(
  OUTPUT ${HEALTH_SRCS}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${GEN_DIR}
  COMMAND protobuf::protoc
    --proto_path=${GRPC_PROTO_DIR}
    --cpp_out=${GEN_DIR}
    --grpc_out=${GEN_DIR}
    --plugin=protoc-gen-grpc=${GRPC_CPP_PLUGIN}
    ${HEALTH_PROTO}
  DEPENDS ${HEALTH_PROTO}
  COMMENT "Generating C++ code from grpc/health/v1/health.proto")

add_library(grasp_proto ${GEN_SRCS} ${GEN_HDRS} ${HEALTH_SRCS})
add_library(grasp::proto ALIAS grasp_proto)
target_include_directories(grasp_proto PUBLIC ${GEN_DIR})
target_link_libraries(grasp_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

# grasp::convert — grasp.v1 messages <-> the core's types, shared by graspctl
# and graspd so that the offline and remote answers are the same.
add_library(grasp_convert convert/conversion.cc)
add_library(grasp::convert ALIAS grasp_convert)
target_include_directories(grasp_convert PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(grasp_convert PUBLIC grasp::proto grasp::core)

# Reflection client stubs (v1alpha, what libgrpc++ 1.51 serves), for tests
# only: graspd's reflection library already holds these descriptors.
set(REFLECTION_PROTO ${GRPC_PROTO_DIR}/grpc/reflection/v1alpha/reflection.proto)
set(REFLECTION_SRCS
  ${GEN_DIR}/grpc/reflection/v1alpha/reflection.pb.cc
  ${GEN_DIR}/grpc/reflection/v1alpha/reflection.grpc.pb.cc)
add_custom_command(
  OUTPUT ${REFLECTION_SRCS}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${GEN_DIR}
  COMMAND protobuf::protoc
    --proto_path=${GRPC_PROTO_DIR}
    --cpp_out=${GEN_DIR}
    --grpc_out=${GEN_DIR}
    --plugin=protoc-gen-grpc=${GRPC_CPP_PLUGIN}
    ${REFLECTION_PROTO}
  DEPENDS ${REFLECTION_PROTO}
  COMMENT "Generating C++ code from grpc/reflection/v1alpha/reflection.proto")
add_library(grasp_reflection_client_proto EXCLUDE_FROM_ALL ${REFLECTION_SRCS})
target_include_directories(grasp_reflection_client_proto PUBLIC ${GEN_DIR})
target_link_libraries(grasp_reflection_client_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
