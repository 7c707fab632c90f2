# Writes OUTPUT: a header embedding the web assets (the vendored chart
# library and the live-view page) as C++ raw string literals.
file(READ ${JS} js)
file(READ ${CSS} css)
file(READ ${LIVE} live)
file(WRITE ${OUTPUT}
  "// Generated from client/web (uPlot: MIT licence). Do not edit.\n#pragma once\n"
  "namespace grasp::web {\n"
  "inline constexpr const char kUplotJs[] = R\"asset(${js})asset\";\n"
  "inline constexpr const char kUplotCss[] = R\"asset(${css})asset\";\n"
  "inline constexpr const char kLivePage[] = R\"asset(${live})asset\";\n"
  "}  // namespace grasp::web\n")
