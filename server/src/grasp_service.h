// grasp.v1.GraspForceOptimizer over gRPC: the adapter from gRPC calls to
// the SolveService and from its outcomes to gRPC statuses. Synchronous
// handlers on a bounded thread pool; a solve takes microseconds, so
// handlers run it inline (SolveBatch spreads its items over the workers).
//
// The methods are registered on raw bytes and parsed here, so that a body
// that is not a SolveRequest gets INVALID_ARGUMENT with a message (gRPC's
// generated handlers answer INTERNAL with none).
#pragma once

#include <grpcpp/grpcpp.h>

#include <string>

#include "grasp/v1/grasp.grpc.pb.h"
#include "solve_service.h"
#include "stall_watchdog.h"

namespace graspd {

class GraspService final : public grpc::Service {
 public:
  explicit GraspService(SolveService* service);

  grpc::Status Solve(grpc::ServerContext* context, const grpc::ByteBuffer* request,
                     grasp::v1::SolveResponse* response);
  grpc::Status StreamIterations(grpc::ServerContext* context, const grpc::ByteBuffer* request,
                                grpc::ServerWriter<grasp::v1::SolveEvent>* writer);
  grpc::Status SolveBatch(grpc::ServerContext* context, const grpc::ByteBuffer* request,
                          grasp::v1::SolveBatchResponse* response);
  grpc::Status SolveStream(
      grpc::ServerContext* context,
      grpc::ServerReaderWriter<grasp::v1::SolveResponse, grpc::ByteBuffer>* stream);
  // Other callers' traffic, as it is served (see TraceHub).
  grpc::Status WatchTraces(grpc::ServerContext* context, const grpc::ByteBuffer* request,
                           grpc::ServerWriter<grasp::v1::TraceEvent>* writer);

  // From now on new calls get UNAVAILABLE ("draining"); calls already
  // admitted finish normally.
  void StartDraining() { service_->StartDraining(); }
  // Calls admitted and not yet finished (refused ones never count).
  int admitted() const { return service_->admitted(); }

 private:
  // Counts and logs the call, and returns its status.
  grpc::Status Finish(const CallInfo& call, std::chrono::steady_clock::time_point start,
                      const Outcome& outcome);
  // Solves the batch's items on up to `workers` threads, in place; false,
  // with *stop saying why, when the call was cancelled or passed its
  // deadline before every item was answered.
  bool SolveItems(const CallInfo& call, const grasp::v1::SolveBatchRequest& batch,
                  grasp::v1::SolveBatchResponse* response, Outcome* stop);

  SolveService* service_;
  StallWatchdog watchdog_;
  std::vector<std::string> method_names_;
};

}  // namespace graspd
