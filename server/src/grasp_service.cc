#include "grasp_service.h"

#include <grpcpp/support/proto_buffer_reader.h>
#include <spdlog/spdlog.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "convert/grpc_status.h"
#include "convert/status_table.h"
#include "logging.h"

namespace graspd {
namespace {

using Clock = std::chrono::steady_clock;
using grasp::v1::GraspForceOptimizer;

// Parsed from gRPC's slices in place (no copy into one string first).
bool ParseBytes(const grpc::ByteBuffer& bytes, google::protobuf::Message* message) {
  if (!bytes.Valid()) return false;
  // The reader only reads the buffer; it takes it by pointer.
  grpc::ProtoBufferReader reader(const_cast<grpc::ByteBuffer*>(&bytes));
  return reader.status().ok() && message->ParseFromZeroCopyStream(&reader);
}

std::string Unparsable(const google::protobuf::Message& message) {
  return "request does not parse as " + message.GetDescriptor()->full_name();
}

// The cancellation state of a call, polled once per iteration (from every
// thread of a batch), so kept cheap: IsCancelled (microseconds in the sync
// API) is asked at most every 200 us.
struct CancelPoll {
  explicit CancelPoll(grpc::ServerContextBase* c) : context(c) {}
  bool operator()() {
    if (cancelled.load(std::memory_order_relaxed)) return true;
    const int64_t now = Clock::now().time_since_epoch().count();
    int64_t last = last_check.load(std::memory_order_relaxed);
    if (now - last > std::chrono::nanoseconds(std::chrono::microseconds(200)).count() &&
        last_check.compare_exchange_strong(last, now)) {
      if (context->IsCancelled()) cancelled = true;
    }
    return cancelled.load(std::memory_order_relaxed);
  }
  grpc::ServerContextBase* context;
  std::atomic<int64_t> last_check{Clock::now().time_since_epoch().count()};
  std::atomic<bool> cancelled{false};
};

CallInfo FromContext(const char* rpc, grpc::ServerContextBase* context) {
  CallInfo call;
  call.rpc = rpc;
  call.peer = context->peer();
  const auto& md = context->client_metadata();
  if (auto it = md.find("authorization"); it != md.end()) {
    call.authorization.assign(it->second.data(), it->second.size());
  }
  const auto deadline = context->deadline();
  call.deadline_passed = [deadline] { return std::chrono::system_clock::now() > deadline; };
  // Transit (the client's deadline timer against the server's) took tens of
  // milliseconds on a loaded machine; a quarter of a second covers it. Only
  // for calls that had more than that to begin with: for a shorter one the
  // window would cover its whole life, and every cancel would read as its
  // deadline.
  constexpr auto kTransit = std::chrono::milliseconds(250);
  const bool long_enough = deadline - std::chrono::system_clock::now() > kTransit;
  call.deadline_near = [deadline, long_enough, kTransit] {
    return long_enough && std::chrono::system_clock::now() > deadline - kTransit;
  };
  auto poll = std::make_shared<CancelPoll>(context);
  call.cancelled = [poll] { return (*poll)(); };
  return call;
}

grpc::Status ToGrpc(const CallEnd& end) {
  return end.code == grpc::OK ? grpc::Status::OK : grpc::Status(end.code, end.message);
}

// A unary request that does not parse. A call that ended before its message
// arrived (a load generator closing its connections at the end, a client's
// deadline) reaches the handler without one (no buffer at all, which no
// client sends on purpose): that is a cancellation, not bad input.
Outcome Undecodable(grpc::ServerContextBase* context, const grpc::ByteBuffer& bytes,
                    const google::protobuf::Message& message) {
  Outcome out;
  if (!bytes.Valid() || context->IsCancelled()) {
    out.refusal = Refusal::kCancelled;
    out.label = "cancelled";
    out.message = "the call ended before its request message arrived";
    return out;
  }
  out.refusal = Refusal::kUndecodable;
  out.label = "error";
  out.message = Unparsable(message);
  return out;
}

// A flag's seconds as the watchdogs' clock ticks.
Clock::duration Seconds(double seconds) {
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
}

}  // namespace

GraspService::GraspService(SolveService* service)
    : service_(service),
      watchdog_(Seconds(service->config().stall_timeout_seconds)),
      idle_watchdog_(Seconds(service->config().stream_idle_seconds)),
      // Room for a task per admitted Solve and a lane per worker of each
      // admitted batch, on every worker.
      pool_(service->workers(),
            (service->config().ResolvedMaxInflight() + service->config().ResolvedMaxBatches()) *
                service->workers()) {
  const std::string prefix = "/" + std::string(GraspForceOptimizer::service_full_name()) + "/";
  for (const char* name :
       {"Solve", "StreamIterations", "SolveBatch", "SolveStream", "WatchTraces"}) {
    method_names_.push_back(prefix + name);
  }
  AddMethod(new grpc::internal::RpcServiceMethod(method_names_[0].c_str(),
                                                 grpc::internal::RpcMethod::NORMAL_RPC, nullptr));
  MarkMethodCallback(
      0, new grpc::internal::CallbackUnaryHandler<grpc::ByteBuffer, grasp::v1::SolveResponse>(
             [this](grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                    grasp::v1::SolveResponse* response) {
               return Solve(context, request, response);
             }));
  AddMethod(new grpc::internal::RpcServiceMethod(
      method_names_[1].c_str(), grpc::internal::RpcMethod::SERVER_STREAMING,
      new grpc::internal::ServerStreamingHandler<GraspService, grpc::ByteBuffer,
                                                 grasp::v1::SolveEvent>(
          [](GraspService* s, grpc::ServerContext* context, const grpc::ByteBuffer* request,
             grpc::ServerWriter<grasp::v1::SolveEvent>* writer) {
            return s->StreamIterations(context, request, writer);
          },
          this)));
  AddMethod(new grpc::internal::RpcServiceMethod(method_names_[2].c_str(),
                                                 grpc::internal::RpcMethod::NORMAL_RPC, nullptr));
  MarkMethodCallback(
      2, new grpc::internal::CallbackUnaryHandler<grpc::ByteBuffer, grasp::v1::SolveBatchResponse>(
             [this](grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                    grasp::v1::SolveBatchResponse* response) {
               return SolveBatch(context, request, response);
             }));
  AddMethod(new grpc::internal::RpcServiceMethod(
      method_names_[3].c_str(), grpc::internal::RpcMethod::BIDI_STREAMING,
      new grpc::internal::BidiStreamingHandler<GraspService, grpc::ByteBuffer,
                                               grasp::v1::SolveResponse>(
          [](GraspService* s, grpc::ServerContext* context,
             grpc::ServerReaderWriter<grasp::v1::SolveResponse, grpc::ByteBuffer>* stream) {
            return s->SolveStream(context, stream);
          },
          this)));
  AddMethod(new grpc::internal::RpcServiceMethod(
      method_names_[4].c_str(), grpc::internal::RpcMethod::SERVER_STREAMING,
      new grpc::internal::ServerStreamingHandler<GraspService, grpc::ByteBuffer,
                                                 grasp::v1::TraceEvent>(
          [](GraspService* s, grpc::ServerContext* context, const grpc::ByteBuffer* request,
             grpc::ServerWriter<grasp::v1::TraceEvent>* writer) {
            return s->WatchTraces(context, request, writer);
          },
          this)));
}

grpc::Status GraspService::WatchTraces(grpc::ServerContext* context, const grpc::ByteBuffer* bytes,
                                       grpc::ServerWriter<grasp::v1::TraceEvent>* writer) {
  const CallInfo call = FromContext("WatchTraces", context);
  // Counted, not timed: a watch lasts as long as its watcher wants.
  const auto finish = [&](grpc::Status status) {
    service_->metrics()->CountRequest(call.rpc, grasp::convert::GrpcCodeName(status.error_code()));
    if (!status.ok() && status.error_code() != grpc::CANCELLED) {
      spdlog::warn("{} failed: code={} peer={} message={}", call.rpc,
                   grasp::convert::GrpcCodeName(status.error_code()), ForLog(call.peer),
                   ForLog(status.error_message(), 512));
    }
    return status;
  };
  grasp::v1::WatchTracesRequest request;
  if (!ParseBytes(*bytes, &request)) {
    return finish(grpc::Status(
        grpc::INVALID_ARGUMENT,
        "request does not parse as " + grasp::v1::WatchTracesRequest::descriptor()->full_name()));
  }
  if (service_->draining()) {
    return finish(grpc::Status(grpc::UNAVAILABLE, "graspd is draining; retry elsewhere"));
  }
  if (!service_->Authorized(call.authorization)) {
    return finish(
        grpc::Status(grpc::UNAUTHENTICATED, "missing or wrong 'authorization: Bearer <token>'"));
  }
  TraceHub::Subscription watcher;
  const Outcome refused = service_->Watch(request, &watcher);
  if (refused.refusal != Refusal::kNone) return finish(ToGrpc(SolveService::EndOf(refused)));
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
      reading = watch.Timed([&] { return writer->Write(*e); });
      if (!reading) break;
    }
  }
  return finish(watch.stalled() ? grpc::Status(grpc::CANCELLED, service_->StalledMessage())
                                : grpc::Status(grpc::CANCELLED, "watcher went away"));
}

