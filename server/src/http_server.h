// graspd's HTTP port: Prometheus /metrics and, when enabled (--live-view),
// a read-only live view where a person pastes a request and watches the
// iterations arrive (server-sent events fed by the StreamIterations path),
// and watches the traffic of other callers (/live/watch, WatchTraces' feed).
#pragma once

#include <memory>
#include <string>

#include "config.h"
#include "metrics.h"
#include "solve_service.h"

class CivetServer;

namespace graspd {

class HttpServer {
 public:
  HttpServer(const Config& config, Metrics* metrics, SolveService* service);
  ~HttpServer();

  // Listens on address (host:port; port 0 picks one); returns the bound
  // port, or 0 with *error set.
  int Start(const std::string& address, std::string* error);

 private:
  class MetricsHandler;
  class LivePageHandler;
  class LiveSolveHandler;
  class LiveWatchHandler;

  const Config config_;
  Metrics* metrics_;
  SolveService* service_;
  std::unique_ptr<MetricsHandler> metrics_handler_;
  std::unique_ptr<LivePageHandler> page_handler_;
  std::unique_ptr<LiveSolveHandler> solve_handler_;
  std::unique_ptr<LiveWatchHandler> watch_handler_;
  std::unique_ptr<CivetServer> server_;
  std::string listen_host_;  // where this host reaches the listener
  int port_ = 0;
};

}  // namespace graspd
