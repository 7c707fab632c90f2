# grasp::cli — the command-line layer graspd and graspctl share, on CLI11
# (Debian's header-only libcli11-dev): help text generated from the options
# (defaults and environment variables shown), number checks with messages
# that name the flag, and the environment fallback.
find_package(CLI11 CONFIG REQUIRED)
add_library(grasp_cli INTERFACE)
add_library(grasp::cli ALIAS grasp_cli)
target_include_directories(grasp_cli INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(grasp_cli INTERFACE CLI11::CLI11)
