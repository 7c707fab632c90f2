// The request -> response steps every caller of the core shares (graspd's
// SolveService, graspctl --local, the fuzz target): a SolveRequest
// converted and validated for the core, and a core answer turned into the
// SolveResponse for that request.
#pragma once

#include "convert/conversion.h"

namespace grasp::convert {

// Converts request into *core. On bad input returns false with *response
// the INVALID_INPUT answer naming the problem.
bool Prepare(const v1::SolveRequest& request, CoreRequest* core, v1::SolveResponse* response);

// The SolveResponse for request from the core's answer.
void Answer(const v1::SolveRequest& request, const SolveSummary& summary,
            v1::SolveResponse* response);

}  // namespace grasp::convert
