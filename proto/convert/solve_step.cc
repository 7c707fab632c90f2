#include "convert/solve_step.h"

namespace grasp::convert {

bool Prepare(const v1::SolveRequest& request, CoreRequest* core, v1::SolveResponse* response) {
  std::string error;
  if (FromProto(request, core, &error)) return true;
  response->Clear();
  response->set_status(v1::INVALID_INPUT);
  response->set_message(error);
  response->set_grasp_id(request.grasp().id());
  return false;
}

void Answer(const v1::SolveRequest& request, const SolveSummary& summary,
            v1::SolveResponse* response) {
  ToProto(summary, response);
  response->set_grasp_id(request.grasp().id());
}

}  // namespace grasp::convert
