# grasp::web_assets — the vendored chart library and graspd's live-view page,
# embedded in a generated header for graspctl's reports and graspd.
set(WEB_HEADER ${CMAKE_CURRENT_BINARY_DIR}/generated/grasp_web_assets.h)
add_custom_command(
  OUTPUT ${WEB_HEADER}
  COMMAND ${CMAKE_COMMAND}
          -DJS=${CMAKE_CURRENT_SOURCE_DIR}/vendor/uplot/uPlot.iife.min.js
          -DCSS=${CMAKE_CURRENT_SOURCE_DIR}/vendor/uplot/uPlot.min.css
          -DLIVE=${CMAKE_CURRENT_SOURCE_DIR}/live.html
          -DOUTPUT=${WEB_HEADER} -P ${CMAKE_CURRENT_SOURCE_DIR}/embed.cmake
  DEPENDS embed.cmake live.html vendor/uplot/uPlot.iife.min.js vendor/uplot/uPlot.min.css
  COMMENT "Embedding the web assets")
add_custom_target(grasp_web_assets_header DEPENDS ${WEB_HEADER})
add_library(grasp_web_assets INTERFACE)
add_library(grasp::web_assets ALIAS grasp_web_assets)
target_include_directories(grasp_web_assets INTERFACE ${CMAKE_CURRENT_BINARY_DIR}/generated)
add_dependencies(grasp_web_assets grasp_web_assets_header)
