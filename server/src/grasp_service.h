// grasp.v1.GraspForceOptimizer over gRPC: the adapter from gRPC calls to
// the SolveService and from its outcomes to gRPC statuses. Solve is served
// on gRPC's callback API (as Health/Check is): no hand-over from a polling
// thread to a worker per call. A short solve runs on the callback thread
// when a solver slot is free; any other goes to graspd's own solver pool,
// which ends the call. The streams and SolveBatch are synchronous handlers
// on a bounded thread pool (SolveBatch spreads its items over the workers).
//
// The methods are registered on raw bytes and parsed here, so that a body
// that is not a SolveRequest gets INVALID_ARGUMENT with a message (gRPC's
// generated handlers answer INTERNAL with none).
#pragma once

#include <grpcpp/grpcpp.h>

#include <chrono>
#include <optional>
#include <string>

#include "grasp/v1/grasp.grpc.pb.h"
#include "solve_service.h"
#include "solver_pool.h"
#include "stall_watchdog.h"

namespace graspd {

class GraspService final : public grpc::Service {
 public:
  explicit GraspService(SolveService* service);

  grpc::ServerUnaryReactor* Solve(grpc::CallbackServerContext* context,
                                  const grpc::ByteBuffer* request,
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

  // Whether a Solve of this request may run on gRPC's callback thread: one
  // whose work is short and bounded (a Newton solve or the initial values
  // alone, of a small grasp, with the default iteration caps, no quality).
  // Others (a quality: up to a second solve; a flow; big grasps or caps)
  // could hold for milliseconds a thread that Health/Check needs.
  static bool RunsInline(const grasp::v1::SolveRequest& request);
  // The largest grasp solved on a callback thread.
  static constexpr int kInlineMaxContacts = 16;

 private:
  // A Solve call from its handler to its end, on whichever thread ends it.
  struct UnaryCall {
    UnaryCall(Metrics* metrics, grpc::ServerUnaryReactor* r, grasp::v1::SolveResponse* out)
        : inflight(metrics), reactor(r), response(out) {}
    const std::chrono::steady_clock::time_point start = std::chrono::steady_clock::now();
    InflightScope inflight;
    grpc::ServerUnaryReactor* const reactor;
    grasp::v1::SolveResponse* const response;
    CallInfo info;
    grasp::v1::SolveRequest request;
    std::optional<Admission::Ticket> ticket;
  };
  // Counts and logs the call and finishes its reactor (after which nothing
  // of the call's gRPC side may be touched).
  void End(UnaryCall* call, Outcome outcome);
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
  // Unary calls' solves off gRPC's threads; admission bounds its queue.
  SolverPool pool_;
  std::vector<std::string> method_names_;
};

}  // namespace graspd
