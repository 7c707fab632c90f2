#include "convert/status_table.h"

#include <array>

namespace grasp::convert {
namespace {

constexpr std::array<StatusRow, 9> kRows = {{
    {Status::kOptimal, v1::OPTIMAL, grpc::OK, kExitOk},
    {Status::kIterationLimit, v1::ITERATION_LIMIT, grpc::OK, kExitOk},
    {Status::kInfeasibleWrench, v1::INFEASIBLE_WRENCH, grpc::FAILED_PRECONDITION, kExitRejected},
    {Status::kMarginUnreachable, v1::MARGIN_UNREACHABLE, grpc::FAILED_PRECONDITION, kExitRejected},
    {Status::kInvalidInput, v1::INVALID_INPUT, grpc::INVALID_ARGUMENT, kExitRejected},
    {Status::kCancelled, v1::CANCELLED, grpc::CANCELLED, kExitTransport},
    // The literal flow's experiment: forces come back, marked unsafe.
    {Status::kConeViolated, v1::CONE_VIOLATED, grpc::OK, kExitUnsafe},
    {Status::kInitialLimit, v1::INITIAL_LIMIT, grpc::FAILED_PRECONDITION, kExitRejected},
    {Status::kInternalError, v1::INTERNAL_ERROR, grpc::INTERNAL, kExitInternal},
}};

}  // namespace

const StatusRow& RowOf(v1::SolveStatus status) {
  for (const StatusRow& row : kRows) {
    if (row.proto == status) return row;
  }
  return kRows.back();
}

const StatusRow& RowOf(Status status) {
  for (const StatusRow& row : kRows) {
    if (row.core == status) return row;
  }
  return kRows.back();
}

int ExitCodeOfRpcError(grpc::StatusCode code) {
  switch (code) {
    case grpc::INVALID_ARGUMENT:
    case grpc::FAILED_PRECONDITION:
      return kExitRejected;
    case grpc::INTERNAL:
      return kExitInternal;
    default:
      return kExitTransport;
  }
}

}  // namespace grasp::convert
