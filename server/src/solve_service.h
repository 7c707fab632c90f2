// The transport-free service: authentication, admission, limits, warm
// starts, the solve and its metrics, for every transport (gRPC's four RPCs,
// the live view). It answers with a domain outcome; the transports only
// translate it (to a grpc::Status, an HTTP status, an error event).
#pragma once

#include <grpcpp/support/status_code_enum.h>

#include <chrono>
#include <functional>
#include <mutex>
#include <string>

#include "admission.h"
#include "bearer_auth.h"
#include "config.h"
#include "grasp/core/solver.h"
#include "grasp/v1/grasp.pb.h"
#include "metrics.h"
#include "solver_slots.h"
#include "trace_hub.h"
#include "warm_start_cache.h"

namespace graspd {

// What a transport tells the service about a call.
struct CallInfo {
  const char* rpc = "Solve";
  std::string peer;
  std::string authorization;        // the header's value, or empty
  std::function<bool()> cancelled;  // the client went away
  std::function<bool()> deadline_passed;
  // Close enough to the deadline that a cancellation is the client's
  // deadline expiring: the server's deadline runs from the request's
  // arrival, so it falls later than the client's by the transit time.
  std::function<bool()> deadline_near;
  std::function<bool()> stalled;  // the reader took no data for too long
  bool read_only = false;         // neither read nor write the cache
};

// Why a call (or the rest of it) is not answered. The transports map each
// to their own code.
// A refused solve's gRPC status message (its status, message and warnings)
// is cut to this many bytes; with Solve's trailer (kMaxRefusedAnswerBytes,
// grasp_service.h) it stays inside the 8 KiB of metadata gRPC's clients take.
inline constexpr size_t kMaxRefusalMessageBytes = 3072;

enum class Refusal {
  kNone,             // answered: the response holds the answer and its status
  kDraining,         // graspd is shutting down
  kUnauthenticated,  // no or a wrong bearer token
  kAtCapacity,       // the admission pool is full
  kUndecodable,      // the call's body is not the message it should be
  kBadArgument,      // a field out of its range (e.g. a watch's sample_fraction)
  kTooLarge,         // a documented size limit of the call (not of an item)
  kCancelled,        // the client cancelled or stopped reading
  kDeadline,         // the deadline passed
  kStalled,          // the reader took no data for --stall-timeout
  // The solve ran past --max-solve-seconds. An item of a batch or of a
  // SolveStream keeps it as data (status CANCELLED, the message naming the
  // flag) and the call goes on; Solve and StreamIterations end with it.
  kOverBudget,
};

// Whether an item's refusal ends its SolveBatch or SolveStream: every one but
// kOverBudget, which is that item's answer (CANCELLED, naming the flag).
inline bool EndsTheCall(Refusal r) { return r != Refusal::kNone && r != Refusal::kOverBudget; }

struct Outcome {
  Refusal refusal = Refusal::kNone;
  std::string message;  // why, when refused
  grasp::v1::SolveResponse response;
  // Metric labels: the solver method, and the outcome (the status in lower
  // case, or why the call was refused).
  std::string method = "unknown";
  std::string label;
};

// How a one-answer call ends on the wire: the code (gRPC's names, which
// the live view's error events use too) and its message.
struct CallEnd {
  grpc::StatusCode code = grpc::OK;
  std::string message;
};

// Receives a stream's traced iterations; returns false when the reader is
// gone.
using EventSink = std::function<bool(const grasp::v1::SolveEvent&)>;

// Counts a call being served, admitted or not, for its lifetime (the
// inflight gauge).
class InflightScope {
 public:
  explicit InflightScope(Metrics* metrics) : metrics_(metrics) { metrics_->inflight().Increment(); }
  ~InflightScope() { metrics_->inflight().Decrement(); }
  InflightScope(const InflightScope&) = delete;
  InflightScope& operator=(const InflightScope&) = delete;

