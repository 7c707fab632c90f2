set(ASSETS_HEADER ${CMAKE_CURRENT_BINARY_DIR}/generated/embedded_assets.h)
add_custom_command(
  OUTPUT ${ASSETS_HEADER}
  COMMAND ${CMAKE_COMMAND} -DJS=${CMAKE_CURRENT_SOURCE_DIR}/vendor/uplot/uPlot.iife.min.js
          -DCSS=${CMAKE_CURRENT_SOURCE_DIR}/vendor/uplot/uPlot.min.css
          -DOUTPUT=${ASSETS_HEADER} -P ${CMAKE_CURRENT_SOURCE_DIR}/embed.cmake
  DEPENDS embed.cmake vendor/uplot/uPlot.iife.min.js vendor/uplot/uPlot.min.css
  COMMENT "Embedding the chart library for graspctl's reports")

add_executable(graspctl
  main.cc
  output.cc
  remote.cc
  report.cc
  request_file.cc
  ${ASSETS_HEADER})
target_include_directories(graspctl PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(graspctl PRIVATE grasp::convert)
target_compile_options(graspctl PRIVATE -Wall -Wextra)
