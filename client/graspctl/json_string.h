// JSON string literals for graspctl's hand-written JSON (bench --json, the
// HTML report's embedded data).
#pragma once

#include <string>

namespace graspctl {

// `s` as a quoted JSON string; <, > and & escaped too, so that the literal
// is also safe inside an HTML <script> element.
std::string JsonString(const std::string& s);

}  // namespace graspctl