grpc::Status GraspService::Finish(const CallInfo& call, Clock::time_point start,
                                  const Outcome& outcome) {
  const CallEnd end = SolveService::EndOf(outcome);
  service_->Record(call, start, outcome, end);
  return ToGrpc(end);
}

bool GraspService::RunsInline(const grasp::v1::SolveRequest& request) {
  const grasp::v1::SolveOptions& o = request.options();
  return (o.method() == grasp::v1::METHOD_UNSPECIFIED || o.method() == grasp::v1::NEWTON ||
          o.method() == grasp::v1::INITIAL_ONLY) &&
         !o.report_quality() && o.max_iterations() == 0 && o.max_initial_iterations() == 0 &&
         request.grasp().contacts_size() <= kInlineMaxContacts;
}

void GraspService::RefuseAtPoolCapacity(Outcome* out) const {
  out->refusal = Refusal::kAtCapacity;
  out->label = "rejected";
  out->message = "server at capacity (" + std::to_string(pool_.capacity()) +
                 " solver tasks queued, --max-inflight and --max-batches)";
}

void GraspService::End(PendingCall* call, Outcome outcome, grasp::v1::SolveResponse* answer) {
  // Released before the status goes out, as a synchronous handler's was:
  // the drain waits for admitted calls only.
  call->ticket.reset();
  const grpc::Status status = Finish(call->info, call->start, outcome);
  if (status.ok() && answer != nullptr) *answer = std::move(outcome.response);
  if (call->context != nullptr) {
    // (Solve's answer is given; a batch's items travel in its response.)
    if (!status.ok() && outcome.refusal == Refusal::kNone && answer != nullptr) {
      AddRefusedAnswer(outcome.response, call->context);
    }
    if (status.error_code() == grpc::RESOURCE_EXHAUSTED &&
        outcome.refusal != Refusal::kAtCapacity) {
      call->context->AddTrailingMetadata(grasp::convert::kRetryPushbackTrailer,
                                         grasp::convert::kDoNotRetry);
    }
  }
  call->reactor->Finish(status);
}

