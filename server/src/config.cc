#include "config.h"

#include <cstdlib>
#include <algorithm>
#include <functional>
#include <iostream>
#include <map>
#include <thread>

namespace graspd {
namespace {

struct Flag {
  const char* env;
  const char* help;
  std::function<bool(const std::string&, Config*)> set;
};

bool ToLong(const std::string& s, long lo, long hi, long* out) {
  try {
    size_t pos = 0;
    const long v = std::stol(s, &pos);
    if (pos != s.size() || v < lo || v > hi) return false;
    *out = v;
    return true;
  } catch (...) {
    return false;
  }
}

bool ToInt(const std::string& s, int lo, int hi, int* out) {
  long v = 0;
  if (!ToLong(s, lo, hi, &v)) return false;
  *out = static_cast<int>(v);
  return true;
}

bool ToDouble(const std::string& s, double lo, double hi, double* out) {
  try {
    size_t pos = 0;
    const double v = std::stod(s, &pos);
    if (pos != s.size() || !(v >= lo && v <= hi)) return false;
    *out = v;
    return true;
  } catch (...) {
    return false;
  }
}

bool ToBool(const std::string& s, bool* out) {
  if (s == "1" || s == "true" || s == "yes" || s.empty()) return *out = true, true;
  if (s == "0" || s == "false" || s == "no") return *out = false, true;
  return false;
}

const std::map<std::string, Flag>& Flags() {
  static const std::map<std::string, Flag> flags = {
      {"listen", {"GRASPD_LISTEN", "gRPC address (host:port; port 0 picks one)",
                  [](const std::string& v, Config* c) { c->listen = v; return !v.empty(); }}},
      {"metrics-listen",
       {"GRASPD_METRICS_LISTEN", "Prometheus /metrics address, or 'off'",
        [](const std::string& v, Config* c) { c->metrics_listen = v; return !v.empty(); }}},
      {"workers", {"GRASPD_WORKERS", "solver threads (0: one per core)",
                   [](const std::string& v, Config* c) { return ToInt(v, 0, 256, &c->workers); }}},
      {"max-inflight",
       {"GRASPD_MAX_INFLIGHT", "requests admitted at once; more get RESOURCE_EXHAUSTED (0: 4 per worker)",
        [](const std::string& v, Config* c) { return ToInt(v, 0, 100000, &c->max_inflight); }}},
      {"max-streams",
       {"GRASPD_MAX_STREAMS",
        "streams (StreamIterations and live view) at once, apart from --max-inflight; more get "
        "RESOURCE_EXHAUSTED (0: 4 per worker)",
        [](const std::string& v, Config* c) { return ToInt(v, 0, 100000, &c->max_streams); }}},
      {"max-watchers",
       {"GRASPD_MAX_WATCHERS",
        "WatchTraces calls and /live/watch pages at once; more get RESOURCE_EXHAUSTED",
        [](const std::string& v, Config* c) { return ToInt(v, 0, 1024, &c->max_watchers); }}},
      {"cache-max-bytes",
       {"GRASPD_CACHE_MAX_BYTES", "bytes the warm-start cache may hold (least recently used evicted)",
        [](const std::string& v, Config* c) {
          return ToLong(v, 0, 1L << 40, &c->cache_max_bytes);
        }}},
      {"stall-timeout",
       {"GRASPD_STALL_TIMEOUT",
        "seconds a client may leave a stream unread, or an HTTP request unsent, before graspd "
        "ends it",
        [](const std::string& v, Config* c) {
          return ToDouble(v, 0.1, 3600.0, &c->stall_timeout_seconds);
        }}},
      {"http-threads",
       {"GRASPD_HTTP_THREADS", "HTTP connections served at once on the metrics port",
        [](const std::string& v, Config* c) { return ToInt(v, 4, 4096, &c->http_threads); }}},
      {"live-view-origins",
       {"GRASPD_LIVE_VIEW_ORIGINS",
        "other origins (comma-separated, e.g. https://ops.example) whose pages may use the live "
        "view; by default only its own",
        [](const std::string& v, Config* c) { c->live_view_origins = v; return true; }}},
      {"cache-capacity",
       {"GRASPD_CACHE_CAPACITY", "warm-start entries kept (least recently used evicted; 0: no cache)",
        [](const std::string& v, Config* c) { return ToInt(v, 0, 100000000, &c->cache_capacity); }}},
      {"cache-ttl", {"GRASPD_CACHE_TTL", "seconds a warm start stays valid",
                     [](const std::string& v, Config* c) {
                       return ToDouble(v, 0.0, 1e9, &c->cache_ttl_seconds);
                     }}},
      {"max-contacts", {"GRASPD_MAX_CONTACTS", "largest grasp accepted",
                        [](const std::string& v, Config* c) {
                          return ToInt(v, 1, 1000000, &c->max_contacts);
                        }}},
      {"max-message-bytes",
       {"GRASPD_MAX_MESSAGE_BYTES", "largest request accepted",
        [](const std::string& v, Config* c) {
          return ToInt(v, 1024, 1 << 30, &c->max_message_bytes);
        }}},
      {"max-batch-items",
       {"GRASPD_MAX_BATCH_ITEMS",
        "requests one SolveBatch may carry; more get RESOURCE_EXHAUSTED",
        [](const std::string& v, Config* c) {
          return ToInt(v, 1, 1000000, &c->max_batch_items);
        }}},
      {"drain-timeout",
       {"GRASPD_DRAIN_TIMEOUT", "seconds in-flight calls get to finish on SIGTERM",
        [](const std::string& v, Config* c) {
          return ToDouble(v, 0.0, 3600.0, &c->drain_timeout_seconds);
        }}},
      {"tls-cert", {"GRASPD_TLS_CERT", "PEM certificate chain (with --tls-key: TLS)",
                    [](const std::string& v, Config* c) { c->tls_cert = v; return true; }}},
      {"tls-key", {"GRASPD_TLS_KEY", "PEM private key",
                   [](const std::string& v, Config* c) { c->tls_key = v; return true; }}},
      {"auth-token-file",
       {"GRASPD_AUTH_TOKEN_FILE",
        "file holding a bearer token; calls without 'authorization: Bearer <token>' get UNAUTHENTICATED",
        [](const std::string& v, Config* c) { c->auth_token_file = v; return true; }}},
      {"log-level", {"GRASPD_LOG_LEVEL", "trace, debug, info, warn, error or off",
                     [](const std::string& v, Config* c) {
                       c->log_level = v;
                       return v == "trace" || v == "debug" || v == "info" || v == "warn" ||
                              v == "error" || v == "off";
                     }}},
      {"log-json", {"GRASPD_LOG_JSON", "log JSON lines (true/false)",
                    [](const std::string& v, Config* c) { return ToBool(v, &c->log_json); }}},
      {"live-view",
       {"GRASPD_LIVE_VIEW",
        "serve a read-only live view at /live on the metrics port (true/false)",
        [](const std::string& v, Config* c) { return ToBool(v, &c->live_view); }}},
      {"ready-file",
       {"GRASPD_READY_FILE", "write {\"grpc_port\":N,\"metrics_port\":M} here once serving",
        [](const std::string& v, Config* c) { c->ready_file = v; return true; }}},
  };
  return flags;
}

}  // namespace

int Config::ResolvedWorkers() const {
  if (workers > 0) return workers;
  const unsigned n = std::thread::hardware_concurrency();
  return n == 0 ? 2 : static_cast<int>(n);
}

int Config::ResolvedMaxInflight() const {
  return max_inflight > 0 ? max_inflight : 4 * ResolvedWorkers();
}

int Config::ResolvedMaxStreams() const {
  return max_streams > 0 ? max_streams : 4 * ResolvedWorkers();
}

int Config::ResolvedGrpcPollers() const {
  const int admitted = ResolvedMaxInflight() + ResolvedMaxStreams() + max_watchers;
  // A refusal holds its thread for microseconds; health checks and
  // reflection share this headroom.
  return admitted + std::max(16, admitted / 2);
}

int Config::ResolvedGrpcThreadCap() const {
  // Threads past the pollers exist only during a burst and then end.
  return std::max(1024, 2 * ResolvedGrpcPollers());
}

std::string Usage() {
  std::string u =
      "usage: graspd [flags]\n\n"
      "graspd serves grasp.v1.GraspForceOptimizer (Solve, StreamIterations,\n"
      "SolveBatch, SolveStream, WatchTraces) over gRPC,\n"
      "with grpc.health.v1.Health, server reflection and Prometheus metrics.\n\n"
      "Flags (each also read from the environment variable shown):\n";
  const Config defaults;
  for (const auto& [name, flag] : Flags()) {
    u += "  --" + name + "=VALUE";
    u += std::string(name.size() < 18 ? 18 - name.size() : 1, ' ');
    u += std::string(flag.help) + " [" + flag.env + "]\n";
  }
  u += "  --help                    this text\n\n"
       "Defaults: --listen=127.0.0.1:50051 --metrics-listen=127.0.0.1:9464 --cache-capacity=10000\n"
       "--cache-ttl=600 --cache-max-bytes=67108864 --max-contacts=1024\n"
       "--max-message-bytes=4194304 --max-batch-items=1000 --max-watchers=8 --drain-timeout=10\n"
       "--stall-timeout=10 --http-threads=128 --log-level=info. SIGTERM or SIGINT: health turns\n"
       "NOT_SERVING, new calls are refused, calls in flight finish within --drain-timeout\n"
       "(watchers end at once), then graspd exits 0.\n";
  return u;
}

bool ParseConfig(int argc, char** argv, Config* config, bool* exit_now,
                 std::string* error) {
  *exit_now = false;
  std::map<std::string, std::string> given;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      std::cout << Usage();
      *exit_now = true;
      return true;
    }
    if (arg.rfind("--", 0) != 0) {
      *error = "unexpected argument '" + arg + "'";
      return false;
    }
    arg = arg.substr(2);
    std::string value;
    const size_t eq = arg.find('=');
    if (eq != std::string::npos) {
      value = arg.substr(eq + 1);
      arg = arg.substr(0, eq);
    } else if (arg == "log-json" || arg == "live-view") {
      value = "true";
    } else if (i + 1 < argc) {
      value = argv[++i];
    } else {
      *error = "flag --" + arg + " needs a value";
      return false;
    }
    if (Flags().count(arg) == 0) {
      *error = "unknown flag --" + arg + " (see --help)";
      return false;
    }
    given[arg] = value;
  }
  for (const auto& [name, flag] : Flags()) {
    std::string value;
    std::string source;
    if (auto it = given.find(name); it != given.end()) {
      value = it->second;
      source = "--" + name;
    } else if (const char* env = std::getenv(flag.env); env != nullptr) {
      value = env;
      source = flag.env;
    } else {
      continue;
    }
    if (!flag.set(value, config)) {
      *error = "invalid value '" + value + "' for " + source;
      return false;
    }
  }
  if (config->tls_cert.empty() != config->tls_key.empty()) {
    *error = "--tls-cert and --tls-key go together";
    return false;
  }
  return true;
}

}  // namespace graspd
