// Requests for graspd's end-to-end tests, read from tests/data.
#pragma once

#include <string>

#include "grasp/v1/grasp.pb.h"

namespace graspd::testing {

grasp::v1::SolveRequest LoadRequest(const std::string& name);
// A cold gradient flow of up to a million traced steps on the paper's grasp
// with its contacts repeated `copies` times (about 0.2 s per copy here): a
// stream that goes on long enough to fill any reader's buffers, or a call
// that holds a place for as long as a test needs.
grasp::v1::SolveRequest LongFlow(int copies = 1);
// A metric's value from the text exposition (-1 when absent).
double MetricValue(const std::string& text, const std::string& series);
// The metric `series` on graspd's metrics port once it reads `value`
// (scraped every 100 ms for up to 30 s), else its last reading. For what
// graspd records after the client saw it (a call's end), or what a test
// must see before it goes on (a call admitted).
double MetricOnceItReads(int metrics_port, const std::string& series, double value);

}  // namespace graspd::testing
