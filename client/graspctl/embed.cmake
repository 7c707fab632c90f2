# Writes OUTPUT: a header embedding the vendored chart library as C++ string
# literals, so that graspctl's HTML reports are self-contained.
file(READ ${JS} js)
file(READ ${CSS} css)
file(WRITE ${OUTPUT} "// Generated from client/graspctl/vendor/uplot (MIT licence). Do not edit.\n#pragma once\nnamespace graspctl::assets {\ninline constexpr const char kUplotJs[] = R\"uplot(${js})uplot\";\ninline constexpr const char kUplotCss[] = R\"uplot(${css})uplot\";\n}  // namespace graspctl::assets\n")
