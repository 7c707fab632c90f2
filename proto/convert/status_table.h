// The one table of what a solve's status means to each side: the core's
// status, its grasp.v1 name, the gRPC code unary Solve answers with, and
// graspctl's exit code. graspd and graspctl both read it.
#pragma once

#include <grpcpp/support/status.h>

#include "grasp/core/solver.h"
#include "grasp/v1/grasp.pb.h"

namespace grasp::convert {

// graspctl's exit codes.
inline constexpr int kExitOk = 0;
inline constexpr int kExitNotServing = 1;
inline constexpr int kExitUsage = 2;
inline constexpr int kExitRejected = 3;   // invalid, infeasible or unreachable request
inline constexpr int kExitTransport = 4;  // unreachable server, deadline, auth, ...
inline constexpr int kExitUnsafe = 5;     // CONE_VIOLATED: forces shown, not safe to apply
inline constexpr int kExitInternal = 6;   // INTERNAL_ERROR: a failure inside graspd or the core

struct StatusRow {
  Status core;
  v1::SolveStatus proto;
  // Unary Solve's code: OK when the response is the answer; otherwise the
  // call fails with this code and the response's message.
  grpc::StatusCode grpc_code;
  int exit_code;
};

// The row of a grasp.v1 status (SOLVE_STATUS_UNSPECIFIED reads as
// INTERNAL_ERROR: an answer without a status is graspd's fault).
const StatusRow& RowOf(v1::SolveStatus status);
const StatusRow& RowOf(Status status);

// graspctl's exit code for a call that failed with this gRPC code.
int ExitCodeOfRpcError(grpc::StatusCode code);

}  // namespace grasp::convert