void AddRefusedAnswer(const grasp::v1::SolveResponse& response,
                      grpc::CallbackServerContext* context) {
  // A refused solve's answer is small: no forces or trace. Frames (9
  // doubles a contact), timings and initial values are left out.
  grasp::v1::SolveResponse refused = response;
  refused.clear_frames();
  refused.clear_timings();
  refused.clear_initial();
  std::string bytes = refused.SerializeAsString();
  if (bytes.size() > kMaxRefusedAnswerBytes) {
    refused.clear_warnings();
    refused.clear_violations();
    refused.set_message(refused.message().substr(0, 1024));
    bytes = refused.SerializeAsString();
  }
  if (bytes.size() <= kMaxRefusedAnswerBytes) {
    context->AddTrailingMetadata(grasp::convert::kRefusedAnswerTrailer, bytes);
  }
}

grpc::ServerUnaryReactor* GraspService::Solve(grpc::CallbackServerContext* context,
                                              const grpc::ByteBuffer* bytes,
                                              grasp::v1::SolveResponse* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  auto call = std::make_shared<UnaryCall>(service_->metrics(), reactor, response);
  call->info = FromContext("Solve", context);
  call->context = context;
  if (!ParseBytes(*bytes, &call->request)) {
    End(call.get(), Undecodable(context, *bytes, call->request), nullptr);
    return reactor;
  }
  Outcome refused;
  call->ticket.emplace(service_->Admit(call->info, Admission::Pool::kUnary, &refused));
  if (!*call->ticket) {
    End(call.get(), std::move(refused), nullptr);
    return reactor;
  }
  if (RunsInline(call->request)) {
    // Never waits for a slot here: a busy solver sends the call to the pool.
    SolverSlots::Hold slot(service_->slots());
    if (slot.TryAcquire()) {
      service_->metrics()->CountUnarySolve(true);
      Outcome out = service_->Answer(call->info, call->request, nullptr, &slot);
      slot.Release();
      End(call.get(), std::move(out), call->response);
      return reactor;
    }
  }
  const bool queued = pool_.Submit([this, call] {
    End(call.get(), service_->Answer(call->info, call->request, nullptr), call->response);
  });
  if (queued) {
    service_->metrics()->CountUnarySolve(false);
  } else {
    RefuseAtPoolCapacity(&refused);
    End(call.get(), std::move(refused), nullptr);
  }
  return reactor;
}

