// grasp.v1.GraspForceOptimizer: validation, admission, warm starts, the
// solve, status codes and metrics. Synchronous gRPC handlers on a bounded
// thread pool; a solve takes microseconds, so handlers run it inline.
#pragma once

#include <atomic>
#include <functional>
#include <condition_variable>
#include <mutex>
#include <string>

#include <grpcpp/grpcpp.h>

#include "config.h"
#include "grasp/v1/grasp.grpc.pb.h"
#include "metrics.h"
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
  bool read_only = false;              // neither read nor write the cache
};

// Receives the stream's events; returns false when the reader is gone.
using EventSink = std::function<bool(const grasp::v1::SolveEvent&)>;

class GraspService final : public grasp::v1::GraspForceOptimizer::Service {
 public:
  // token: the bearer token every call must carry; empty: no authentication.
  GraspService(const Config& config, Metrics* metrics, WarmStartCache* cache,
               std::string token);

  grpc::Status Solve(grpc::ServerContext* context,
                     const grasp::v1::SolveRequest* request,
                     grasp::v1::SolveResponse* response) override;

  grpc::Status StreamIterations(
      grpc::ServerContext* context, const grasp::v1::SolveRequest* request,
      grpc::ServerWriter<grasp::v1::SolveEvent>* writer) override;

  // The transport-neutral path of both RPCs (and of the live view): with a
  // sink, every traced iterate and then the result are sent to it.
  grpc::Status Serve(const CallInfo& call, const grasp::v1::SolveRequest& request,
                     grasp::v1::SolveResponse* response, const EventSink* sink);

  int inflight() const { return inflight_.load(); }
  // From now on new calls get UNAVAILABLE ("draining"); calls already
  // admitted finish normally.
  void StartDraining() { draining_ = true; }
  // Calls received so far (admitted or not).
  long calls_seen() const { return calls_seen_.load(); }

 private:
  const Config config_;
  Metrics* metrics_;
  WarmStartCache* cache_;
  const std::string token_;
  const int max_inflight_;
  std::atomic<int> inflight_{0};
  std::atomic<bool> draining_{false};
  std::atomic<long> calls_seen_{0};
  // At most `workers` solves compute at once (one per core).
  std::mutex slots_mutex_;
  std::condition_variable slots_free_;
  int free_slots_;
};

}  // namespace graspd
