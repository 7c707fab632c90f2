# grasp::proto — code generated from grasp/v1/grasp.proto (messages and the
# gRPC service) and from the standard health protocol, in one library so that
# it is generated and compiled once.
find_program(GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)
set(GEN_DIR ${CMAKE_CURRENT_BINARY_DIR}/gen)

# grasp_generate(<out-var> <import-dir> <proto relative to import-dir>)
# Adds the protoc command for messages and gRPC stubs; <out-var> gets the
# generated sources.
function(grasp_generate out_var import_dir proto)
  string(REGEX REPLACE "\\.proto$" "" stem ${proto})
  set(outputs ${GEN_DIR}/${stem}.pb.cc ${GEN_DIR}/${stem}.pb.h
              ${GEN_DIR}/${stem}.grpc.pb.cc ${GEN_DIR}/${stem}.grpc.pb.h)
  add_custom_command(
    OUTPUT ${outputs}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${GEN_DIR}
    COMMAND protobuf::protoc --proto_path=${import_dir} --cpp_out=${GEN_DIR}
            --grpc_out=${GEN_DIR} --plugin=protoc-gen-grpc=${GRPC_CPP_PLUGIN}
            ${import_dir}/${proto}
    DEPENDS ${import_dir}/${proto}
    COMMENT "Generating C++ code from ${proto}")
  set(${out_var} ${outputs} PARENT_SCOPE)
endfunction()

# The standard protocols from Debian's grpc-proto package.
find_path(GRPC_PROTO_DIR grpc/health/v1/health.proto PATHS /usr/share/grpc-proto REQUIRED)

grasp_generate(GRASP_SRCS ${CMAKE_CURRENT_SOURCE_DIR} grasp/v1/grasp.proto)
grasp_generate(HEALTH_SRCS ${GRPC_PROTO_DIR} grpc/health/v1/health.proto)
add_library(grasp_proto ${GRASP_SRCS} ${HEALTH_SRCS})
add_library(grasp::proto ALIAS grasp_proto)
target_include_directories(grasp_proto PUBLIC ${GEN_DIR})
target_link_libraries(grasp_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

# Reflection client stubs (v1alpha, what libgrpc++ 1.51 serves), for tests
# only: graspd's reflection library already holds these descriptors.
grasp_generate(REFLECTION_SRCS ${GRPC_PROTO_DIR} grpc/reflection/v1alpha/reflection.proto)
add_library(grasp_reflection_client_proto EXCLUDE_FROM_ALL ${REFLECTION_SRCS})
target_include_directories(grasp_reflection_client_proto PUBLIC ${GEN_DIR})
target_link_libraries(grasp_reflection_client_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

# grasp::convert — grasp.v1 messages <-> the core's types, shared by graspctl
# and graspd so that the offline and remote answers are the same.
add_library(grasp_convert convert/conversion.cc convert/grpc_status.cc convert/status_table.cc
  convert/solve_step.cc)
add_library(grasp::convert ALIAS grasp_convert)
target_include_directories(grasp_convert PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(grasp_convert PUBLIC grasp::proto grasp::core)