grpc::Status GraspService::StreamIterations(grpc::ServerContext* context,
                                            const grpc::ByteBuffer* bytes,
                                            grpc::ServerWriter<grasp::v1::SolveEvent>* writer) {
  const Clock::time_point start = Clock::now();
  InflightScope inflight(service_->metrics());
  CallInfo call = FromContext("StreamIterations", context);
  grasp::v1::SolveRequest request;
  if (!ParseBytes(*bytes, &request))
    return Finish(call, start, Undecodable(context, *bytes, request));
  // Write blocks while the client's flow-control window is full; a reader
  // that takes nothing for --stall-timeout gets its call cancelled.
  StallWatchdog::Watch watch(&watchdog_, [context] { context->TryCancel(); });
  call.stalled = [&watch] { return watch.stalled(); };
  const EventSink sink = [writer, &watch](const grasp::v1::SolveEvent& e) {
    return watch.Timed([&] { return writer->Write(e); });
  };
  Outcome out = service_->Serve(call, request, &sink);
  if (out.refusal == Refusal::kNone &&
      grasp::convert::RowOf(out.response.status()).grpc_code == grpc::OK) {
    grasp::v1::SolveEvent last;
    *last.mutable_result() = out.response;
    if (sink(last)) {
      service_->metrics()->CountStreamEvent();
    } else {
      out.refusal = call.stalled() ? Refusal::kStalled : Refusal::kCancelled;
      out.message =
          call.stalled() ? service_->StalledMessage() : "client stopped reading the stream";
      out.label = call.stalled() ? "stalled" : "cancelled";
    }
  }
  return Finish(call, start, out);
}

void GraspService::BatchLane(const std::shared_ptr<BatchCall>& call) {
  const int n = call->batch.requests_size();
  for (;;) {
    const int i = call->next++;
    if (i >= n || call->stopped) {
      if (--call->lanes == 0) EndBatch(call.get());
      return;
    }
    // A slot is held per item, so batches share the workers with every
    // other call.
    Outcome& item = call->outcomes[i];
    item = service_->Answer(call->info, call->batch.requests(i), nullptr);
    if (EndsTheCall(item.refusal)) {
      std::lock_guard<std::mutex> lock(call->stop_mutex);
      if (!call->stopped.exchange(true)) call->stop = item;
    }
    // The next item behind the calls queued meanwhile; with the queue full,
    // here at once.
    if (pool_.Submit([this, call] { BatchLane(call); })) return;
  }
}

void GraspService::EndBatch(BatchCall* call) {
  if (call->stopped) {
    Outcome out = std::move(call->stop);
    out.method = "batch";
    out.message += " (batch ended before every item was answered)";
    End(call, std::move(out), nullptr);
    return;
  }
  Metrics* metrics = service_->metrics();
  metrics->ObserveBatch(call->info.rpc, call->batch.requests_size());
  for (Outcome& o : call->outcomes) {
    metrics->CountItem(call->info.rpc, grasp::v1::SolveStatus_Name(o.response.status()));
    *call->response->add_responses() = std::move(o.response);
  }
  Outcome out;
  out.method = "batch";
  out.label = "ok";
  out.response.set_status(grasp::v1::OPTIMAL);  // the call's own end: OK
  End(call, std::move(out), nullptr);
}

grpc::ServerUnaryReactor* GraspService::SolveBatch(grpc::CallbackServerContext* context,
                                                   const grpc::ByteBuffer* bytes,
                                                   grasp::v1::SolveBatchResponse* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  auto call = std::make_shared<BatchCall>(service_->metrics(), reactor, response);
  call->info = FromContext("SolveBatch", context);
  call->context = context;
  if (!ParseBytes(*bytes, &call->batch)) {
    End(call.get(), Undecodable(context, *bytes, call->batch), nullptr);
    return reactor;
  }
  Outcome out;
  out.method = "batch";
  call->ticket.emplace(service_->Admit(call->info, Admission::Pool::kBatch, &out));
  if (!*call->ticket) {
    End(call.get(), std::move(out), nullptr);
    return reactor;
  }
  const int n = call->batch.requests_size();
  const int limit = service_->config().max_batch_items;
  if (n > limit) {
    out.refusal = Refusal::kTooLarge;
    out.label = "error";
    out.message = "batch has " + std::to_string(n) + " requests; this server accepts at most " +
                  std::to_string(limit) + " (--max-batch-items)";
    End(call.get(), std::move(out), nullptr);
    return reactor;
  }
  call->outcomes.resize(n);
  // Counted before any lane runs, so that none ends the call early.
  const int lanes = std::max(1, std::min(service_->workers(), n));
  call->lanes = lanes;
  int queued = 0;
  for (; queued < lanes; ++queued) {
    if (!pool_.Submit([this, call] { BatchLane(call); })) break;
  }
  if (queued == 0) {
    // Nothing runs the batch: refused as a full pool (admission should
    // have refused it first).
    RefuseAtPoolCapacity(&out);
    End(call.get(), std::move(out), nullptr);
    return reactor;
  }
  // Lanes that found no room: none of them will end the call.
  if (queued < lanes && call->lanes.fetch_sub(lanes - queued) == lanes - queued) {
    EndBatch(call.get());
  }
  return reactor;
}

