// grasp.v1.GraspForceOptimizer: validation, admission, warm starts, the
// solve, status codes and metrics. Synchronous gRPC handlers on a bounded
// thread pool; a solve takes microseconds, so handlers run it inline.
//
// The methods are registered on raw bytes and parsed here, so that a body
// that is not a SolveRequest gets INVALID_ARGUMENT with a message (gRPC's
// generated handlers answer INTERNAL with none).
#pragma once

#include <functional>
#include <string>

#include <grpcpp/grpcpp.h>

#include "admission.h"
#include "bearer_auth.h"
#include "config.h"
#include "grasp/v1/grasp.grpc.pb.h"
#include "metrics.h"
#include "solver_slots.h"
#include "stall_watchdog.h"
#include "trace_hub.h"
#include "warm_start_cache.h"

namespace graspd {

// What a transport (gRPC, or the live view's HTTP) tells the service about a
// call.
struct CallInfo {
  const char* rpc = "Solve";
  std::string peer;
  std::string authorization;           // the header's value, or empty
  std::function<bool()> cancelled;     // the client went away
  std::function<bool()> deadline_passed;
  std::function<bool()> stalled;       // the reader took no data for too long
  bool read_only = false;              // neither read nor write the cache
};

// Receives the stream's events; returns false when the reader is gone.
using EventSink = std::function<bool(const grasp::v1::SolveEvent&)>;

class GraspService final : public grpc::Service {
 public:
  // token: the bearer token every call must carry; empty: no authentication.
  GraspService(const Config& config, Metrics* metrics, WarmStartCache* cache,
               std::string token);

  grpc::Status Solve(grpc::ServerContext* context, const grpc::ByteBuffer* request,
                     grasp::v1::SolveResponse* response);
  grpc::Status StreamIterations(grpc::ServerContext* context, const grpc::ByteBuffer* request,
                                grpc::ServerWriter<grasp::v1::SolveEvent>* writer);
  grpc::Status WatchTraces(grpc::ServerContext* context, const grpc::ByteBuffer* request,
                           grpc::ServerWriter<grasp::v1::TraceEvent>* writer);

  // The transport-neutral path of both RPCs (and of the live view): with a
  // sink, every traced iterate and then the result are sent to it.
  grpc::Status Serve(const CallInfo& call, const grasp::v1::SolveRequest& request,
                     grasp::v1::SolveResponse* response, const EventSink* sink);

  // WatchTraces' checks and subscription, shared with the live view's
  // /live/watch (authentication is the caller's).
  grpc::Status Watch(const grasp::v1::WatchTracesRequest& request,
                     TraceHub::Subscription* watcher);

  // Whether an authorization header's value carries the token.
  bool Authorized(const std::string& authorization) const {
    return auth_.Allows(authorization);
  }

  // From now on new calls get UNAVAILABLE ("draining"); calls already
  // admitted finish normally; watchers end.
  void StartDraining() {
    admission_.StartDraining();
    traces_.CloseAll();
  }
  // Where every call path publishes its events for WatchTraces.
  TraceHub* traces() { return &traces_; }
  // Calls admitted and not yet finished (refused ones never count).
  int admitted() const { return admission_.admitted(); }

 private:
  // Counts, and logs a failure, once per call.
  grpc::Status Finish(const CallInfo& call, const std::string& grasp_id,
                      std::chrono::steady_clock::time_point start, const std::string& method,
                      const std::string& outcome, grpc::Status status);
  // The status of a stream ended by the stall watchdog.
  grpc::Status Stalled() const;

  const Config config_;
  Metrics* metrics_;
  WarmStartCache* cache_;
  const BearerAuth auth_;
  const std::string solve_method_;
  const std::string stream_method_;
  Admission admission_;
  SolverSlots slots_;
  StallWatchdog watchdog_;
  const std::string watch_method_;
  TraceHub traces_;
};

}  // namespace graspd
