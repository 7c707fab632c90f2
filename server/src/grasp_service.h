// grasp.v1.GraspForceOptimizer over gRPC: the adapter from gRPC calls to
// the SolveService and from its outcomes to gRPC statuses. The unary calls
// are served on gRPC's callback API (as Health/Check is): no hand-over from
// a polling thread to a worker per call. A short Solve runs on the callback
// thread when a solver slot is free; any other Solve, and SolveBatch's
// items (spread over the workers), go to graspd's own solver pool, which
// ends the call. The streams are synchronous handlers on a bounded thread
// pool.
//
// The methods are registered on raw bytes and parsed here, so that a body
// that is not a SolveRequest gets INVALID_ARGUMENT with a message (gRPC's
// generated handlers answer INTERNAL with none).
#pragma once

#include <google/protobuf/arena.h>
#include <grpcpp/grpcpp.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "grasp/v1/grasp.grpc.pb.h"
#include "solve_service.h"
#include "solver_pool.h"
#include "stall_watchdog.h"

namespace graspd {

// A refused Solve (INVALID_INPUT, INFEASIBLE_WRENCH, MARGIN_UNREACHABLE, ...)
// ends with an error status, and its answer goes back in the trailer
// grasp::convert::kRefusedAnswerTrailer, so that a planner calling Solve
// reads the quality of a refused candidate without parsing the message.
// Past kMaxRefusedAnswerBytes its warnings are dropped (the status message,
// cut at kMaxRefusalMessageBytes, still lists them): gRPC's C-core clients
// refuse more than 8 KiB of metadata, and binary metadata may travel in
// base64 (4/3 of its size).
inline constexpr size_t kMaxRefusedAnswerBytes = 3072;
void AddRefusedAnswer(const grasp::v1::SolveResponse& response,
                      grpc::CallbackServerContext* context);

class GraspService final : public grpc::Service {
 public:
  explicit GraspService(SolveService* service);

  grpc::ServerUnaryReactor* Solve(grpc::CallbackServerContext* context,
                                  const grpc::ByteBuffer* request,
                                  grasp::v1::SolveResponse* response);
  grpc::Status StreamIterations(grpc::ServerContext* context, const grpc::ByteBuffer* request,
                                grpc::ServerWriter<grasp::v1::SolveEvent>* writer);
  grpc::ServerUnaryReactor* SolveBatch(grpc::CallbackServerContext* context,
                                       const grpc::ByteBuffer* request,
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
  // Admitted calls that hold work: all but SolveStreams waiting for their
  // next request. The drain waits for these only; an idle stream (a
  // controller between ticks) held every shutdown to --drain-timeout, and is
  // ended by the server's shutdown (UNAVAILABLE) instead.
  int busy() const { return admitted() - idle_streams_.load(); }
  // The drain is over and gRPC's Shutdown begins: a stream cancelled from
  // now on was ended by it (not by its client).
  void StartClosing() { closing_ = true; }

  // Whether a Solve of this request may run on gRPC's callback thread: one
  // whose work is short and bounded (a Newton solve or the initial values
  // alone, of a small grasp, with the default iteration caps, no quality).
  // Others (a quality: up to a second solve; a flow; big grasps or caps)
  // could hold for milliseconds a thread that Health/Check needs.
  static bool RunsInline(const grasp::v1::SolveRequest& request);
  // The largest grasp solved on a callback thread.
  static constexpr int kInlineMaxContacts = 16;

 private:
  static constexpr size_t kRequestBlockBytes = 4096;
  static google::protobuf::ArenaOptions StartingIn(char* block) {
    google::protobuf::ArenaOptions options;
    options.initial_block = block;
    options.initial_block_size = kRequestBlockBytes;
    return options;
  }
  // A unary call from its handler to its end, on whichever thread ends it.
  struct PendingCall {
    PendingCall(Metrics* metrics, grpc::ServerUnaryReactor* r) : inflight(metrics), reactor(r) {}
    const std::chrono::steady_clock::time_point start = std::chrono::steady_clock::now();
    InflightScope inflight;
    grpc::ServerUnaryReactor* const reactor;
    // The call's context: a refused Solve's answer and retry pushback go
    // back in its trailers.
    grpc::CallbackServerContext* context = nullptr;
    CallInfo info;
    std::optional<Admission::Ticket> ticket;
  };
  struct UnaryCall : PendingCall {
    UnaryCall(Metrics* m, grpc::ServerUnaryReactor* r, grasp::v1::SolveResponse* out)
        : PendingCall(m, r), response(out) {}
    grasp::v1::SolveResponse* const response;
    // The request's sub-messages in one arena, starting in this block (a
    // few contacts fit; a bigger request takes more blocks from the heap,
    // up to --max-message-bytes' worth): no allocation per message.
    alignas(8) char first_block[kRequestBlockBytes];
    google::protobuf::Arena arena{StartingIn(first_block)};
    grasp::v1::SolveRequest& request =
        *google::protobuf::Arena::CreateMessage<grasp::v1::SolveRequest>(&arena);
  };
  // A batch's items are taken in order by up to `workers` lanes, each a
  // pool task that answers one item and queues itself again behind the
  // other calls' work; the last lane to find nothing left ends the call.
  struct BatchCall : PendingCall {
    BatchCall(Metrics* m, grpc::ServerUnaryReactor* r, grasp::v1::SolveBatchResponse* out)
        : PendingCall(m, r), response(out) {}
    grasp::v1::SolveBatchResponse* const response;
    grasp::v1::SolveBatchRequest batch;
    std::vector<Outcome> outcomes;
    std::atomic<int> next{0};
    std::atomic<int> lanes{0};
    std::atomic<bool> stopped{false};
    std::mutex stop_mutex;
    Outcome stop;  // the first refused item's outcome
  };
  // Counts and logs the call and finishes its reactor (after which nothing
  // of the call's gRPC side may be touched); an OK call's answer, when
  // given, is the outcome's response.
  void End(PendingCall* call, Outcome outcome, grasp::v1::SolveResponse* answer);
  // Counts and logs the call, and returns its status.
  grpc::Status Finish(const CallInfo& call, std::chrono::steady_clock::time_point start,
                      const Outcome& outcome);
  // The solver pool's queue is full (admission should have refused first).
  void RefuseAtPoolCapacity(Outcome* out) const;
  void BatchLane(const std::shared_ptr<BatchCall>& call);
  void EndBatch(BatchCall* call);

  SolveService* service_;
  StallWatchdog watchdog_;
  // The same watch over a SolveStream's wait for its next request
  // (--stream-idle-timeout): a stream that sends nothing frees its place.
  StallWatchdog idle_watchdog_;
  std::atomic<int> idle_streams_{0};  // SolveStreams waiting in Read
  std::atomic<bool> closing_{false};
  // Unary calls' solves off gRPC's threads; admission bounds its queue (a
  // Solve queues one task, a batch one per lane).
  SolverPool pool_;
  std::vector<std::string> method_names_;
};

}  // namespace graspd
