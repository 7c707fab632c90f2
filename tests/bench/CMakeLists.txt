add_executable(core_benchmark core_benchmark.cc)
target_link_libraries(core_benchmark PRIVATE grasp_test_support benchmark::benchmark)
# BM_MaxMargin measures an internal step of the core.
target_include_directories(core_benchmark PRIVATE ${CMAKE_SOURCE_DIR}/core/src)

add_executable(phase_ratios phase_ratios.cc)
target_link_libraries(phase_ratios PRIVATE grasp_test_support)

# A library caller's view: glibc's allocator defaults, no benchmark framework.
add_executable(plain_solve plain_solve.cc)
target_link_libraries(plain_solve PRIVATE grasp_test_support)

# Answers of a fixed set of solves, to compare two builds (compare_answers.py).
add_executable(answer_dump answer_dump.cc)
target_link_libraries(answer_dump PRIVATE grasp_test_support)

# Outcomes of solves at floors just below each grasp's quality.
add_executable(near_floors near_floors.cc)
target_link_libraries(near_floors PRIVATE grasp_test_support)

# The statuses of many solves, one line per grasp, to diff between builds.
add_executable(status_sweep status_sweep.cc)
target_link_libraries(status_sweep PRIVATE grasp_test_support)

# A fixed quality (or solve) loop for callgrind's instruction counts.
add_executable(quality_loop quality_loop.cc)
target_link_libraries(quality_loop PRIVATE grasp_test_support)

# How many random qualities are certified, to compare builds.
add_executable(certified_qualities certified_qualities.cc)
target_link_libraries(certified_qualities PRIVATE grasp_test_support)

# The best margins max-margin starts state for an unreachable target.
add_executable(start_bests start_bests.cc)
target_link_libraries(start_bests PRIVATE grasp_test_support)
target_include_directories(start_bests PRIVATE ${CMAKE_SOURCE_DIR}/core/src)
