# The libFuzzer target (clang only): configure with
#   CXX=clang++ cmake -S . -B build-fuzz -DGRASPD_FUZZ=ON
# (tests/fuzz/run.sh does it all).
add_executable(solve_request_fuzzer solve_request_fuzzer.cc)
target_link_libraries(solve_request_fuzzer PRIVATE grasp::convert)
target_compile_options(solve_request_fuzzer PRIVATE -fsanitize=fuzzer)
target_link_options(solve_request_fuzzer PRIVATE -fsanitize=fuzzer)
