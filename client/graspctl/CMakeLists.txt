add_executable(graspctl
  bench.cc
  json_string.cc
  main.cc
  output.cc
  remote.cc
  report.cc
  request_file.cc)
target_link_libraries(graspctl PRIVATE grasp::convert grasp::web_assets grasp::cli)
target_compile_options(graspctl PRIVATE -Wall -Wextra)