grpc::Status GraspService::SolveStream(
    grpc::ServerContext* context,
    grpc::ServerReaderWriter<grasp::v1::SolveResponse, grpc::ByteBuffer>* stream) {
  const Clock::time_point start = Clock::now();
  InflightScope inflight(service_->metrics());
  CallInfo call = FromContext("SolveStream", context);
  Outcome out;
  out.method = "stream";
  const Admission::Ticket ticket = service_->Admit(call, Admission::Pool::kStream, &out);
  if (!ticket) return Finish(call, start, out);
  StallWatchdog::Watch watch(&watchdog_, [context] { context->TryCancel(); });
  call.stalled = [&watch] { return watch.stalled(); };
  // The wait for each next request is watched too: past
  // --stream-idle-timeout the stream is ended.
  StallWatchdog::Watch idle(&idle_watchdog_, [context] { context->TryCancel(); });
  const auto next_request = [&](grpc::ByteBuffer* bytes) {
    ++idle_streams_;
    const bool read = idle.Timed([&] { return stream->Read(bytes); });
    --idle_streams_;
    return read;
  };
  Metrics* metrics = service_->metrics();
  // Every end past admission: the requests answered go to the per-stream
  // histogram.
  const auto end = [&](Outcome o, int answered) {
    o.method = "stream";
    metrics->ObserveBatch(call.rpc, answered);
    return Finish(call, start, o);
  };
  const auto drained = [&](const std::string& what, int answered) {
    return end(
        service_->Refuse(Refusal::kDraining, "graspd is draining; " + what + " (" +
                                                 std::to_string(answered) + " requests answered)"),
        answered);
  };
  int index = 0;
  // Flow control: one request read, answered and written at a time, so a
  // client that stops reading stops its own stream only.
  for (grpc::ByteBuffer bytes; next_request(&bytes); ++index) {
    if (service_->draining()) {
      // A request read once the drain began starts no solve, so that an
      // idle stream never holds the drain (nor has a solve cut off by the
      // shutdown): the client sends it again elsewhere.
      return drained("this request was not answered: reopen the stream elsewhere and send it again",
                     index);
    }
    grasp::v1::SolveRequest request;
    Outcome item;
    if (ParseBytes(bytes, &request)) {
      item = service_->Answer(call, request, nullptr);
    } else {
      item.response.set_status(grasp::v1::INVALID_INPUT);
      item.response.set_message("message " + std::to_string(index) + ": " + Unparsable(request));
    }
    if (EndsTheCall(item.refusal)) return end(std::move(item), index);
    metrics->CountItem(call.rpc, grasp::v1::SolveStatus_Name(item.response.status()));
    // A drain that began before this answer is written ends the stream after
    // it; one that begins later finds the stream idle, and its next request
    // is refused above. (Checked after the write, a drain that a client
    // started on reading the answer would end the stream with no word of it.)
    const bool drain_seen = service_->draining();
    const bool written = watch.Timed([&] { return stream->Write(item.response); });
    if (!written) break;
    if (drain_seen) return drained("reopen the stream elsewhere", index + 1);
  }
  if (call.stalled()) {
    out.refusal = Refusal::kStalled;
    out.message = service_->StalledMessage();
    out.label = "stalled";
  } else if (idle.stalled()) {
    out.refusal = Refusal::kStalled;
    out.message = fmt::format("no request for {:g} s (--stream-idle-timeout); stream ended",
                              service_->config().stream_idle_seconds);
    out.label = "idle";
  } else if (context->IsCancelled() && closing_) {
    // Idle through the drain: the server's shutdown ended it, and the
    // client got UNAVAILABLE.
    return drained("the stream was idle and is ended", index);
  } else if (context->IsCancelled()) {
    out.refusal = Refusal::kCancelled;
    out.message = "cancelled by the client";
    out.label = "cancelled";
  } else {
    out.label = "ok";
    out.response.set_status(grasp::v1::OPTIMAL);
  }
  return end(std::move(out), index);
}

}  // namespace graspd
