// graspd's configuration: command-line flags with environment fallbacks.
#pragma once

#include <cstddef>
#include <string>

namespace graspd {

// Grasp ids longer than this are refused (they key the cache and the logs).
inline constexpr size_t kMaxGraspIdBytes = 256;

struct Config {
  std::string listen = "127.0.0.1:50051";        // GRASPD_LISTEN
  std::string metrics_listen = "127.0.0.1:9464";  // GRASPD_METRICS_LISTEN; "off" disables
  int workers = 0;            // GRASPD_WORKERS; 0: one per core
  int max_inflight = 0;       // GRASPD_MAX_INFLIGHT; 0: 4 per worker
  int max_streams = 0;        // GRASPD_MAX_STREAMS; 0: 4 per worker
  int max_watchers = 8;       // GRASPD_MAX_WATCHERS: WatchTraces and /live/watch at once
  int cache_capacity = 10000; // GRASPD_CACHE_CAPACITY
  double cache_ttl_seconds = 600;  // GRASPD_CACHE_TTL
  long cache_max_bytes = 64L << 20;  // GRASPD_CACHE_MAX_BYTES
  int max_contacts = 1024;    // GRASPD_MAX_CONTACTS
  int max_message_bytes = 4 << 20;  // GRASPD_MAX_MESSAGE_BYTES
  int max_batch_items = 1000;  // GRASPD_MAX_BATCH_ITEMS
  double drain_timeout_seconds = 10;  // GRASPD_DRAIN_TIMEOUT
  double stall_timeout_seconds = 10;  // GRASPD_STALL_TIMEOUT
  int http_threads = 128;     // GRASPD_HTTP_THREADS
  std::string live_view_origins;  // GRASPD_LIVE_VIEW_ORIGINS: comma-separated
  std::string tls_cert;       // GRASPD_TLS_CERT
  std::string tls_key;        // GRASPD_TLS_KEY
  std::string auth_token_file;  // GRASPD_AUTH_TOKEN_FILE
  std::string log_level = "info";  // GRASPD_LOG_LEVEL
  bool log_json = false;      // GRASPD_LOG_JSON
  std::string ready_file;     // GRASPD_READY_FILE: JSON with the bound ports
  bool live_view = false;     // GRASPD_LIVE_VIEW: serve /live on the metrics port

  // Resolved values.
  int ResolvedWorkers() const;
  int ResolvedMaxInflight() const;
  int ResolvedMaxStreams() const;
  // gRPC's handler threads kept polling: every admitted call, plus room for
  // graspd's own refusals and for health and reflection.
  int ResolvedGrpcPollers() const;
  // The most threads gRPC may run: above the pollers, so that a burst of
  // calls to refuse gets threads to be refused on, by graspd, instead of
  // gRPC's own "Server Threadpool Exhausted".
  int ResolvedGrpcThreadCap() const;
};

// Parses argv (and the environment for flags not given). On --help prints
// the usage and sets *exit_now. On error returns false with a message.
bool ParseConfig(int argc, char** argv, Config* config, bool* exit_now,
                 std::string* error);

std::string Usage();

}  // namespace graspd
