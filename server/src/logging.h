// spdlog set-up: level, and optionally one JSON object per line.
#pragma once

#include <string>

namespace graspd {

void SetUpLogging(const std::string& level, bool json);

}  // namespace graspd
