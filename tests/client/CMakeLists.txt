# graspctl end to end: the paper's request files through the real binary.
add_test(NAME graspctl_local_paper_cases
  COMMAND ${CMAKE_COMMAND}
    -DGRASPCTL=$<TARGET_FILE:graspctl>
    -DDATA=${CMAKE_SOURCE_DIR}/tests/data
    -P ${CMAKE_CURRENT_SOURCE_DIR}/graspctl_local_test.cmake)
