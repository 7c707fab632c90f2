// Requests for graspd's end-to-end tests, read from tests/data.
#pragma once

#include <string>

#include "grasp/v1/grasp.pb.h"

namespace graspd::testing {

grasp::v1::SolveRequest LoadRequest(const std::string& name);
// A gradient flow of up to a million traced steps: a stream that goes on
// long enough to fill any reader's buffers.
grasp::v1::SolveRequest LongFlow();
// A metric's value from the text exposition (-1 when absent).
double MetricValue(const std::string& text, const std::string& series);

}  // namespace graspd::testing
