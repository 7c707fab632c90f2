# The libFuzzer targets (clang only): configure with
#   CXX=clang++ cmake -S . -B build-fuzz -DGRASPD_FUZZ=ON
# (tests/fuzz/run.sh does it all).
#
# solve_request_fuzzer: bytes -> SolveRequest -> validation -> the core.
add_executable(solve_request_fuzzer solve_request_fuzzer.cc)
target_link_libraries(solve_request_fuzzer PRIVATE grasp::convert)
target_compile_options(solve_request_fuzzer PRIVATE -fsanitize=fuzzer)
target_link_options(solve_request_fuzzer PRIVATE -fsanitize=fuzzer)

# solve_service_fuzzer: bytes -> SolveRequest -> graspd's SolveService
# (limits, warm-start cache, solve, metrics) without a transport.
add_executable(solve_service_fuzzer solve_service_fuzzer.cc)
target_link_libraries(solve_service_fuzzer PRIVATE graspd_lib)
target_compile_options(solve_service_fuzzer PRIVATE -fsanitize=fuzzer)
target_link_options(solve_service_fuzzer PRIVATE -fsanitize=fuzzer)
