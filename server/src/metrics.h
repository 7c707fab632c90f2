// graspd's Prometheus metrics (prometheus-cpp), named by Prometheus
// conventions: base units, _seconds and _total suffixes, low-cardinality
// labels only (never the grasp id).
#pragma once

#include <functional>
#include <memory>
#include <string>

#include <prometheus/counter.h>
#include <prometheus/family.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

namespace graspd {

class Metrics {
 public:
  Metrics();

  void ObserveSolve(const std::string& rpc, const std::string& method,
                    const std::string& outcome, double seconds);
  void ObserveIterations(const std::string& phase, int iterations);
  void ObserveMinMargin(double margin);
  void CountRequest(const std::string& rpc, const std::string& code);
  void CountWarmStart(const std::string& result);  // hit, miss, rejected
  void CountStreamEvent();
  // Requests per SolveBatch call (or per SolveStream), and their answers'
  // statuses.
  void ObserveBatch(const std::string& rpc, int items);
  void CountItem(const std::string& rpc, const std::string& status);
  // A WatchTraces event that found its watcher's queue full.
  void CountTraceEventDropped();
  void SetTraceWatchers(int watchers);
  void SetCacheSize(size_t entries, size_t bytes);
  // Runs before every scrape (e.g. to purge expired cache entries, so that
  // the cache gauges are true even without traffic).
  void OnScrape(std::function<void()> hook);
  // The text exposition of every metric.
  std::string Scrape();
  prometheus::Gauge& inflight() { return *inflight_; }

  std::shared_ptr<prometheus::Registry> registry() { return registry_; }

 private:
  std::shared_ptr<prometheus::Registry> registry_;
  prometheus::Family<prometheus::Histogram>& solve_seconds_;
  prometheus::Family<prometheus::Histogram>& iterations_;
  prometheus::Family<prometheus::Histogram>& min_margin_;
  prometheus::Family<prometheus::Counter>& requests_;
  prometheus::Family<prometheus::Counter>& warm_starts_;
  prometheus::Family<prometheus::Histogram>& batch_items_;
  prometheus::Family<prometheus::Counter>& items_;
  prometheus::Counter* stream_events_;
  prometheus::Counter* trace_events_dropped_;
  prometheus::Gauge* trace_watchers_;
  prometheus::Gauge* cache_entries_;
  prometheus::Gauge* cache_bytes_;
  std::function<void()> on_scrape_;
  prometheus::Gauge* inflight_;
};

}  // namespace graspd
