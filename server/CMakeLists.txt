# graspd — the gRPC service.
find_package(spdlog REQUIRED)
find_package(prometheus-cpp CONFIG REQUIRED)
find_package(civetweb CONFIG REQUIRED)

add_library(graspd_lib
  src/admission.cc
  src/bearer_auth.cc
  src/config.cc
  src/grasp_service.cc
  src/http_server.cc
  src/live_view_policy.cc
  src/logging.cc
  src/metrics.cc
  src/solve_service.cc
  src/solver_pool.cc
  src/solver_slots.cc
  src/stall_watchdog.cc
  src/trace_hub.cc
  src/warm_start_cache.cc)
target_include_directories(graspd_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(graspd_lib PUBLIC grasp::convert grasp::web_assets spdlog::spdlog
  prometheus-cpp::core civetweb::civetweb-cpp)
# CLI11 (the flags) only in config.cc.
target_link_libraries(graspd_lib PRIVATE grasp::cli)
target_compile_options(graspd_lib PRIVATE -Wall -Wextra)

add_executable(graspd src/main.cc)
target_link_libraries(graspd PRIVATE graspd_lib gRPC::grpc++_reflection)
target_compile_options(graspd PRIVATE -Wall -Wextra)
install(TARGETS graspd RUNTIME DESTINATION bin)
