// Reading a SolveRequest from a JSON file (proto3 JSON mapping).
#pragma once

#include <string>

#include "grasp/v1/grasp.pb.h"

namespace graspctl {

// "-" reads standard input. On failure returns false with a one-line reason.
bool ReadRequest(const std::string& path, grasp::v1::SolveRequest* request, std::string* error);

}  // namespace graspctl
