// spdlog set-up: level, and optionally one JSON object per line.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

namespace graspd {

void SetUpLogging(const std::string& level, bool json);

// A string from a client (grasp id, peer, a message quoting it), made safe
// for a log line: quoted, at most max_bytes of it kept (the rest counted),
// control characters, quotes, backslashes and bytes outside printable ASCII
// escaped, so that it can neither forge a line nor flood the log.
std::string ForLog(std::string_view text, size_t max_bytes = 64);

}  // namespace graspd
