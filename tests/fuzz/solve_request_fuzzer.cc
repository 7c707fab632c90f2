// libFuzzer target: the path a request takes through graspd and graspctl —
// bytes -> SolveRequest (binary protobuf, or proto3 JSON as graspctl reads
// it) -> conversion and validation -> solve. Nothing may crash, leak or hit
// undefined behaviour; every outcome must be a status.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "convert/conversion.h"
#include "convert/solve_step.h"
#include "fuzz_input.h"
#include "grasp/core/solver.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  grasp::v1::SolveRequest request;
  if (!ParseFuzzInput(data, size, &request)) return 0;
  // The server's limits (scaled down so that each input runs fast).
  if (request.grasp().contacts_size() > 64) return 0;
  grasp::convert::CoreRequest core;
  grasp::v1::SolveResponse response;
  if (!grasp::convert::Prepare(request, &core, &response)) {
    if (response.message().empty()) std::abort();  // bad input always says why
    return 0;
  }
  if (core.options.max_iterations > 2000 || core.options.max_iterations == 0) {
    core.options.max_iterations = 2000;
  }
  int events = 0;
  grasp::SolveHooks hooks;
  hooks.trace_every = 1;
  hooks.on_iteration = [&](const grasp::IterationEvent& e) {
    grasp::v1::SolveEvent event;
    grasp::convert::ToProto(e, event.mutable_iteration());
    return ++events < 5000;
  };
  const grasp::SolveSummary s = grasp::Solve(core.grasp, core.wrench, core.options, nullptr, hooks);
  grasp::convert::Answer(request, s, &response);
  if (response.status() != grasp::convert::ToProto(s.status)) std::abort();
  // Invariants of any answer.
  if (s.ok()) {
    if (s.forces.rows() != static_cast<Eigen::Index>(core.grasp.contacts.size())) std::abort();
    if (!s.forces.allFinite()) std::abort();
  } else if (s.message.empty() && s.status != grasp::Status::kCancelled) {
    std::abort();  // every failure says why
  }
  // Warm-start the same request from its own answer.
  if (s.ok()) {
    const grasp::SolveSummary w = grasp::Solve(core.grasp, core.wrench, core.options, &s.forces);
    if (w.ok() && !w.forces.allFinite()) std::abort();
  }
  return 0;
}
