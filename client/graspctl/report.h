// Pictures of a streamed solve, after the paper's Fig. 2: normal forces of
// the safe initial values per iteration, normal forces and safety margins of
// the optimisation per iteration (with rho = 0 and the margin floor drawn),
// and the final forces as a table.
#pragma once

#include <string>
#include <vector>

#include "grasp/v1/grasp.pb.h"

namespace graspctl {

struct Trace {
  grasp::v1::SolveRequest request;
  std::vector<grasp::v1::Iteration> iterations;
  grasp::v1::SolveResponse result;
};

// A self-contained HTML page (the chart library is embedded; no network).
bool WriteHtmlReport(const Trace& trace, const std::string& path, std::string* error);
// An SVG drawn by gnuplot (Debian's gnuplot-nox), which must be on PATH.
bool WriteSvgReport(const Trace& trace, const std::string& path, std::string* error);

}  // namespace graspctl
