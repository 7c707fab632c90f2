// Conversions between the grasp.v1 API messages and the core's types.
#pragma once

#include <string>

#include "grasp/core/solve_summary.h"
#include "grasp/core/solver_options.h"
#include "grasp/core/types.h"
#include "grasp/v1/grasp.pb.h"

namespace grasp::convert {

struct CoreRequest {
  Grasp grasp;
  Wrench wrench;
  SolverOptions options;
};

// Applies the API's defaults (zero means default where zero is not
// meaningful). Returns false with a message naming the field on malformed
// input that the core cannot express (e.g. weights of the wrong length).
bool FromProto(const v1::SolveRequest& request, CoreRequest* out, std::string* error);

v1::SolveStatus ToProto(Status status);
v1::ContactForce ToProto(const Eigen::Vector4d& force, double margin);
void ToProto(const SolveSummary& summary, v1::SolveResponse* response);
void ToProto(const IterationEvent& event, v1::Iteration* iteration);

// Forces of a response as the core's k x 4 matrix (for warm starts).
ForceMatrix ForcesOf(const v1::SolveResponse& response);

// proto3 JSON mapping: lowerCamelCase names, enums by name, defaults printed.
bool ParseJson(const std::string& json, google::protobuf::Message* message, std::string* error);
std::string ToJson(const google::protobuf::Message& message, bool pretty);

}  // namespace grasp::convert
