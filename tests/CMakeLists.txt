find_package(GTest REQUIRED)
include(GoogleTest)

# Grasps and the dense reference flow, shared by tests and benchmarks.
add_library(grasp_test_support support/grasps.cc support/dense_flow.cc)
target_include_directories(grasp_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(grasp_test_support PUBLIC grasp::core)

add_executable(core_tests
  core/grasp_model_test.cc
  core/safety_margin_test.cc
  core/initial_values_test.cc
  core/max_margin_test.cc
  core/gradient_flow_test.cc
  core/newton_test.cc
  core/random_grasp_test.cc
  core/warm_start_test.cc
  core/solver_reuse_test.cc
  core/bad_input_test.cc
  core/friction_cone_test.cc
  core/robot_answers_test.cc
  core/dual_certificate_test.cc
  core/small_lu_test.cc
  core/log_sum_test.cc
  core/block_kkt_test.cc)
target_link_libraries(core_tests PRIVATE grasp_test_support GTest::gtest_main)
# White-box tests of the core's internals.
target_include_directories(core_tests PRIVATE ${CMAKE_SOURCE_DIR}/core/src)
gtest_discover_tests(core_tests DISCOVERY_TIMEOUT 60)

# Its own binary: it counts malloc, which it replaces.
add_executable(allocation_tests core/allocation_test.cc)
target_link_libraries(allocation_tests PRIVATE grasp_test_support GTest::gtest_main)
gtest_discover_tests(allocation_tests DISCOVERY_TIMEOUT 60)

add_subdirectory(client)

if(GRASPD_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()

# graspd end to end: real servers on loopback ports.
add_library(graspd_test_support STATIC server/graspd_process.cc server/requests.cc)
target_link_libraries(graspd_test_support PUBLIC grasp::convert GTest::gtest)
target_compile_definitions(graspd_test_support PUBLIC
  GRASPD_BINARY="$<TARGET_FILE:graspd>"
  TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data")
add_dependencies(graspd_test_support graspd)

add_executable(graspd_tests server/graspd_test.cc server/callback_solve_test.cc)
target_link_libraries(graspd_tests PRIVATE graspd_test_support grasp_reflection_client_proto
  GTest::gtest_main)
gtest_discover_tests(graspd_tests TEST_PREFIX "graspd." DISCOVERY_TIMEOUT 60
  PROPERTIES TIMEOUT 120)

# SolveBatch and SolveStream end to end.
add_executable(graspd_batch_tests server/batch_stream_test.cc)
target_link_libraries(graspd_batch_tests PRIVATE graspd_test_support GTest::gtest_main)
gtest_discover_tests(graspd_batch_tests TEST_PREFIX "graspd." DISCOVERY_TIMEOUT 60
  PROPERTIES TIMEOUT 180)

# What a public-facing graspd must survive: slow and stalled readers, many
# streams, hostile HTTP, undecodable bodies, drain under refused traffic,
# warm starts across callers, log injection.
add_executable(graspd_hardening_tests
  server/drain_test.cc
  server/http_port_test.cc
  server/request_limits_test.cc
  server/slow_reader_test.cc
  server/warm_start_policy_test.cc)
target_link_libraries(graspd_hardening_tests PRIVATE graspd_test_support GTest::gtest_main)
gtest_discover_tests(graspd_hardening_tests TEST_PREFIX "graspd." DISCOVERY_TIMEOUT 60
  PROPERTIES TIMEOUT 180)

# WatchTraces: other callers' traffic, filtered, sampled, bounded.
add_executable(graspd_watch_tests server/watch_traces_test.cc)
target_link_libraries(graspd_watch_tests PRIVATE graspd_test_support GTest::gtest_main)
gtest_discover_tests(graspd_watch_tests TEST_PREFIX "graspd." DISCOVERY_TIMEOUT 60
  PROPERTIES TIMEOUT 300)

# pytest suites (Debian's python3-pytest; /usr/bin/python3 is the interpreter
# that has Debian's python3-grpcio), each against real graspd processes.
function(graspd_pytest name folder timeout)
  if(NOT TARGET graspclient)
    return()
  endif()
  add_test(NAME ${name}
    COMMAND /usr/bin/python3 -m pytest -q -p no:cacheprovider ${CMAKE_SOURCE_DIR}/${folder})
  set_tests_properties(${name} PROPERTIES TIMEOUT ${timeout} ${ARGN}
    ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;GRASPD_BINARY=$<TARGET_FILE:graspd>;GRASPCTL_BINARY=$<TARGET_FILE:graspctl>")
endfunction()

# The Python client.
graspd_pytest(python_client client/python/tests 300)
# graspctl bench against real graspd processes.
graspd_pytest(graspctl_bench tests/client/test_graspctl_bench.py 300)
# graspctl's command line: --help per command, --cold-start, solve --requests.
graspd_pytest(graspctl_cli tests/client/test_graspctl_cli.py 300)
# graspctl watch (WatchTraces) against real graspd processes.
graspd_pytest(graspctl_watch tests/client/test_graspctl_watch.py 300)
# The Grafana dashboard's queries against a real Prometheus scraping graspd.
graspd_pytest(grafana_dashboard_queries tests/deploy 300)
# Pictures: graspctl's HTML report and graspd's live view in headless
# Chromium, the SVG report from gnuplot.
graspd_pytest(pictures_in_chromium tests/pictures 600 RUN_SERIAL TRUE)

# The Node.js client (node --test); tests/run.sh installs its locked npm
# dependencies first.
find_program(NODE node)
find_program(NPM npm)
if(NODE AND EXISTS ${CMAKE_SOURCE_DIR}/client/node/node_modules/@grpc/grpc-js)
  add_test(NAME node_client COMMAND ${NODE} --test ${CMAKE_SOURCE_DIR}/client/node/test/)
  set_tests_properties(node_client PROPERTIES
    ENVIRONMENT "GRASPD_BINARY=$<TARGET_FILE:graspd>" TIMEOUT 120)
endif()
# The npm package: `npm pack`, the tarball installed into a temporary project
# (dependencies from the npm registry), used from there against graspd.
if(NODE AND NPM)
  add_test(NAME node_client_package
    COMMAND ${NODE} --test ${CMAKE_SOURCE_DIR}/client/node/pack-test/)
  set_tests_properties(node_client_package PROPERTIES
    ENVIRONMENT "GRASPD_BINARY=$<TARGET_FILE:graspd>;NPM=${NPM}" TIMEOUT 600)
endif()


# deploy/k8s: rendered with kubectl kustomize (offline) and cross-checked.
graspd_pytest(k8s_manifests tests/manifests 120)

# HAProxy (deploy/haproxy/haproxy.cfg) in front of three graspd processes:
# affinity on the grasp id, a replica killed, the health check.
find_program(HAPROXY haproxy PATHS /usr/sbin)
if(HAPROXY AND TARGET graspclient)
  graspd_pytest(proxy_affinity tests/proxy 600)
  set_property(TEST proxy_affinity APPEND PROPERTY ENVIRONMENT "HAPROXY_BINARY=${HAPROXY}")
else()
  message(STATUS "haproxy not found (deploy/install-deps.sh installs it): no proxy_affinity test")
endif()

# The container image (built from a debootstrapped base, no registry), run
# with --cpus 2 --memory 256m, drained by SIGTERM; then deploy/compose.yaml
# with Prometheus. Needs root and podman; minutes on a fresh machine.
find_program(PODMAN podman)
find_program(BUILDAH buildah)
find_program(DEBOOTSTRAP debootstrap)
find_program(PODMAN_COMPOSE podman-compose)
execute_process(COMMAND id -u OUTPUT_VARIABLE USER_ID OUTPUT_STRIP_TRAILING_WHITESPACE)
if(PODMAN AND BUILDAH AND DEBOOTSTRAP AND PODMAN_COMPOSE AND USER_ID STREQUAL "0")
  add_test(NAME container_smoke
    COMMAND bash ${CMAKE_SOURCE_DIR}/tests/container/smoke_test.sh ${CMAKE_BINARY_DIR})
  set_tests_properties(container_smoke PROPERTIES TIMEOUT 2400 RUN_SERIAL TRUE)
else()
  message(STATUS "podman, buildah, debootstrap or podman-compose missing (or not root): "
                 "no container_smoke test")
endif()

# deploy/k8s's graspd Deployment run by `podman kube play` (image from
# deploy/build-image.sh): non-root pods, gRPC probes, a solve through the
# pod's port, drained by `podman kube down`. Root, podman and kubectl.
find_program(KUBECTL kubectl)
if(PODMAN AND BUILDAH AND DEBOOTSTRAP AND KUBECTL AND USER_ID STREQUAL "0")
  add_test(NAME kube_play
    COMMAND bash ${CMAKE_SOURCE_DIR}/tests/k8s/kube_play_test.sh ${CMAKE_BINARY_DIR})
  set_tests_properties(kube_play PROPERTIES TIMEOUT 2400 RUN_SERIAL TRUE)
else()
  message(STATUS "podman, buildah, debootstrap or kubectl missing (or not root): "
                 "no kube_play test")
endif()

# graspd's parts on their own (cache, admission, logging, policies).
add_executable(server_unit_tests
  server/admission_test.cc
  server/bearer_auth_test.cc
  server/config_test.cc
  server/inline_policy_test.cc
  server/live_view_policy_test.cc
  server/log_text_test.cc
  server/solve_service_test.cc
  server/stall_watchdog_test.cc
  server/status_table_test.cc
  server/trace_hub_test.cc
  server/warm_start_cache_test.cc)
# (graspd_test_support for its parsing of the metrics text; it also sets
# TEST_DATA_DIR.)
target_link_libraries(server_unit_tests PRIVATE graspd_lib grasp_test_support graspd_test_support
  GTest::gtest_main)
gtest_discover_tests(server_unit_tests TEST_PREFIX "server." DISCOVERY_TIMEOUT 60
  PROPERTIES TIMEOUT 60)

# The fuzz targets, briefly: tests/fuzz/run.sh builds them with clang and
# the sanitizers in a tree of their own (build/fuzz, one build job beside
# the other tests), then each runs 20 s on the seed corpus. Longer runs:
# `bash tests/fuzz/run.sh 300 all`.
find_program(CLANGXX clang++)
if(CLANGXX)
  set(FUZZ_ENVIRONMENT "FUZZ_BUILD_DIR=${CMAKE_BINARY_DIR}/fuzz;FUZZ_JOBS=1")
  add_test(NAME fuzz_build COMMAND bash ${CMAKE_SOURCE_DIR}/tests/fuzz/run.sh 0 all)
  set_tests_properties(fuzz_build PROPERTIES FIXTURES_SETUP fuzz_targets
    RESOURCE_LOCK fuzz_tree TIMEOUT 2400 ENVIRONMENT "${FUZZ_ENVIRONMENT}")
  foreach(target solve_request solve_service)
    add_test(NAME fuzz_${target}
      COMMAND bash ${CMAKE_SOURCE_DIR}/tests/fuzz/run.sh 20 ${target}_fuzzer)
    set_tests_properties(fuzz_${target} PROPERTIES FIXTURES_REQUIRED fuzz_targets
      RESOURCE_LOCK fuzz_tree TIMEOUT 600 ENVIRONMENT "${FUZZ_ENVIRONMENT}")
  endforeach()
else()
  message(STATUS "clang++ not found (deploy/install-deps.sh installs it): no fuzz tests")
endif()
