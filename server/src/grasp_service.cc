#include "grasp_service.h"

#include <chrono>
#include <memory>

#include <spdlog/spdlog.h>

#include "convert/conversion.h"
#include "convert/grpc_status.h"
#include "grasp/core/solver.h"

namespace graspd {
namespace {

using Clock = std::chrono::steady_clock;

// Counts a request in flight for its lifetime.
class InflightGuard {
 public:
  InflightGuard(std::atomic<int>* counter, Metrics* metrics)
      : counter_(counter), metrics_(metrics) {
    count_ = counter_->fetch_add(1) + 1;
    metrics_->inflight().Increment();
  }
  ~InflightGuard() {
    counter_->fetch_sub(1);
    metrics_->inflight().Decrement();
  }
  int count() const { return count_; }

 private:
  std::atomic<int>* counter_;
  Metrics* metrics_;
  int count_;
};

const char* MethodLabel(grasp::Method m) {
  switch (m) {
    case grasp::Method::kNewton: return "newton";
    case grasp::Method::kGradientFlow: return "gradient_flow";
    case grasp::Method::kInitialOnly: return "initial_only";
  }
  return "unknown";
}

}  // namespace

GraspService::GraspService(const Config& config, Metrics* metrics,
                           WarmStartCache* cache, std::string token)
    : config_(config),
      metrics_(metrics),
      cache_(cache),
      token_(std::move(token)),
      max_inflight_(config.ResolvedMaxInflight()),
      free_slots_(config.ResolvedWorkers()) {}

namespace {

CallInfo FromContext(const char* rpc, grpc::ServerContext* context) {
  CallInfo call;
  call.rpc = rpc;
  call.peer = context->peer();
  const auto& md = context->client_metadata();
  if (auto it = md.find("authorization"); it != md.end()) {
    call.authorization.assign(it->second.data(), it->second.size());
  }
  // Polled once per iteration, so kept cheap: the deadline is read once, and
  // IsCancelled (microseconds in the sync API) is asked at most every 200 us.
  const auto deadline = context->deadline();
  call.deadline_passed = [deadline] { return std::chrono::system_clock::now() > deadline; };
  auto last_check = std::make_shared<Clock::time_point>(Clock::now());
  auto cancelled = std::make_shared<bool>(false);
  call.cancelled = [context, last_check, cancelled] {
    const Clock::time_point now = Clock::now();
    if (!*cancelled && now - *last_check > std::chrono::microseconds(200)) {
      *last_check = now;
      *cancelled = context->IsCancelled();
    }
    return *cancelled;
  };
  return call;
}

}  // namespace

grpc::Status GraspService::Solve(grpc::ServerContext* context,
                                 const grasp::v1::SolveRequest* request,
                                 grasp::v1::SolveResponse* response) {
  return Serve(FromContext("Solve", context), *request, response, nullptr);
}

grpc::Status GraspService::StreamIterations(
    grpc::ServerContext* context, const grasp::v1::SolveRequest* request,
    grpc::ServerWriter<grasp::v1::SolveEvent>* writer) {
  grasp::v1::SolveResponse response;
  // Write blocks while the client's flow-control window is full, so a slow
  // reader slows the solve instead of growing a buffer.
  const EventSink sink = [writer](const grasp::v1::SolveEvent& e) { return writer->Write(e); };
  return Serve(FromContext("StreamIterations", context), *request, &response, &sink);
}

grpc::Status GraspService::Serve(const CallInfo& call, const grasp::v1::SolveRequest& request,
                                 grasp::v1::SolveResponse* response, const EventSink* sink) {
  const char* rpc = call.rpc;
  const Clock::time_point start = Clock::now();
  calls_seen_.fetch_add(1);
  InflightGuard guard(&inflight_, metrics_);
  std::string method = "unknown";
  std::string outcome = "error";

  const auto finish = [&](grpc::Status status) {
    metrics_->CountRequest(rpc, grasp::convert::GrpcCodeName(status.error_code()));
    metrics_->ObserveSolve(rpc, method, outcome,
                           std::chrono::duration<double>(Clock::now() - start).count());
    if (!status.ok()) {
      spdlog::warn("{} failed: code={} grasp_id='{}' peer={} message={}", rpc,
                   grasp::convert::GrpcCodeName(status.error_code()), request.grasp().id(), call.peer,
                   status.error_message());
    }
    return status;
  };
  const auto should_stop = [&call] {
    return (call.cancelled && call.cancelled()) ||
           (call.deadline_passed && call.deadline_passed());
  };
  const auto deadline_passed = [&call] { return call.deadline_passed && call.deadline_passed(); };

  if (draining_) {
    outcome = "rejected";
    return finish(grpc::Status(grpc::UNAVAILABLE, "graspd is draining; retry elsewhere"));
  }
  // Authentication, then admission: never queue beyond the bound.
  if (!token_.empty()) {
    if (call.authorization != "Bearer " + token_) {
      return finish(grpc::Status(grpc::UNAUTHENTICATED,
                                 "missing or wrong 'authorization: Bearer <token>'"));
    }
  }
  if (guard.count() > max_inflight_) {
    outcome = "rejected";
    return finish(grpc::Status(
        grpc::RESOURCE_EXHAUSTED,
        "server at capacity (" + std::to_string(max_inflight_) + " requests in flight)"));
  }
  if (request.grasp().contacts_size() > config_.max_contacts) {
    return finish(grpc::Status(
        grpc::INVALID_ARGUMENT,
        "grasp has " + std::to_string(request.grasp().contacts_size()) +
            " contacts; this server accepts at most " +
            std::to_string(config_.max_contacts) + " (--max-contacts)"));
  }
  grasp::convert::CoreRequest core;
  std::string error;
  if (!grasp::convert::FromProto(request, &core, &error)) {
    return finish(grpc::Status(grpc::INVALID_ARGUMENT, error));
  }
  method = MethodLabel(core.options.method);

  // Warm start from the cache (keyed by id and geometry fingerprint).
  const std::string& id = request.grasp().id();
  const bool cacheable = !id.empty() && config_.cache_capacity > 0 && !call.read_only;
  const uint64_t fingerprint = cacheable ? Fingerprint(core.grasp) : 0;
  grasp::ForceMatrix warm;
  bool have_warm = false;
  if (cacheable && !request.options().cold_start() &&
      core.options.method != grasp::Method::kInitialOnly) {
    switch (cache_->Get(id, fingerprint, &warm)) {
      case WarmStartCache::Lookup::kHit: have_warm = true; break;
      case WarmStartCache::Lookup::kMiss:
      case WarmStartCache::Lookup::kStale: metrics_->CountWarmStart("miss"); break;
    }
  }

  grasp::SolveHooks hooks;
  hooks.should_stop = should_stop;
  bool write_failed = false;
  if (sink != nullptr) {
    hooks.trace_every = std::max(1, request.options().trace_every());
    hooks.on_iteration = [&](const grasp::IterationEvent& e) {
      grasp::v1::SolveEvent event;
      grasp::convert::ToProto(e, event.mutable_iteration());
      if (!(*sink)(event)) {
        write_failed = true;
        return false;
      }
      metrics_->CountStreamEvent();
      return true;
    };
  }

  // Wait for a solver slot (bounded: at most max_inflight callers wait).
  {
    std::unique_lock<std::mutex> lock(slots_mutex_);
    while (free_slots_ == 0) {
      if (slots_free_.wait_for(lock, std::chrono::milliseconds(20)) == std::cv_status::timeout &&
          hooks.should_stop()) {
        outcome = "cancelled";
        return finish(deadline_passed()
                          ? grpc::Status(grpc::DEADLINE_EXCEEDED, "deadline passed while queued")
                          : grpc::Status(grpc::CANCELLED, "cancelled while queued"));
      }
    }
    --free_slots_;
  }
  grasp::SolveSummary summary =
      grasp::Solve(core.grasp, core.wrench, core.options, have_warm ? &warm : nullptr, hooks);
  {
    std::lock_guard<std::mutex> lock(slots_mutex_);
    ++free_slots_;
  }
  slots_free_.notify_one();
  if (have_warm) metrics_->CountWarmStart(summary.warm_started ? "hit" : "rejected");

  grasp::convert::ToProto(summary, response);
  response->set_grasp_id(id);
  outcome = grasp::StatusName(summary.status);
  for (char& ch : outcome) ch = static_cast<char>(std::tolower(ch));

  switch (summary.status) {
    case grasp::Status::kOptimal:
    case grasp::Status::kIterationLimit:
      break;
    case grasp::Status::kInvalidInput:
      return finish(grpc::Status(grpc::INVALID_ARGUMENT, summary.message));
    case grasp::Status::kConeViolated:
      // The literal flow's experiment: forces and trace come back, marked
      // unsafe by the status (and never cached as a warm start).
      break;
    case grasp::Status::kInternalError:
      return finish(grpc::Status(grpc::INTERNAL, summary.message));
    case grasp::Status::kInfeasibleWrench:
    case grasp::Status::kMarginUnreachable:
    case grasp::Status::kInitialLimit:
    {
      // The status carries no response: warnings travel in the message.
      std::string message = std::string(grasp::StatusName(summary.status)) + ": " +
                            summary.message;
      for (const std::string& w : summary.warnings) message += "; warning: " + w;
      return finish(grpc::Status(grpc::FAILED_PRECONDITION, message));
    }
    case grasp::Status::kCancelled:
      if (deadline_passed()) {
        return finish(grpc::Status(grpc::DEADLINE_EXCEEDED, "deadline passed during the solve"));
      }
      return finish(grpc::Status(grpc::CANCELLED,
                                 write_failed ? "client stopped reading the stream"
                                              : "cancelled by the client"));
  }

  if (cacheable && summary.status != grasp::Status::kConeViolated) {
    cache_->Put(id, fingerprint, summary.forces);
    metrics_->SetCacheEntries(static_cast<double>(cache_->size()));
  }
  metrics_->ObserveIterations("initial", summary.initial.iterations);
  metrics_->ObserveIterations("optimize", summary.iterations);
  metrics_->ObserveMinMargin(summary.min_margin);

  if (sink != nullptr) {
    grasp::v1::SolveEvent last;
    *last.mutable_result() = *response;
    if (!(*sink)(last)) {
      return finish(grpc::Status(grpc::CANCELLED, "client stopped reading the stream"));
    }
    metrics_->CountStreamEvent();
  }
  return finish(grpc::Status::OK);
}

}  // namespace graspd
