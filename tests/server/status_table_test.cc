// The status table: every grasp.v1 status has one row, core and proto
// statuses map to each other, and gRPC codes and exit codes are those the
// API documents.
#include "convert/status_table.h"

#include <gtest/gtest.h>

#include "convert/conversion.h"

namespace grasp::convert {
namespace {

TEST(StatusTable, EveryProtoStatusHasItsOwnRow) {
  for (int s = v1::SolveStatus_MIN; s <= v1::SolveStatus_MAX; ++s) {
    if (!v1::SolveStatus_IsValid(s) || s == v1::SOLVE_STATUS_UNSPECIFIED) continue;
    const auto status = static_cast<v1::SolveStatus>(s);
    const StatusRow& row = RowOf(status);
    EXPECT_EQ(row.proto, status) << v1::SolveStatus_Name(status);
    // Core -> proto -> core is the identity.
    EXPECT_EQ(&RowOf(row.core), &row) << v1::SolveStatus_Name(status);
    EXPECT_EQ(ToProto(row.core), status);
  }
}

TEST(StatusTable, CodesAreTheDocumentedOnes) {
  struct Expected {
    v1::SolveStatus status;
    grpc::StatusCode code;
    int exit_code;
  };
  const Expected table[] = {
      {v1::OPTIMAL, grpc::OK, kExitOk},
      {v1::ITERATION_LIMIT, grpc::OK, kExitOk},
      {v1::INFEASIBLE_WRENCH, grpc::FAILED_PRECONDITION, kExitRejected},
      {v1::MARGIN_UNREACHABLE, grpc::FAILED_PRECONDITION, kExitRejected},
      {v1::INVALID_INPUT, grpc::INVALID_ARGUMENT, kExitRejected},
      {v1::CANCELLED, grpc::CANCELLED, kExitTransport},
      {v1::CONE_VIOLATED, grpc::OK, kExitUnsafe},
      {v1::INITIAL_LIMIT, grpc::FAILED_PRECONDITION, kExitRejected},
      {v1::INTERNAL_ERROR, grpc::INTERNAL, kExitInternal},
  };
  for (const Expected& e : table) {
    EXPECT_EQ(RowOf(e.status).grpc_code, e.code) << v1::SolveStatus_Name(e.status);
    EXPECT_EQ(RowOf(e.status).exit_code, e.exit_code) << v1::SolveStatus_Name(e.status);
  }
  // An answer without a status is graspd's fault.
  EXPECT_EQ(RowOf(v1::SOLVE_STATUS_UNSPECIFIED).proto, v1::INTERNAL_ERROR);
}

TEST(StatusTable, RpcErrorsMapToExitCodes) {
  EXPECT_EQ(ExitCodeOfRpcError(grpc::INVALID_ARGUMENT), kExitRejected);
  EXPECT_EQ(ExitCodeOfRpcError(grpc::FAILED_PRECONDITION), kExitRejected);
  EXPECT_EQ(ExitCodeOfRpcError(grpc::INTERNAL), kExitInternal);
  EXPECT_EQ(ExitCodeOfRpcError(grpc::UNAVAILABLE), kExitTransport);
  EXPECT_EQ(ExitCodeOfRpcError(grpc::UNAUTHENTICATED), kExitTransport);
  EXPECT_EQ(ExitCodeOfRpcError(grpc::DEADLINE_EXCEEDED), kExitTransport);
}

}  // namespace
}  // namespace grasp::convert
