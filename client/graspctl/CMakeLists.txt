add_executable(graspctl
  main.cc
  output.cc
  remote.cc
  request_file.cc)
target_link_libraries(graspctl PRIVATE grasp::convert)
target_compile_options(graspctl PRIVATE -Wall -Wextra)
