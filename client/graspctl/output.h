// Human-readable output of graspctl: the response as a table.
#pragma once

#include <ostream>

#include "grasp/v1/grasp.pb.h"

namespace graspctl {

void PrintTable(const grasp::v1::SolveResponse& response, std::ostream& out);
// One line per streamed iteration: phase, index, normal forces, margins, cost.
void PrintIterationLine(const grasp::v1::Iteration& iteration, std::ostream& out);

}  // namespace graspctl
