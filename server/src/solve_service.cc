#include "solve_service.h"

#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <optional>
#include <utility>

#include "convert/conversion.h"
#include "convert/grpc_status.h"
#include "convert/solve_step.h"
#include "convert/status_table.h"
#include "grasp/core/solver.h"
#include "logging.h"

namespace graspd {
namespace {

const char* MethodLabel(grasp::Method m) {
  switch (m) {
    case grasp::Method::kNewton:
      return "newton";
    case grasp::Method::kGradientFlow:
      return "gradient_flow";
    case grasp::Method::kInitialOnly:
      return "initial_only";
  }
  return "unknown";
}

// Only Newton's answer is defined by the problem alone: a gradient flow's
// (bounded number of steps) and the initial values are defined by their
// start, so another caller's forces must never be their start.
bool WarmStartable(grasp::Method m) { return m == grasp::Method::kNewton; }

std::string Lower(std::string s) {
  for (char& ch : s) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  return s;
}

const char* RefusalLabel(Refusal r) {
  switch (r) {
    case Refusal::kNone:
      return "ok";
    case Refusal::kDraining:
    case Refusal::kAtCapacity:
      return "rejected";
    case Refusal::kUnauthenticated:
    case Refusal::kUndecodable:
    case Refusal::kBadArgument:
    case Refusal::kTooLarge:
      return "error";
    case Refusal::kCancelled:
      return "cancelled";
    case Refusal::kDeadline:
      return "deadline";
    case Refusal::kStalled:
      return "stalled";
    case Refusal::kOverBudget:
      return "over_budget";
  }
  return "error";
}

// An answer that never reached the solver.
void SetInvalid(const grasp::v1::SolveRequest& request, const std::string& message, Outcome* out) {
  out->response.set_status(grasp::v1::INVALID_INPUT);
  out->response.set_message(message);
  out->response.set_grasp_id(request.grasp().id());
  out->label = "invalid_input";
}

}  // namespace

SolveService::SolveService(const Config& config, Metrics* metrics, WarmStartCache* cache,
                           std::string token)
    : config_(config),
      metrics_(metrics),
      cache_(cache),
      auth_(std::move(token)),
      workers_(config.ResolvedWorkers()),
      admission_(config.ResolvedMaxInflight(), config.ResolvedMaxStreams(),
                 config.ResolvedMaxBatches()),
      slots_(config.ResolvedWorkers()),
      traces_(metrics, config.max_watchers) {}

Outcome SolveService::Watch(const grasp::v1::WatchTracesRequest& request,
                            TraceHub::Subscription* watcher) {
  const double f = request.sample_fraction();
  if (!(f >= 0 && f <= 1)) {
    return Refuse(Refusal::kBadArgument, "sample_fraction is " + fmt::format("{:g}", f) +
                                             "; give 0 (every call) or (0, 1]");
  }
  if (request.grasp_id_prefix().size() > kMaxGraspIdBytes) {
    return Refuse(Refusal::kBadArgument, "grasp_id_prefix is longer than a grasp id may be (" +
                                             std::to_string(kMaxGraspIdBytes) + " bytes)");
  }
  std::string error;
  bool draining = false;
  *watcher = traces_.Subscribe(request.grasp_id_prefix(), f, &error, &draining);
  if (!*watcher) return Refuse(draining ? Refusal::kDraining : Refusal::kAtCapacity, error);
  return Outcome();
}

Outcome SolveService::Refuse(Refusal refusal, std::string message) const {
  Outcome out;
  out.refusal = refusal;
  out.message = std::move(message);
  out.label = RefusalLabel(refusal);
  return out;
}

std::string SolveService::StalledMessage() const {
  return "client took no data for " + fmt::format("{:g} s", config_.stall_timeout_seconds) +
         " (--stall-timeout); stream ended";
}

CallEnd SolveService::EndOf(const Outcome& outcome) {
  switch (outcome.refusal) {
    case Refusal::kNone:
      break;
    case Refusal::kDraining:
      return {grpc::UNAVAILABLE, outcome.message};
    case Refusal::kUnauthenticated:
      return {grpc::UNAUTHENTICATED, outcome.message};
    case Refusal::kUndecodable:
    case Refusal::kBadArgument:
      return {grpc::INVALID_ARGUMENT, outcome.message};
    case Refusal::kAtCapacity:
    case Refusal::kTooLarge:
    case Refusal::kOverBudget:
      return {grpc::RESOURCE_EXHAUSTED, outcome.message};
    case Refusal::kCancelled:
    case Refusal::kStalled:
      return {grpc::CANCELLED, outcome.message};
    case Refusal::kDeadline:
      return {grpc::DEADLINE_EXCEEDED, outcome.message};
  }
  const grasp::v1::SolveResponse& r = outcome.response;
  const grasp::convert::StatusRow& row = grasp::convert::RowOf(r.status());
  if (row.grpc_code != grpc::FAILED_PRECONDITION) return {row.grpc_code, r.message()};
  // The call carries no response: the status's name and warnings travel
  // in the message (and the answer in Solve's trailer). Both are metadata,
  // which gRPC's C-core clients refuse past 8 KiB together: the message is
  // cut at kMaxRefusalMessageBytes (a refusal of 770 contacts' outward
  // normals, ~4 KB of message beside a 4 KB trailer, came back as
  // RESOURCE_EXHAUSTED "received initial metadata size exceeds limit").
  std::string message = grasp::v1::SolveStatus_Name(r.status()) + ": " + r.message();
  for (const std::string& w : r.warnings()) message += "; warning: " + w;
  if (message.size() > kMaxRefusalMessageBytes) {
    const char* cut = " ... (cut; a SolveBatch item keeps every warning)";
    message.resize(kMaxRefusalMessageBytes - std::char_traits<char>::length(cut));
    message += cut;
  }
  return {row.grpc_code, message};
}

void SolveService::Record(const CallInfo& call, std::chrono::steady_clock::time_point start,
                          const Outcome& outcome, const CallEnd& end) {
  const char* code = grasp::convert::GrpcCodeName(end.code);
  metrics_->CountRequest(call.rpc, code);
  metrics_->ObserveSolve(
      call.rpc, outcome.method, outcome.label.empty() ? "error" : outcome.label,
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  long suppressed = 0;
  if (end.code != grpc::OK && TakeFailureLine(&suppressed)) {
    if (suppressed > 0) {
      spdlog::warn("{} failed calls not logged (more than {} a second)", suppressed,
                   kFailureLinesPerSecond);
    }
    spdlog::warn("{} failed: code={} grasp_id={} peer={} message={}", call.rpc, code,
                 ForLog(outcome.response.grasp_id()), ForLog(call.peer), ForLog(end.message, 512));
  }
}

bool SolveService::TakeFailureLine(long* suppressed) {
  if (!spdlog::should_log(spdlog::level::warn)) return false;
  const auto now = std::chrono::steady_clock::now();
  std::lock_guard<std::mutex> lock(log_mutex_);
  if (now - log_window_ >= std::chrono::seconds(1)) {
    log_window_ = now;
    log_lines_in_window_ = 0;
  }
  if (log_lines_in_window_ >= kFailureLinesPerSecond) {
    ++log_suppressed_;
    return false;
  }
  ++log_lines_in_window_;
  *suppressed = log_suppressed_;
  log_suppressed_ = 0;
  return true;
}

Admission::Ticket SolveService::Admit(const CallInfo& call, Admission::Pool pool,
                                      Outcome* refused) {
  const char* draining = "graspd is draining; retry elsewhere";
  if (admission_.draining()) {
    *refused = Refuse(Refusal::kDraining, draining);
    return {};
  }
  if (!auth_.Allows(call.authorization)) {
    *refused =
        Refuse(Refusal::kUnauthenticated, "missing or wrong 'authorization: Bearer <token>'");
    return {};
  }
  Admission::Ticket ticket = admission_.Admit(pool);
  if (!ticket) {
    const char* what = pool == Admission::Pool::kUnary    ? "unary calls in flight, --max-inflight"
                       : pool == Admission::Pool::kStream ? "streams open, --max-streams"
                                                          : "batches in flight, --max-batches";
    *refused = admission_.draining()
                   ? Refuse(Refusal::kDraining, draining)
                   : Refuse(Refusal::kAtCapacity, fmt::format("server at capacity ({} {})",
                                                              admission_.limit(pool), what));
  }
  return ticket;
}

void SolveService::ReportAdmission() const {
  using Pool = Admission::Pool;
  for (const auto& [pool, name] :
       {std::pair{Pool::kUnary, "unary"}, std::pair{Pool::kStream, "stream"},
        std::pair{Pool::kBatch, "batch"}}) {
    metrics_->SetAdmission(name, admission_.admitted(pool), admission_.limit(pool));
  }
}

std::string SolveService::ItemLimitError(const grasp::v1::SolveRequest& request) const {
  const std::string& id = request.grasp().id();
  if (id.size() > kMaxGraspIdBytes) {
    return "grasp.id is " + std::to_string(id.size()) + " bytes; this server accepts at most " +
           std::to_string(kMaxGraspIdBytes);
  }
  if (request.grasp().contacts_size() > config_.max_contacts) {
    return "grasp has " + std::to_string(request.grasp().contacts_size()) +
           " contacts; this server accepts at most " + std::to_string(config_.max_contacts) +
           " (--max-contacts)";
  }
  return "";
}

void SolveService::ObserveAnswer(const grasp::SolveSummary& summary) {
  metrics_->ObserveIterations("initial", summary.initial.iterations);
  metrics_->ObserveIterations("optimize", summary.iterations);
  metrics_->ObserveMinMargin(summary.min_margin);
}

Outcome SolveService::Answer(const CallInfo& call, const grasp::v1::SolveRequest& request,
                             const EventSink* sink, SolverSlots::Hold* held) {
  Outcome out;
  const std::string& id = request.grasp().id();
  const auto deadline_passed = [&call] { return call.deadline_passed && call.deadline_passed(); };
  // The solver-time budget runs from the first solve's start (a warm
  // start's cold retry spends the same budget).
  std::optional<std::chrono::steady_clock::time_point> solve_start;
  const auto over_budget = [this, &solve_start] {
    return config_.max_solve_seconds > 0.0 && solve_start &&
           std::chrono::steady_clock::now() - *solve_start >
               std::chrono::duration<double>(config_.max_solve_seconds);
  };
  const auto should_stop = [&call, &deadline_passed, &over_budget] {
    return (call.cancelled && call.cancelled()) || deadline_passed() || over_budget();
  };
  const auto stopped = [&](const char* when, bool write_failed) {
    Outcome o;
    if (over_budget()) {
      o = Refuse(Refusal::kOverBudget,
                 fmt::format("solve stopped after {:g} s, this server's budget per request "
                             "(--max-solve-seconds); ask for fewer iterations or contacts",
                             config_.max_solve_seconds));
    } else if (call.stalled && call.stalled()) {
      o = Refuse(Refusal::kStalled, StalledMessage());
    } else if (deadline_passed() || (call.deadline_near && call.deadline_near())) {
      o = Refuse(Refusal::kDeadline, std::string("deadline passed ") + when);
    } else {
      o = Refuse(Refusal::kCancelled, write_failed ? "client stopped reading the stream"
                                                   : std::string("cancelled ") + when);
    }
    o.method = out.method;
    o.response.set_status(grasp::v1::CANCELLED);
    o.response.set_message(o.message);
    o.response.set_grasp_id(id);
    return o;
  };

  // Step 1: the item's own limits, then conversion to the core's types.
  if (const std::string limit = ItemLimitError(request); !limit.empty()) {
    SetInvalid(request, limit, &out);
    return out;
  }
  grasp::convert::CoreRequest core;
  if (!grasp::convert::Prepare(request, &core, &out.response)) {
    out.label = "invalid_input";
    return out;
  }
  out.method = MethodLabel(core.options.method);

  // Step 2: a warm start from the cache (keyed by id and geometry).
  const bool cacheable = !id.empty() && config_.cache_capacity > 0 && !call.read_only;
  const uint64_t fingerprint = cacheable ? Fingerprint(core.grasp) : 0;
  grasp::ForceMatrix warm;
  bool have_warm = false, missed = false;
  if (cacheable && !request.options().cold_start() && WarmStartable(core.options.method)) {
    switch (cache_->Get(id, fingerprint, &warm)) {
      case WarmStartCache::Lookup::kHit:
        have_warm = true;
        break;
      case WarmStartCache::Lookup::kMiss:
      case WarmStartCache::Lookup::kStale:
        missed = true;
        break;
    }
  }

  // Step 3: the solve, holding a solver slot while computing.
  SolverSlots::Hold own_slot(&slots_);
  SolverSlots::Hold& slot = held != nullptr ? *held : own_slot;
  grasp::SolveHooks hooks;
  hooks.should_stop = should_stop;
  bool write_failed = false;
  // WatchTraces: empty, and the solve untraced, when nobody watches.
  const TraceHub::Call traced = traces_.Begin(call.rpc, id);
  if (traced && sink == nullptr) {
    hooks.trace_every = std::max(1, request.options().trace_every());
    hooks.on_iteration = [&traced](const grasp::IterationEvent& e) {
      traced.Iteration([&e](grasp::v1::Iteration* it) { grasp::convert::ToProto(e, it); });
      return true;
    };
  }
  if (sink != nullptr) {
    hooks.trace_every = std::max(1, request.options().trace_every());
    hooks.on_iteration = [&](const grasp::IterationEvent& e) {
      grasp::v1::SolveEvent event;
      grasp::convert::ToProto(e, event.mutable_iteration());
      traced.Iteration([&event](grasp::v1::Iteration* it) { *it = event.iteration(); });
      // No slot is held while the write may block on the reader.
      slot.Release();
      if (!(*sink)(event)) {
        write_failed = true;
        return false;
      }
      metrics_->CountStreamEvent();
      return slot.Acquire(should_stop);
    };
  }
  if (!slot.Acquire(should_stop)) return stopped("while queued", false);
  solve_start = std::chrono::steady_clock::now();
  grasp::SolveSummary summary =
      grasp::Solve(core.grasp, core.wrench, core.options, have_warm ? &warm : nullptr, hooks);
  bool warm_start_used = summary.warm_started;
  // A warm start must never make an answer worse: a warm-started Newton
  // that ran out of iterations is solved again from the safe initial values
  // (a stream then shows the cold solve's iterations after the first ones).
  if (summary.warm_started && summary.status == grasp::Status::kIterationLimit &&
      slot.Acquire(should_stop)) {
    summary = grasp::Solve(core.grasp, core.wrench, core.options, nullptr, hooks);
    warm_start_used = false;
  }
  slot.Release();
  // (A request the core refuses as invalid was never a cache lookup's
  // business: five of them counted five misses.)
  if (summary.status != grasp::Status::kInvalidInput) {
    if (have_warm) metrics_->CountWarmStart(warm_start_used ? "hit" : "rejected");
    if (missed) metrics_->CountWarmStart("miss");
  }
  if (summary.status == grasp::Status::kCancelled) return stopped("during the solve", write_failed);

  // Step 4: the answer, and the cache for the next call with this id.
  grasp::convert::Answer(request, summary, &out.response);
  if (traced) traced.Result(out.response);  // WatchTraces: the call's last event
  out.label = Lower(grasp::StatusName(summary.status));
  const bool answered =
      summary.status == grasp::Status::kOptimal || summary.status == grasp::Status::kIterationLimit;
  if (answered || summary.status == grasp::Status::kConeViolated) ObserveAnswer(summary);
  // Unsafe forces are never anyone's warm start.
  if (cacheable && answered) cache_->Put(id, fingerprint, summary.forces);
  return out;
}

Outcome SolveService::Serve(const CallInfo& call, const grasp::v1::SolveRequest& request,
                            const EventSink* sink) {
  Outcome refused;
  const Admission::Ticket ticket =
      Admit(call, sink != nullptr ? Admission::Pool::kStream : Admission::Pool::kUnary, &refused);
  if (!ticket) return refused;
  return Answer(call, request, sink);
}

}  // namespace graspd
