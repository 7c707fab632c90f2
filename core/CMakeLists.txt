# grasp::core — the optimizer, on Eigen only.
add_library(grasp_core
  src/block_kkt.cc
  src/friction_cone.cc
  src/gradient_flow.cc
  src/grasp_model.cc
  src/initial_values.cc
  src/dual_certificate.cc
  src/max_margin.cc
  src/newton.cc
  src/newton_kkt.cc
  src/solver.cc
)
add_library(grasp::core ALIAS grasp_core)
target_include_directories(grasp_core
  PUBLIC  ${CMAKE_CURRENT_SOURCE_DIR}/include
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(grasp_core PUBLIC Eigen3::Eigen)
target_compile_options(grasp_core PRIVATE -Wall -Wextra)
set_target_properties(grasp_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
