#include "grasp_service.h"

#include <algorithm>
#include <chrono>
#include <memory>
#include <vector>

#include <spdlog/fmt/fmt.h>
#include <spdlog/spdlog.h>

#include "convert/conversion.h"
#include "convert/grpc_status.h"
#include "grasp/core/solver.h"
#include "logging.h"

namespace graspd {
namespace {

using Clock = std::chrono::steady_clock;
using grasp::v1::GraspForceOptimizer;

// Counts a request being served, admitted or not, for its lifetime (the
// inflight gauge).
class InflightGuard {
 public:
  explicit InflightGuard(Metrics* metrics) : metrics_(metrics) { metrics_->inflight().Increment(); }
  ~InflightGuard() { metrics_->inflight().Decrement(); }

 private:
  Metrics* metrics_;
};

const char* MethodLabel(grasp::Method m) {
  switch (m) {
    case grasp::Method::kNewton: return "newton";
    case grasp::Method::kGradientFlow: return "gradient_flow";
    case grasp::Method::kInitialOnly: return "initial_only";
  }
  return "unknown";
}

// Only Newton's answer is defined by the problem alone: a gradient flow's
// (bounded number of steps) and the initial values are defined by their
// start, so another caller's forces must never be their start.
bool WarmStartable(grasp::Method m) { return m == grasp::Method::kNewton; }

bool ParseRequest(const grpc::ByteBuffer& bytes, google::protobuf::Message* request) {
  std::vector<grpc::Slice> slices;
  if (!bytes.Dump(&slices).ok()) return false;
  std::string data;
  data.reserve(bytes.Length());
  for (const grpc::Slice& s : slices) {
    data.append(reinterpret_cast<const char*>(s.begin()), s.size());
  }
  return request->ParseFromString(data);
}

grpc::Status Unparsable() {
  return grpc::Status(grpc::INVALID_ARGUMENT,
                      "request does not parse as " +
                          grasp::v1::SolveRequest::descriptor()->full_name());
}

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

GraspService::GraspService(const Config& config, Metrics* metrics,
                           WarmStartCache* cache, std::string token)
    : config_(config),
      metrics_(metrics),
      cache_(cache),
      auth_(std::move(token)),
      solve_method_("/" + std::string(GraspForceOptimizer::service_full_name()) + "/Solve"),
      stream_method_("/" + std::string(GraspForceOptimizer::service_full_name()) +
                     "/StreamIterations"),
      admission_(config.ResolvedMaxInflight(), config.ResolvedMaxStreams()),
      slots_(config.ResolvedWorkers()),
      watchdog_(std::chrono::duration_cast<Clock::duration>(
          std::chrono::duration<double>(config.stall_timeout_seconds))),
      watch_method_("/" + std::string(GraspForceOptimizer::service_full_name()) + "/WatchTraces"),
      traces_(metrics, config.max_watchers) {
  AddMethod(new grpc::internal::RpcServiceMethod(
      solve_method_.c_str(), grpc::internal::RpcMethod::NORMAL_RPC,
      new grpc::internal::RpcMethodHandler<GraspService, grpc::ByteBuffer,
                                           grasp::v1::SolveResponse>(
          [](GraspService* service, grpc::ServerContext* context,
             const grpc::ByteBuffer* request, grasp::v1::SolveResponse* response) {
            return service->Solve(context, request, response);
          },
          this)));
  AddMethod(new grpc::internal::RpcServiceMethod(
      stream_method_.c_str(), grpc::internal::RpcMethod::SERVER_STREAMING,
      new grpc::internal::ServerStreamingHandler<GraspService, grpc::ByteBuffer,
                                                 grasp::v1::SolveEvent>(
          [](GraspService* service, grpc::ServerContext* context,
             const grpc::ByteBuffer* request, grpc::ServerWriter<grasp::v1::SolveEvent>* writer) {
            return service->StreamIterations(context, request, writer);
          },
          this)));
  AddMethod(new grpc::internal::RpcServiceMethod(
      watch_method_.c_str(), grpc::internal::RpcMethod::SERVER_STREAMING,
      new grpc::internal::ServerStreamingHandler<GraspService, grpc::ByteBuffer,
                                                 grasp::v1::TraceEvent>(
          [](GraspService* service, grpc::ServerContext* context,
             const grpc::ByteBuffer* request, grpc::ServerWriter<grasp::v1::TraceEvent>* writer) {
            return service->WatchTraces(context, request, writer);
          },
          this)));
}

grpc::Status GraspService::Solve(grpc::ServerContext* context, const grpc::ByteBuffer* bytes,
                                 grasp::v1::SolveResponse* response) {
  const CallInfo call = FromContext("Solve", context);
  grasp::v1::SolveRequest request;
  if (!ParseRequest(*bytes, &request)) {
    return Finish(call, "", Clock::now(), "unknown", "error", Unparsable());
  }
  return Serve(call, request, response, nullptr);
}

grpc::Status GraspService::StreamIterations(grpc::ServerContext* context,
                                            const grpc::ByteBuffer* bytes,
                                            grpc::ServerWriter<grasp::v1::SolveEvent>* writer) {
  CallInfo call = FromContext("StreamIterations", context);
  grasp::v1::SolveRequest request;
  if (!ParseRequest(*bytes, &request)) {
    return Finish(call, "", Clock::now(), "unknown", "error", Unparsable());
  }
  // Write blocks while the client's flow-control window is full; a reader
  // that takes nothing for --stall-timeout gets its call cancelled.
  StallWatchdog::Watch watch(&watchdog_, [context] { context->TryCancel(); });
  call.stalled = [&watch] { return watch.stalled(); };
  const EventSink sink = [writer, &watch](const grasp::v1::SolveEvent& e) {
    watch.WriteStarting();
    const bool ok = writer->Write(e);
    watch.WriteDone();
    return ok;
  };
  grasp::v1::SolveResponse response;
  return Serve(call, request, &response, &sink);
}

grpc::Status GraspService::WatchTraces(grpc::ServerContext* context,
                                       const grpc::ByteBuffer* bytes,
                                       grpc::ServerWriter<grasp::v1::TraceEvent>* writer) {
  const CallInfo call = FromContext("WatchTraces", context);
  // Counted, not timed: a watch lasts as long as its watcher wants.
  const auto finish = [&](grpc::Status status) {
    metrics_->CountRequest(call.rpc, grasp::convert::GrpcCodeName(status.error_code()));
    if (!status.ok() && status.error_code() != grpc::CANCELLED) {
      spdlog::warn("{} failed: code={} peer={} message={}", call.rpc,
                   grasp::convert::GrpcCodeName(status.error_code()), ForLog(call.peer),
                   ForLog(status.error_message(), 512));
    }
    return status;
  };
  grasp::v1::WatchTracesRequest request;
  if (!ParseRequest(*bytes, &request)) {
    return finish(grpc::Status(grpc::INVALID_ARGUMENT,
                               "request does not parse as " +
                                   grasp::v1::WatchTracesRequest::descriptor()->full_name()));
  }
  if (admission_.draining()) {
    return finish(grpc::Status(grpc::UNAVAILABLE, "graspd is draining; retry elsewhere"));
  }
  if (!auth_.Allows(call.authorization)) {
    return finish(grpc::Status(grpc::UNAUTHENTICATED,
                               "missing or wrong 'authorization: Bearer <token>'"));
  }
  TraceHub::Subscription watcher;
  if (grpc::Status refused = Watch(request, &watcher); !refused.ok()) return finish(refused);
  // A watcher that takes no data for --stall-timeout is ended, as a stream
  // is; its queue only drops meanwhile.
  StallWatchdog::Watch watch(&watchdog_, [context] { context->TryCancel(); });
  std::vector<TraceHub::EventPtr> events;
  bool reading = true;
  while (reading && !context->IsCancelled()) {
    if (!watcher->Take(&events, std::chrono::milliseconds(200))) {
      return finish(grpc::Status(grpc::UNAVAILABLE, "graspd is draining; watch elsewhere"));
    }
    for (const TraceHub::EventPtr& e : events) {
      watch.WriteStarting();
      reading = writer->Write(*e);
      watch.WriteDone();
      if (!reading) break;
    }
  }
  return finish(watch.stalled() ? Stalled() : grpc::Status(grpc::CANCELLED, "watcher went away"));
}

grpc::Status GraspService::Watch(const grasp::v1::WatchTracesRequest& request,
                                 TraceHub::Subscription* watcher) {
  const double f = request.sample_fraction();
  if (!(f >= 0 && f <= 1)) {
    return grpc::Status(grpc::INVALID_ARGUMENT, "sample_fraction is " + fmt::format("{:g}", f) +
                                                    "; give 0 (every call) or (0, 1]");
  }
  if (request.grasp_id_prefix().size() > kMaxGraspIdBytes) {
    return grpc::Status(grpc::INVALID_ARGUMENT,
                        "grasp_id_prefix is longer than a grasp id may be (" +
                            std::to_string(kMaxGraspIdBytes) + " bytes)");
  }
  std::string error;
  bool draining = false;
  *watcher = traces_.Subscribe(request.grasp_id_prefix(), f, &error, &draining);
  if (!*watcher) {
    return grpc::Status(draining ? grpc::UNAVAILABLE : grpc::RESOURCE_EXHAUSTED, error);
  }
  return grpc::Status::OK;
}

grpc::Status GraspService::Finish(const CallInfo& call, const std::string& grasp_id,
                                  Clock::time_point start, const std::string& method,
                                  const std::string& outcome, grpc::Status status) {
  metrics_->CountRequest(call.rpc, grasp::convert::GrpcCodeName(status.error_code()));
  metrics_->ObserveSolve(call.rpc, method, outcome,
                         std::chrono::duration<double>(Clock::now() - start).count());
  if (!status.ok()) {
    spdlog::warn("{} failed: code={} grasp_id={} peer={} message={}", call.rpc,
                 grasp::convert::GrpcCodeName(status.error_code()), ForLog(grasp_id),
                 ForLog(call.peer), ForLog(status.error_message(), 512));
  }
  return status;
}

grpc::Status GraspService::Serve(const CallInfo& call, const grasp::v1::SolveRequest& request,
                                 grasp::v1::SolveResponse* response, const EventSink* sink) {
  const Clock::time_point start = Clock::now();
  InflightGuard guard(metrics_);
  const std::string& id = request.grasp().id();
  std::string method = "unknown";
  const auto finish = [&](const std::string& outcome, grpc::Status status) {
    return Finish(call, id, start, method, outcome, std::move(status));
  };
  const auto deadline_passed = [&call] { return call.deadline_passed && call.deadline_passed(); };
  const auto should_stop = [&call, &deadline_passed] {
    return (call.cancelled && call.cancelled()) || deadline_passed();
  };
  const auto stopped = [&](const char* when) {
    return deadline_passed()
               ? grpc::Status(grpc::DEADLINE_EXCEEDED, std::string("deadline passed ") + when)
               : grpc::Status(grpc::CANCELLED, std::string("cancelled ") + when);
  };

  if (admission_.draining()) {
    return finish("rejected", grpc::Status(grpc::UNAVAILABLE, "graspd is draining; retry elsewhere"));
  }
  // Authentication, then admission: never queue beyond the bound.
  if (!auth_.Allows(call.authorization)) {
    return finish("error", grpc::Status(grpc::UNAUTHENTICATED,
                                        "missing or wrong 'authorization: Bearer <token>'"));
  }
  const Admission::Pool pool = sink != nullptr ? Admission::Pool::kStream : Admission::Pool::kUnary;
  const Admission::Ticket ticket = admission_.Admit(pool);
  if (!ticket) {
    if (admission_.draining()) {
      return finish("rejected",
                    grpc::Status(grpc::UNAVAILABLE, "graspd is draining; retry elsewhere"));
    }
    const std::string bound = std::to_string(admission_.limit(pool));
    return finish("rejected",
                  grpc::Status(grpc::RESOURCE_EXHAUSTED,
                               pool == Admission::Pool::kUnary
                                   ? "server at capacity (" + bound +
                                         " unary calls in flight, --max-inflight)"
                                   : "server at capacity (" + bound +
                                         " streams open, --max-streams)"));
  }
  if (id.size() > kMaxGraspIdBytes) {
    return finish("error", grpc::Status(grpc::INVALID_ARGUMENT,
                                        "grasp.id is " + std::to_string(id.size()) +
                                            " bytes; this server accepts at most " +
                                            std::to_string(kMaxGraspIdBytes)));
  }
  if (request.grasp().contacts_size() > config_.max_contacts) {
    return finish("error",
                  grpc::Status(grpc::INVALID_ARGUMENT,
                               "grasp has " + std::to_string(request.grasp().contacts_size()) +
                                   " contacts; this server accepts at most " +
                                   std::to_string(config_.max_contacts) + " (--max-contacts)"));
  }
  grasp::convert::CoreRequest core;
  std::string error;
  if (!grasp::convert::FromProto(request, &core, &error)) {
    return finish("error", grpc::Status(grpc::INVALID_ARGUMENT, error));
  }
  method = MethodLabel(core.options.method);

  // Warm start from the cache (keyed by id and geometry fingerprint).
  const bool cacheable = !id.empty() && config_.cache_capacity > 0 && !call.read_only;
  const uint64_t fingerprint = cacheable ? Fingerprint(core.grasp) : 0;
  grasp::ForceMatrix warm;
  bool have_warm = false;
  if (cacheable && !request.options().cold_start() && WarmStartable(core.options.method)) {
    switch (cache_->Get(id, fingerprint, &warm)) {
      case WarmStartCache::Lookup::kHit: have_warm = true; break;
      case WarmStartCache::Lookup::kMiss:
      case WarmStartCache::Lookup::kStale: metrics_->CountWarmStart("miss"); break;
    }
  }

  SolverSlots::Hold slot(&slots_);
  grasp::SolveHooks hooks;
  hooks.should_stop = should_stop;
  bool write_failed = false;
  // WatchTraces: empty, and the solve untraced, when nobody watches.
  const TraceHub::Call traced = traces_.Begin(call.rpc, id);
  if (traced && sink == nullptr) {
    hooks.trace_every = std::max(1, request.options().trace_every());
    hooks.on_iteration = [&traced](const grasp::IterationEvent& e) {
      traced.Iteration([&e](grasp::v1::Iteration* out) { grasp::convert::ToProto(e, out); });
      return true;
    };
  }
  if (sink != nullptr) {
    hooks.trace_every = std::max(1, request.options().trace_every());
    hooks.on_iteration = [&](const grasp::IterationEvent& e) {
      grasp::v1::SolveEvent event;
      grasp::convert::ToProto(e, event.mutable_iteration());
      traced.Iteration([&event](grasp::v1::Iteration* out) { *out = event.iteration(); });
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

  // Wait for a solver slot (bounded: at most max_inflight callers wait).
  if (!slot.Acquire(should_stop)) return finish("cancelled", stopped("while queued"));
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
  if (have_warm) metrics_->CountWarmStart(warm_start_used ? "hit" : "rejected");

  grasp::convert::ToProto(summary, response);
  response->set_grasp_id(id);
  if (traced) traced.Result(*response);  // WatchTraces: the call's last event
  std::string outcome = grasp::StatusName(summary.status);
  for (char& ch : outcome) ch = static_cast<char>(std::tolower(ch));

  switch (summary.status) {
    case grasp::Status::kOptimal:
    case grasp::Status::kIterationLimit:
      break;
    case grasp::Status::kInvalidInput:
      return finish(outcome, grpc::Status(grpc::INVALID_ARGUMENT, summary.message));
    case grasp::Status::kConeViolated:
      // The literal flow's experiment: forces and trace come back, marked
      // unsafe by the status (and never cached as a warm start).
      break;
    case grasp::Status::kInternalError:
      return finish(outcome, grpc::Status(grpc::INTERNAL, summary.message));
    case grasp::Status::kInfeasibleWrench:
    case grasp::Status::kMarginUnreachable:
    case grasp::Status::kInitialLimit:
    {
      // The status carries no response: warnings travel in the message.
      std::string message = std::string(grasp::StatusName(summary.status)) + ": " +
                            summary.message;
      for (const std::string& w : summary.warnings) message += "; warning: " + w;
      return finish(outcome, grpc::Status(grpc::FAILED_PRECONDITION, message));
    }
    case grasp::Status::kCancelled:
      if (call.stalled && call.stalled()) return finish("stalled", Stalled());
      if (deadline_passed()) return finish(outcome, stopped("during the solve"));
      return finish(outcome, grpc::Status(grpc::CANCELLED,
                                          write_failed ? "client stopped reading the stream"
                                                       : "cancelled by the client"));
  }

  if (cacheable && summary.status != grasp::Status::kConeViolated) {
    cache_->Put(id, fingerprint, summary.forces);
  }
  metrics_->ObserveIterations("initial", summary.initial.iterations);
  metrics_->ObserveIterations("optimize", summary.iterations);
  metrics_->ObserveMinMargin(summary.min_margin);

  if (sink != nullptr) {
    grasp::v1::SolveEvent last;
    *last.mutable_result() = *response;
    if (!(*sink)(last)) {
      if (call.stalled && call.stalled()) return finish("stalled", Stalled());
      return finish("cancelled", grpc::Status(grpc::CANCELLED, "client stopped reading the stream"));
    }
    metrics_->CountStreamEvent();
  }
  return finish(outcome, grpc::Status::OK);
}

grpc::Status GraspService::Stalled() const {
  return grpc::Status(grpc::CANCELLED, "client took no data for " +
                                           fmt::format("{:g} s", config_.stall_timeout_seconds) +
                                           " (--stall-timeout); stream ended");
}

}  // namespace graspd