 private:
  Metrics* metrics_;
};

class SolveService {
 public:
  SolveService(const Config& config, Metrics* metrics, WarmStartCache* cache, std::string token);

  // Admission of a call: a ticket, or (empty ticket) *refused says why.
  // Authentication comes first, then the pool: never queue beyond it.
  Admission::Ticket Admit(const CallInfo& call, Admission::Pool pool, Outcome* refused);

  // The request -> response step of an admitted call: limits, conversion,
  // warm start, the solve (holding a solver slot), the cache and the answer
  // metrics. Every status is data in the response; the outcome is refused
  // only when the call was cancelled, stalled or passed its deadline.
  // With a sink, each traced iterate goes to it (no slot held meanwhile).
  // With `held` (a slot of slots(), already taken, for a thread that must
  // not wait for one; without a sink), the solve uses it and never waits.
  Outcome Answer(const CallInfo& call, const grasp::v1::SolveRequest& request,
                 const EventSink* sink, SolverSlots::Hold* held = nullptr);

  // Admit and Answer, for one-request calls.
  Outcome Serve(const CallInfo& call, const grasp::v1::SolveRequest& request,
                const EventSink* sink);

  // The end of a call answered with this outcome: the refusal's code, or
  // the response status's row of the status table.
  static CallEnd EndOf(const Outcome& outcome);
  // Counts a finished call (by RPC and code, latency by method and
  // outcome), and logs it when it failed.
  void Record(const CallInfo& call, std::chrono::steady_clock::time_point start,
              const Outcome& outcome, const CallEnd& end);

  // The message a stalled reader's call ends with.
  std::string StalledMessage() const;

  bool Authorized(const std::string& authorization) const { return auth_.Allows(authorization); }
  // From now on new calls are refused; admitted calls finish; watchers end.
  void StartDraining() {
    admission_.StartDraining();
    traces_.CloseAll();
  }
  // WatchTraces' checks and subscription, shared by gRPC and the live view's
  // /live/watch (authentication is the caller's).
  Outcome Watch(const grasp::v1::WatchTracesRequest& request, TraceHub::Subscription* watcher);
  // Where every call path publishes its events for WatchTraces.
  TraceHub* traces() { return &traces_; }
  bool draining() const { return admission_.draining(); }
  int admitted() const { return admission_.admitted(); }
  // The admission gauges (graspd_admitted_calls, graspd_admission_limit),
  // set before each scrape.
  void ReportAdmission() const;
  int workers() const { return workers_; }
  const Config& config() const { return config_; }
  Metrics* metrics() const { return metrics_; }
  SolverSlots* slots() { return &slots_; }
  // A refusal's outcome: the refusal, its message and its metrics label.
  Outcome Refuse(Refusal refusal, std::string message) const;

 private:
  // The limits of one item (grasp id, contacts): an INVALID_INPUT message,
  // or empty.
  std::string ItemLimitError(const grasp::v1::SolveRequest& request) const;
  void ObserveAnswer(const grasp::SolveSummary& summary);

  // At most kFailureLinesPerSecond "failed" lines a second; the rest are
  // counted and the count logged with the next line written. Under overload
  // every refused call failed, and a line each made the log part of the load
  // (96 000 lines in a minute in an open-loop overload, docs/load-test.md).
  static constexpr int kFailureLinesPerSecond = 20;
  // Whether a failure line may be written now; *suppressed: the lines not
  // written since the last one that was.
  bool TakeFailureLine(long* suppressed);

  const Config config_;
  Metrics* metrics_;
  WarmStartCache* cache_;
  std::mutex log_mutex_;
  std::chrono::steady_clock::time_point log_window_{};
  int log_lines_in_window_ = 0;
  long log_suppressed_ = 0;
  const BearerAuth auth_;
  const int workers_;
  Admission admission_;
  SolverSlots slots_;
  TraceHub traces_;
};

}  // namespace graspd
