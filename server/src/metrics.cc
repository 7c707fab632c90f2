#include "metrics.h"

#include <prometheus/text_serializer.h>

#include <cmath>

namespace graspd {
namespace {

using Buckets = prometheus::Histogram::BucketBoundaries;

// Built once: Family::Add takes them on every observation (they only matter
// the first time a label set is seen), and observations are per request.

// 10 us to ~164 ms, doubling: resolves both microsecond solves and slow ones.
const Buckets& LatencyBuckets() {
  static const Buckets b = [] {
    Buckets v;
    for (double x = 10e-6; x < 0.2; x *= 2.0) v.push_back(x);
    return v;
  }();
  return b;
}

const Buckets& IterationBuckets() {
  static const Buckets b = {0, 1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 5000};
  return b;
}

const Buckets& MarginBuckets() {
  static const Buckets b = {0, 0.001, 0.01, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.75, 1.0};
  return b;
}

// 1 to 1024 requests, doubling (the default --max-batch-items is 1000).
const Buckets& BatchBuckets() {
  static const Buckets b = {1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024};
  return b;
}

}  // namespace

template <typename T>
template <typename... Args>
T& Metrics::Series<T>::Get(std::initializer_list<std::string_view> values, const Args&... args) {
  // The key: the values joined by a byte no label value here holds; the
  // buffer keeps its capacity, so a seen label set costs no allocation.
  thread_local std::string key;
  key.clear();
  for (const std::string_view v : values) {
    key.append(v);
    key.push_back('\x1f');
  }
  std::lock_guard<std::mutex> lock(mutex_);
  if (const auto it = by_key_.find(key); it != by_key_.end()) return *it->second;
  prometheus::Labels labels;
  auto name = names_.begin();
  for (const std::string_view v : values) labels.emplace(*name++, std::string(v));
  T& metric = family_.Add(labels, args...);
  by_key_.emplace(key, &metric);
  return metric;
}

Metrics::Metrics()
    : registry_(std::make_shared<prometheus::Registry>()),
      solve_seconds_(prometheus::BuildHistogram()
                         .Name("graspd_solve_duration_seconds")
                         .Help("Time to serve one solve, by RPC, method and outcome")
                         .Register(*registry_)),
      iterations_(prometheus::BuildHistogram()
                      .Name("graspd_solve_iterations")
                      .Help("Iterations per solve, by phase (initial, optimize)")
                      .Register(*registry_)),
      min_margin_(prometheus::BuildHistogram()
                      .Name("graspd_answer_min_margin")
                      .Help("Smallest safety margin rho of each answer with forces (OPTIMAL, "
                            "ITERATION_LIMIT, and CONE_VIOLATED: the unsafe ones below 0)")
                      .Register(*registry_)),
      requests_(prometheus::BuildCounter()
                    .Name("graspd_requests_total")
                    .Help("Requests by RPC and gRPC status code")
                    .Register(*registry_)),
      warm_starts_(prometheus::BuildCounter()
                       .Name("graspd_warm_starts_total")
                       .Help("Warm-start cache lookups of requests the solver took, by result "
                             "(hit, miss, rejected)")
                       .Register(*registry_)),
      batch_items_(prometheus::BuildHistogram()
                       .Name("graspd_batch_items")
                       .Help("Requests per SolveBatch call or SolveStream stream, by RPC")
                       .Register(*registry_)),
      items_(prometheus::BuildCounter()
                 .Name("graspd_batch_items_total")
                 .Help("SolveBatch and SolveStream answers by RPC and grasp.v1 status")
                 .Register(*registry_)),
      admitted_(prometheus::BuildGauge()
                    .Name("graspd_admitted_calls")
                    .Help("Calls holding a place in an admission pool (unary: Solve; stream: "
                          "StreamIterations, SolveStream and POST /live/solve; batch: "
                          "SolveBatch)")
                    .Register(*registry_)),
      admission_limit_(prometheus::BuildGauge()
                           .Name("graspd_admission_limit")
                           .Help("Each admission pool's size (--max-inflight, --max-streams, "
                                 "--max-batches): past it a call is refused at once")
                           .Register(*registry_)) {
  stream_events_ = &prometheus::BuildCounter()
                        .Name("graspd_stream_events_total")
                        .Help("SolveEvent messages sent by StreamIterations")
                        .Register(*registry_)
                        .Add({});
  auto& unary_solves = prometheus::BuildCounter()
                           .Name("graspd_unary_solves_total")
                           .Help(
                               "Admitted Solve calls by the thread that solved them: callback "
                               "(gRPC's, short solves) or pool (graspd's --workers threads)")
                           .Register(*registry_);
  solves_on_callback_thread_ = &unary_solves.Add({{"thread", "callback"}});
  solves_on_pool_ = &unary_solves.Add({{"thread", "pool"}});
  trace_events_dropped_ = &prometheus::BuildCounter()
                               .Name("graspd_trace_events_dropped_total")
                               .Help(
                                   "WatchTraces events dropped because the watcher lagged "
                                   "(its queue was full)")
                               .Register(*registry_)
                               .Add({});
  trace_watchers_ = &prometheus::BuildGauge()
                         .Name("graspd_trace_watchers")
                         .Help("WatchTraces calls and /live/watch pages open")
                         .Register(*registry_)
                         .Add({});
  cache_entries_ = &prometheus::BuildGauge()
                        .Name("graspd_cache_entries")
                        .Help("Entries in the warm-start cache")
                        .Register(*registry_)
                        .Add({});
  cache_bytes_ = &prometheus::BuildGauge()
                      .Name("graspd_cache_bytes")
                      .Help("Bytes charged to the warm-start cache's entries")
                      .Register(*registry_)
                      .Add({});
  inflight_ = &prometheus::BuildGauge()
                   .Name("graspd_inflight_requests")
                   .Help("Requests being served, from their arrival (admitted or not)")
                   .Register(*registry_)
                   .Add({});
  for (const char* r : {"hit", "miss", "rejected"}) warm_start_series_.Get({r});
}

void Metrics::ObserveSolve(std::string_view rpc, std::string_view method, std::string_view outcome,
                           double seconds) {
  solve_series_.Get({rpc, method, outcome}, LatencyBuckets()).Observe(seconds);
}

void Metrics::ObserveIterations(std::string_view phase, int iterations) {
  iteration_series_.Get({phase}, IterationBuckets()).Observe(iterations);
}

void Metrics::ObserveMinMargin(double margin) {
  if (std::isfinite(margin)) margin_series_.Get({}, MarginBuckets()).Observe(margin);
}

void Metrics::CountRequest(std::string_view rpc, std::string_view code) {
  request_series_.Get({rpc, code}).Increment();
}

void Metrics::CountWarmStart(std::string_view result) {
  warm_start_series_.Get({result}).Increment();
}

void Metrics::CountStreamEvent() { stream_events_->Increment(); }

void Metrics::CountUnarySolve(bool on_callback_thread) {
  (on_callback_thread ? solves_on_callback_thread_ : solves_on_pool_)->Increment();
}

void Metrics::ObserveBatch(std::string_view rpc, int items) {
  batch_series_.Get({rpc}, BatchBuckets()).Observe(items);
}

void Metrics::CountItem(std::string_view rpc, std::string_view status) {
  item_series_.Get({rpc, status}).Increment();
}
void Metrics::CountTraceEventDropped() { trace_events_dropped_->Increment(); }

void Metrics::SetTraceWatchers(int watchers) { trace_watchers_->Set(watchers); }

void Metrics::SetCacheSize(size_t entries, size_t bytes) {
  cache_entries_->Set(static_cast<double>(entries));
  cache_bytes_->Set(static_cast<double>(bytes));
}

void Metrics::SetAdmission(std::string_view pool, int admitted, int limit) {
  admitted_series_.Get({pool}).Set(admitted);
  admission_limit_series_.Get({pool}).Set(limit);
}

void Metrics::OnScrape(std::function<void()> hook) { on_scrape_ = std::move(hook); }

std::string Metrics::Scrape() {
  // One scrape at a time, so that one never serves the values another's
  // hook set before its own (the admission gauges are set by the hook).
  const std::lock_guard<std::mutex> lock(scrape_mutex_);
  if (on_scrape_) on_scrape_();
  return prometheus::TextSerializer().Serialize(registry_->Collect());
}

}  // namespace graspd
