// graspd's Prometheus metrics (prometheus-cpp), named by Prometheus
// conventions: base units, _seconds and _total suffixes, low-cardinality
// labels only (never the grasp id).
#pragma once

#include <prometheus/counter.h>
#include <prometheus/family.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

#include <functional>
#include <initializer_list>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

namespace graspd {

class Metrics {
 public:
  Metrics();

  // Per request: each finds its series in a cache of the label sets seen
  // (no label map built, no metric constructed: prometheus-cpp's
  // Family::Add constructs a metric, histogram buckets and all, on every
  // call, even for a label set it already holds).
  void ObserveSolve(std::string_view rpc, std::string_view method, std::string_view outcome,
                    double seconds);
  void ObserveIterations(std::string_view phase, int iterations);
  void ObserveMinMargin(double margin);
  void CountRequest(std::string_view rpc, std::string_view code);
  void CountWarmStart(std::string_view result);  // hit, miss, rejected
  void CountStreamEvent();
  // An admitted Solve call's solve: on gRPC's callback thread, or handed to
  // graspd's solver pool.
  void CountUnarySolve(bool on_callback_thread);
  // Requests per SolveBatch call (or per SolveStream), and their answers'
  // statuses.
  void ObserveBatch(std::string_view rpc, int items);
  void CountItem(std::string_view rpc, std::string_view status);
  // A WatchTraces event that found its watcher's queue full.
  void CountTraceEventDropped();
  void SetTraceWatchers(int watchers);
  void SetCacheSize(size_t entries, size_t bytes);
  // Calls holding a place in an admission pool ("unary", "stream" or
  // "batch"), and that pool's limit.
  void SetAdmission(std::string_view pool, int admitted, int limit);
  // Runs before every scrape (e.g. to purge expired cache entries, so that
  // the cache gauges are true even without traffic).
  void OnScrape(std::function<void()> hook);
  // The text exposition of every metric.
  std::string Scrape();
  prometheus::Gauge& inflight() { return *inflight_; }

  std::shared_ptr<prometheus::Registry> registry() { return registry_; }

 private:
  // The series of one family by label values, found without allocating
  // once a label set has been seen.
  template <typename T>
  class Series {
   public:
    Series(prometheus::Family<T>& family, std::initializer_list<const char*> names)
        : family_(family), names_(names.begin(), names.end()) {}
    // values: one per name, in order; args: the metric's (buckets) when new.
    template <typename... Args>
    T& Get(std::initializer_list<std::string_view> values, const Args&... args);

   private:
    prometheus::Family<T>& family_;
    std::vector<std::string> names_;
    std::mutex mutex_;
    std::unordered_map<std::string, T*> by_key_;
  };

  std::shared_ptr<prometheus::Registry> registry_;
  prometheus::Family<prometheus::Histogram>& solve_seconds_;
  prometheus::Family<prometheus::Histogram>& iterations_;
  prometheus::Family<prometheus::Histogram>& min_margin_;
  prometheus::Family<prometheus::Counter>& requests_;
  prometheus::Family<prometheus::Counter>& warm_starts_;
  prometheus::Family<prometheus::Histogram>& batch_items_;
  prometheus::Family<prometheus::Counter>& items_;
  prometheus::Counter* stream_events_;
  prometheus::Counter* solves_on_callback_thread_;
  prometheus::Counter* solves_on_pool_;
  prometheus::Counter* trace_events_dropped_;
  prometheus::Gauge* trace_watchers_;
  prometheus::Gauge* cache_entries_;
  prometheus::Gauge* cache_bytes_;
  std::function<void()> on_scrape_;
  std::mutex scrape_mutex_;
  prometheus::Gauge* inflight_;
  prometheus::Family<prometheus::Gauge>& admitted_;
  prometheus::Family<prometheus::Gauge>& admission_limit_;
  Series<prometheus::Gauge> admitted_series_{admitted_, {"pool"}};
  Series<prometheus::Gauge> admission_limit_series_{admission_limit_, {"pool"}};
  Series<prometheus::Histogram> solve_series_{solve_seconds_, {"rpc", "method", "outcome"}};
  Series<prometheus::Histogram> iteration_series_{iterations_, {"phase"}};
  Series<prometheus::Histogram> margin_series_{min_margin_, {}};
  Series<prometheus::Counter> request_series_{requests_, {"rpc", "code"}};
  Series<prometheus::Counter> warm_start_series_{warm_starts_, {"result"}};
  Series<prometheus::Histogram> batch_series_{batch_items_, {"rpc"}};
  Series<prometheus::Counter> item_series_{items_, {"rpc", "status"}};
};

}  // namespace graspd
