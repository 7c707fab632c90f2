#include "config.h"

#include <algorithm>
#include <iostream>
#include <memory>
#include <thread>

#include "grasp/cli/flags.h"

namespace graspd {
namespace {

using grasp::cli::NonEmpty;
using grasp::cli::Number;
using grasp::cli::OneOf;

// Every flag, bound to its Config field (whose initial value is the
// default the help shows) and to its environment variable.
void AddFlags(CLI::App* app, grasp::cli::Formatter* f, Config* c) {
  app->option_defaults()
      ->always_capture_default()
      ->multi_option_policy(CLI::MultiOptionPolicy::TakeLast)
      ->group("flags");
  app->set_help_flag("-h,--help", "this text");
  const auto env = [f](CLI::Option* o, const char* variable) { f->Env(o, variable); };
  env(app->add_option("--listen", c->listen, "gRPC address (host:port; port 0 picks one)")
          ->option_text("ADDR")
          ->check(NonEmpty()),
      "GRASPD_LISTEN");
  env(app->add_option("--metrics-listen", c->metrics_listen,
                      "Prometheus /metrics (and live view) address, or 'off'")
          ->option_text("ADDR")
          ->check(NonEmpty()),
      "GRASPD_METRICS_LISTEN");
  env(app->add_option("--workers", c->workers, "solver threads (0: one per core)")
          ->option_text("N")
          ->transform(Number(0, 256)),
      "GRASPD_WORKERS");
  env(app->add_option("--max-inflight", c->max_inflight,
                      "unary calls admitted at once; more get RESOURCE_EXHAUSTED "
                      "(0: 4 per worker)")
          ->option_text("N")
          ->transform(Number(0, 100000)),
      "GRASPD_MAX_INFLIGHT");
  env(app->add_option("--max-streams", c->max_streams,
                      "streams (StreamIterations, SolveStream, live view) at once, apart "
                      "from --max-inflight; more get RESOURCE_EXHAUSTED (0: 4 per worker)")
          ->option_text("N")
          ->transform(Number(0, 100000)),
      "GRASPD_MAX_STREAMS");
  env(app->add_option("--max-batches", c->max_batches,
                      "SolveBatch calls admitted at once, apart from --max-inflight (their "
                      "items share the workers with every call); more get RESOURCE_EXHAUSTED "
                      "(0: 2 per worker)")
          ->option_text("N")
          ->transform(Number(0, 100000)),
      "GRASPD_MAX_BATCHES");
  env(app->add_option("--max-watchers", c->max_watchers,
                      "WatchTraces calls and /live/watch pages at once; more get "
                      "RESOURCE_EXHAUSTED")
          ->option_text("N")
          ->transform(Number(0, 1024)),
      "GRASPD_MAX_WATCHERS");
  env(app->add_option("--cache-capacity", c->cache_capacity,
                      "warm-start entries kept (least recently used evicted; 0: no cache)")
          ->option_text("N")
          ->transform(Number(0, 100000000)),
      "GRASPD_CACHE_CAPACITY");
  env(app->add_option("--cache-max-bytes", c->cache_max_bytes,
                      "bytes the warm-start cache may hold (least recently used evicted)")
          ->option_text("BYTES")
          ->transform(Number(0L, 1L << 40)),
      "GRASPD_CACHE_MAX_BYTES");
  env(app->add_option("--cache-ttl", c->cache_ttl_seconds, "seconds a warm start stays valid")
          ->option_text("SECONDS")
          ->transform(Number(0.0, 1e9)),
      "GRASPD_CACHE_TTL");
  env(app->add_option("--max-contacts", c->max_contacts, "largest grasp accepted")
          ->option_text("N")
          ->transform(Number(1, 1000000)),
      "GRASPD_MAX_CONTACTS");
  env(app->add_option("--max-message-bytes", c->max_message_bytes,
                      "largest request accepted (a whole SolveBatch included); larger get "
                      "RESOURCE_EXHAUSTED")
          ->option_text("BYTES")
          ->transform(Number(1024, 1 << 30)),
      "GRASPD_MAX_MESSAGE_BYTES");
  env(app->add_option("--grpc-memory-bytes", c->grpc_memory_bytes,
                      "memory gRPC's own buffers may hold (requests still arriving, answers "
                      "being sent); past it gRPC resets the calls and connections that hold "
                      "the most")
          ->option_text("BYTES")
          ->transform(Number(16L << 20, 1L << 40)),
      "GRASPD_GRPC_MEMORY_BYTES");
  env(app->add_option("--max-batch-items", c->max_batch_items,
                      "requests one SolveBatch may carry; more get RESOURCE_EXHAUSTED")
          ->option_text("N")
          ->transform(Number(1, 1000000)),
      "GRASPD_MAX_BATCH_ITEMS");
  env(app->add_option("--drain-timeout", c->drain_timeout_seconds,
                      "seconds in-flight calls get to finish on SIGTERM")
          ->option_text("SECONDS")
          ->transform(Number(0.0, 3600.0)),
      "GRASPD_DRAIN_TIMEOUT");
  env(app->add_option("--max-solve-seconds", c->max_solve_seconds,
                      "seconds one request's solve may run (each batch item its own; a "
                      "streamed trace's writes included); a solve still running then is "
                      "stopped: RESOURCE_EXHAUSTED, or for a batch or SolveStream item the "
                      "status CANCELLED, with a message naming this flag. 0: no budget")
          ->option_text("SECONDS")
          ->transform(Number(0.0, 86400.0)),
      "GRASPD_MAX_SOLVE_SECONDS");
  env(app->add_option("--stall-timeout", c->stall_timeout_seconds,
                      "seconds a client may leave a stream unread, or an HTTP request "
                      "unsent, before graspd ends it")
          ->option_text("SECONDS")
          ->transform(Number(0.1, 3600.0)),
      "GRASPD_STALL_TIMEOUT");
  env(app->add_option("--stream-idle-timeout", c->stream_idle_seconds,
                      "seconds a SolveStream may go without a request before graspd ends "
                      "it (its --max-streams place is then free)")
          ->option_text("SECONDS")
          ->transform(Number(0.1, 86400.0)),
      "GRASPD_STREAM_IDLE_TIMEOUT");
  env(app->add_option("--http-threads", c->http_threads,
                      "HTTP connections served at once on the metrics port")
          ->option_text("N")
          ->transform(Number(4, 4096)),
      "GRASPD_HTTP_THREADS");
  env(app->add_option("--live-view-origins", c->live_view_origins,
                      "other origins (comma-separated, e.g. https://ops.example) whose "
                      "pages may use the live view; by default only its own")
          ->option_text("ORIGINS"),
      "GRASPD_LIVE_VIEW_ORIGINS");
  env(app->add_option("--tls-cert", c->tls_cert, "PEM certificate chain (with --tls-key: TLS)")
          ->option_text("FILE"),
      "GRASPD_TLS_CERT");
  env(app->add_option("--tls-key", c->tls_key, "PEM private key")->option_text("FILE"),
      "GRASPD_TLS_KEY");
  env(app->add_option("--auth-token-file", c->auth_token_file,
                      "file holding a bearer token; calls without 'authorization: Bearer "
                      "<token>' get UNAUTHENTICATED")
          ->option_text("FILE"),
      "GRASPD_AUTH_TOKEN_FILE");
  env(app->add_option("--log-level", c->log_level, "spdlog level")
          ->option_text("LEVEL")
          ->check(OneOf({"trace", "debug", "info", "warn", "error", "off"})),
      "GRASPD_LOG_LEVEL");
  env(app->add_flag("--log-json", c->log_json,
                    "log JSON lines (--log-json=false, or the variable true/false)"),
      "GRASPD_LOG_JSON");
  env(app->add_flag("--live-view", c->live_view,
                    "serve a read-only live view at /live on the metrics port"),
      "GRASPD_LIVE_VIEW");
  env(app->add_option("--ready-file", c->ready_file,
                      "write {\"grpc_port\":N,\"metrics_port\":M} here once serving")
          ->option_text("FILE"),
      "GRASPD_READY_FILE");
}

void Describe(CLI::App* app) {
  app->description(
      "graspd serves grasp.v1.GraspForceOptimizer (Solve, StreamIterations,\n"
      "SolveBatch, SolveStream, WatchTraces) over gRPC, with grpc.health.v1.Health,\n"
      "server reflection and Prometheus metrics. Each flag is also read from the\n"
      "environment variable shown; a flag given wins over its variable.");
  app->footer(
      "SIGTERM or SIGINT: health turns NOT_SERVING, new calls are refused, calls in\n"
      "flight finish within --drain-timeout (watchers end at once), then graspd\n"
      "exits 0. Exit status 2: a bad flag or variable, or graspd cannot start.");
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

int Config::ResolvedMaxBatches() const {
  return max_batches > 0 ? max_batches : 2 * ResolvedWorkers();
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
  CLI::App app("", "graspd");
  auto formatter = std::make_shared<grasp::cli::Formatter>();
  app.formatter(formatter);
  Config defaults;
  AddFlags(&app, formatter.get(), &defaults);
  Describe(&app);
  return app.help();
}

bool ParseConfig(int argc, char** argv, Config* config, bool* exit_now, std::string* error) {
  *exit_now = false;
  CLI::App app("", "graspd");
  auto formatter = std::make_shared<grasp::cli::Formatter>();
  app.formatter(formatter);
  AddFlags(&app, formatter.get(), config);
  Describe(&app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp&) {
    std::cout << app.help() << std::flush;
    *exit_now = true;
    return true;
  } catch (const CLI::ParseError& e) {
    *error = dynamic_cast<const CLI::ExtrasError*>(&e) != nullptr
                 ? grasp::cli::ParseErrorMessage(e, app, "graspd")
                 : std::string(e.what()) + " (see --help)";
    return false;
  }
  if (!grasp::cli::ApplyEnvironment(*formatter, error)) return false;
  if (config->tls_cert.empty() != config->tls_key.empty()) {
    *error = "--tls-cert and --tls-key go together";
    return false;
  }
  return true;
}

}  // namespace graspd
