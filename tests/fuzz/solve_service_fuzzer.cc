// libFuzzer target: the service path every transport shares — bytes ->
// grasp.v1.SolveRequest (binary protobuf, or proto3 JSON) -> the
// transport-free SolveService (admission, item limits, conversion, warm
// start through its WarmStartCache, the solve, the metrics, the trace hub)
// -> the call's end and its Record, as gRPC's handlers and the live view do.
// Each input is served twice (the second may be warm-started from the
// first), as a unary call or, by the input's last byte, as a stream with a
// sink, or read-only as the live view. Nothing may crash, leak or hit
// undefined behaviour; every outcome is an answer or a documented refusal,
// and the cache stays within its bounds.
#include <google/protobuf/stubs/logging.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "convert/conversion.h"
#include "fuzz_input.h"
#include "solve_service.h"
#include "warm_start_cache.h"

namespace {

// Small bounds, so that eviction and the item limits are reached.
constexpr int kCacheEntries = 16;
constexpr size_t kCacheBytes = 16 << 10;

graspd::Config FuzzConfig() {
  graspd::Config c;
  c.workers = 1;
  c.max_contacts = 64;  // the core target's bound: each input runs fast
  c.cache_capacity = kCacheEntries;
  c.cache_max_bytes = kCacheBytes;
  return c;
}

struct Service {
  Service()
      : config(FuzzConfig()),
        cache(config.cache_capacity, static_cast<size_t>(config.cache_max_bytes),
              config.cache_ttl_seconds),
        service(config, &metrics, &cache, "") {
    spdlog::set_level(spdlog::level::off);  // Record logs failed calls
    cache.SetObserver(
        [this](size_t entries, size_t bytes) { metrics.SetCacheSize(entries, bytes); });
  }
  graspd::Config config;
  graspd::Metrics metrics;
  graspd::WarmStartCache cache;
  graspd::SolveService service;
};

Service& TheService() {
  static Service* s = new Service();  // lives for the process
  return *s;
}

bool Succeeded(grasp::v1::SolveStatus s) {
  return s == grasp::v1::OPTIMAL || s == grasp::v1::ITERATION_LIMIT;
}

void Check(bool ok) {
  if (!ok) std::abort();
}

void ServeOnce(Service& s, const grasp::v1::SolveRequest& request, uint8_t mode) {
  const auto start = std::chrono::steady_clock::now();
  graspd::CallInfo call;
  call.read_only = (mode & 4) != 0;
  // A deadline bounds what one input may cost, as a client's would.
  call.deadline_passed = [start] {
    return std::chrono::steady_clock::now() - start > std::chrono::seconds(5);
  };
  int events = 0;
  const graspd::EventSink sink = [&events](const grasp::v1::SolveEvent& e) {
    Check(e.has_iteration() || e.has_result());
    return ++events < 5000;
  };
  const bool stream = (mode & 1) != 0;
  call.rpc = stream ? "StreamIterations" : "Solve";
  const graspd::Outcome outcome = s.service.Serve(call, request, stream ? &sink : nullptr);
  const graspd::CallEnd end = graspd::SolveService::EndOf(outcome);
  s.service.Record(call, start, outcome, end);

  // Single-threaded, no token, never draining: the only refusals are the
  // deadline and a stream's reader stopping (the sink's bound).
  Check(outcome.refusal == graspd::Refusal::kNone ||
        outcome.refusal == graspd::Refusal::kDeadline ||
        (stream && outcome.refusal == graspd::Refusal::kCancelled));
  Check(!outcome.label.empty());
  if (outcome.refusal != graspd::Refusal::kNone) {
    Check(end.code != grpc::OK);
    return;
  }
  const grasp::v1::SolveResponse& r = outcome.response;
  Check(grasp::v1::SolveStatus_IsValid(r.status()));
  Check(r.status() != grasp::v1::SOLVE_STATUS_UNSPECIFIED);
  if (!Succeeded(r.status())) Check(!r.message().empty());  // every refusal says why
  if (end.code != grpc::OK) Check(!end.message.empty());
  if (Succeeded(r.status())) {
    Check(r.forces_size() == request.grasp().contacts_size());
  }
  // The cache's bounds hold after every call.
  Check(s.cache.size() <= static_cast<size_t>(kCacheEntries));
  Check(s.cache.bytes() <= kCacheBytes);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  grasp::v1::SolveRequest request;
  if (!ParseFuzzInput(data, size, &request)) return 0;
  // As in the core target: iteration counts bounded so that each input
  // runs fast (the service's own bounds are the contacts and the deadline).
  if (request.options().max_iterations() > 2000) {
    request.mutable_options()->set_max_iterations(2000);
  }
  const uint8_t mode = size > 0 ? data[size - 1] : 0;
  Service& s = TheService();
  ServeOnce(s, request, mode);
  ServeOnce(s, request,
            mode >> 3);  // again: a warm start when the first was cached
  return 0;
}
