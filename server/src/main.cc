// graspd: the grasp force optimizer as a gRPC service.
#include <absl/synchronization/mutex.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <malloc.h>
#include <pthread.h>
#include <signal.h>
#include <spdlog/spdlog.h>
#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <thread>

#include "config.h"
#include "grasp_service.h"
#include "http_server.h"
#include "logging.h"
#include "metrics.h"
#include "warm_start_cache.h"

namespace {

constexpr char kServiceName[] = "grasp.v1.GraspForceOptimizer";

bool ReadFile(const std::string& path, std::string* out) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  std::stringstream s;
  s << in.rdbuf();
  *out = s.str();
  return true;
}

std::string Trim(std::string s) {
  const auto not_space = [](unsigned char c) { return !std::isspace(c); };
  s.erase(s.begin(), std::find_if(s.begin(), s.end(), not_space));
  s.erase(std::find_if(s.rbegin(), s.rend(), not_space).base(), s.end());
  return s;
}

// SIGTERM and SIGINT, blocked in every thread and taken by the drainer.
sigset_t DrainSignals() {
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  return signals;
}

// gRPC stops accepting connections for good once accept4 fails with
// EMFILE (a known gRPC bug: a burst of 1 100 idle connections under a soft
// limit of 1 024 left graspd refusing every new client until restarted).
// The soft limit is raised to the hard one, so that such a burst has to be
// as large as the hard limit; operators raise that (docs/hardening.md).
void RaiseOpenFileLimit() {
  rlimit limit{};
  if (getrlimit(RLIMIT_NOFILE, &limit) != 0 || limit.rlim_cur >= limit.rlim_max) return;
  const rlim_t before = limit.rlim_cur;
  limit.rlim_cur = limit.rlim_max;
  if (setrlimit(RLIMIT_NOFILE, &limit) == 0) {
    spdlog::info("open files: soft limit raised from {} to the hard limit {}",
                 static_cast<unsigned long long>(before),
                 static_cast<unsigned long long>(limit.rlim_max));
  } else {
    spdlog::warn("open files: cannot raise the soft limit {} to {}",
                 static_cast<unsigned long long>(before),
                 static_cast<unsigned long long>(limit.rlim_max));
  }
}

int Run(const graspd::Config& config) {
  sigset_t signals = DrainSignals();
  RaiseOpenFileLimit();
  // A long-running server keeps its heap: no trimming and re-faulting of
  // pages between requests.
  mallopt(M_TRIM_THRESHOLD, 256 << 20);
  mallopt(M_MMAP_THRESHOLD, 64 << 20);
  // Debian's abseil checks every mutex acquisition for lock-order cycles
  // (a debugging aid): GraphCycles::GetId alone was 1.3 % of graspd's CPU
  // under a Solve load (perf record, docs/load-test.md). Not in production.
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);

  std::string token;
  if (!config.auth_token_file.empty()) {
    if (!ReadFile(config.auth_token_file, &token) || (token = Trim(token)).empty()) {
      spdlog::error("cannot read a token from --auth-token-file '{}'", config.auth_token_file);
      return 2;
    }
  }
  std::shared_ptr<grpc::ServerCredentials> credentials = grpc::InsecureServerCredentials();
  if (!config.tls_cert.empty()) {
    grpc::SslServerCredentialsOptions ssl;
    grpc::SslServerCredentialsOptions::PemKeyCertPair pair;
    if (!ReadFile(config.tls_key, &pair.private_key) ||
        !ReadFile(config.tls_cert, &pair.cert_chain)) {
      spdlog::error("cannot read --tls-cert '{}' or --tls-key '{}'", config.tls_cert,
                    config.tls_key);
      return 2;
    }
    ssl.pem_key_cert_pairs.push_back(pair);
    credentials = grpc::SslServerCredentials(ssl);
  }

  graspd::Metrics metrics;
  graspd::WarmStartCache cache(config.cache_capacity, static_cast<size_t>(config.cache_max_bytes),
                               config.cache_ttl_seconds);
  cache.SetObserver(
      [&metrics](size_t entries, size_t bytes) { metrics.SetCacheSize(entries, bytes); });
  graspd::SolveService solver(config, &metrics, &cache, token);
  // Expired entries go even when no request comes to push them out; the
  // admission gauges are read from the pools themselves.
  metrics.OnScrape([&cache, &solver] {
    cache.PurgeExpired();
    solver.ReportAdmission();
  });
  graspd::GraspService service(&solver);
  graspd::HttpServer http(config, &metrics, &solver);
  int metrics_port = 0;
  if (config.metrics_listen != "off") {
    std::string error;
    metrics_port = http.Start(config.metrics_listen, &error);
    if (metrics_port == 0) {
      spdlog::error("cannot serve HTTP on {}: {}", config.metrics_listen, error);
      return 2;
    }
    if (config.live_view) {
      spdlog::info("live view at http://{}/live", config.metrics_listen);
    }
  }

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  int grpc_port = 0;
  builder.AddListeningPort(config.listen, credentials, &grpc_port);
  builder.RegisterService(&service);
  // Clients' flow-control (BDP) pings are not abuse: without this, a client
  // reading many short streams can collect "ping strikes" and get a GOAWAY
  // (ENHANCE_YOUR_CALM, too_many_pings), failing its next calls UNAVAILABLE.
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MAX_PING_STRIKES, 0);
  builder.SetMaxReceiveMessageSize(config.max_message_bytes);
  // Answers are bounded by the requests' limits (a batch's answers take
  // about twice its request: forces and margins per contact). A send cap as
  // low as the request's failed a batch within --max-message-bytes after
  // solving every item ("Sent message larger than max", 8.3 MB for a 3.9 MB
  // batch of 40 items of 1 024 contacts).
  builder.SetMaxSendMessageSize(-1);
  // Bounded worker model: graspd admits at most --max-inflight unary calls,
  // --max-streams streams and --max-batches batches and refuses the rest
  // itself, with its own message. gRPC's pool keeps threads for all
  // admitted calls and room for refusals (reused, never one per request); a
  // burst beyond that gets short-lived threads up to a hard cap rather than
  // gRPC's own "Server Threadpool Exhausted" (which it answers when no
  // thread is left to poll). Of the admitted calls, `workers` solve at once,
  // the rest wait. (Solve and SolveBatch are callback methods: their calls
  // take none of these threads; see GraspService.)
  const int workers = config.ResolvedWorkers();
  const int pollers = config.ResolvedGrpcPollers();
  grpc::ResourceQuota quota("graspd");
  quota.SetMaxThreads(config.ResolvedGrpcThreadCap());
  // gRPC admits a message's bytes before any handler (or the message size
  // limit) sees them, and grows a stream's window to the length a message
  // announces: without a quota one client announcing a 1.5 GB message and
  // sending all of it but its last byte made graspd hold 1.5 GB.
  quota.Resize(static_cast<size_t>(config.grpc_memory_bytes));
  builder.SetResourceQuota(quota);
  builder.SetSyncServerOption(grpc::ServerBuilder::SyncServerOption::NUM_CQS, 1);
  // Threads up to MAX_POLLERS (every admitted call and more) never retire
  // for being surplus pollers: with MAX_POLLERS below the calls' concurrency,
  // gRPC ended and created a thread every few requests (439 threads in 2 s
  // at 4 000 req/s under `perf sched`); a fixed pool raised the saturation
  // throughput by ~50 % here (docs/load-test.md). Only the threads of a
  // burst past it retire.
  builder.SetSyncServerOption(grpc::ServerBuilder::SyncServerOption::MIN_POLLERS,
                              std::max(1, workers));
  builder.SetSyncServerOption(grpc::ServerBuilder::SyncServerOption::MAX_POLLERS, pollers);
  // Pollers wake this often: bounds how long shutdown waits for them.
  builder.SetSyncServerOption(grpc::ServerBuilder::SyncServerOption::CQ_TIMEOUT_MSEC, 100);

  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (!server || grpc_port == 0) {
    spdlog::error("cannot listen on {}", config.listen);
    return 2;
  }
  grpc::HealthCheckServiceInterface* health = server->GetHealthCheckService();
  health->SetServingStatus(kServiceName, true);
  health->SetServingStatus(true);
  spdlog::info(
      "serving {} on port {} (metrics port {}, {} workers, admitting {} unary calls, {} "
      "streams and {} batches, cache {} entries / {} bytes / {} s, TLS {}, auth {})",
      kServiceName, grpc_port, metrics_port, workers, config.ResolvedMaxInflight(),
      config.ResolvedMaxStreams(), config.ResolvedMaxBatches(), config.cache_capacity,
      config.cache_max_bytes, config.cache_ttl_seconds, config.tls_cert.empty() ? "off" : "on",
      token.empty() ? "off" : "bearer token");
  if (!config.ready_file.empty()) {
    const std::string tmp = config.ready_file + ".tmp";
    {
      std::ofstream out(tmp);
      out << "{\"grpc_port\": " << grpc_port << ", \"metrics_port\": " << metrics_port << "}\n";
    }
    std::rename(tmp.c_str(), config.ready_file.c_str());
  }

  std::thread drainer([&] {
    int sig = 0;
    sigwait(&signals, &sig);
    spdlog::info("received {}: draining ({} in flight, up to {} s)",
                 sig == SIGTERM ? "SIGTERM" : "SIGINT", service.admitted(),
                 config.drain_timeout_seconds);
    health->SetServingStatus(kServiceName, false);
    health->SetServingStatus(false);
    // Refuse new calls with UNAVAILABLE (retryable elsewhere), let admitted
    // ones finish, then close the transport; past the drain timeout gRPC
    // cancels what is left.
    service.StartDraining();
    const auto deadline = std::chrono::system_clock::now() +
                          std::chrono::duration_cast<std::chrono::system_clock::duration>(
                              std::chrono::duration<double>(config.drain_timeout_seconds));
    // Wait until no admitted call holds work (streams waiting for a request
    // hold none: they never start another solve once the drain began), and
    // at least 100 ms, so that a call already in the transport reaches the
    // handler and gets a clean UNAVAILABLE instead of being cancelled by
    // Shutdown. Refused calls take no time worth waiting for: they never
    // hold the drain.
    const auto grace_end = std::chrono::system_clock::now() + std::chrono::milliseconds(100);
    while (std::chrono::system_clock::now() < deadline) {
      if (service.busy() == 0 && std::chrono::system_clock::now() >= grace_end) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    // No handler holds work: what is left is a SolveStream waiting for its
    // next request, or a call whose last messages a client does not read
    // (a watcher that stopped reading, say), which would hold Shutdown to
    // the deadline. They get one second; then Shutdown cancels them
    // (UNAVAILABLE at the client).
    auto shutdown_deadline = deadline;
    if (service.busy() == 0) {
      shutdown_deadline =
          std::min(deadline, std::chrono::system_clock::now() + std::chrono::seconds(1));
    }
    service.StartClosing();
    server->Shutdown(shutdown_deadline);
  });
  server->Wait();
  drainer.join();
  spdlog::info("drained; exiting");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  // Before any thread exists (metrics, gRPC), so that all inherit the mask
  // and only the drainer ever sees these signals.
  const sigset_t signals = DrainSignals();
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  graspd::Config config;
  bool exit_now = false;
  std::string error;
  if (!graspd::ParseConfig(argc, argv, &config, &exit_now, &error)) {
    std::cerr << "graspd: " << error << "\n";
    return 2;
  }
  if (exit_now) return 0;
  graspd::SetUpLogging(config.log_level, config.log_json);
  try {
    return Run(config);
  } catch (const std::exception& e) {
    spdlog::critical("fatal: {}", e.what());
    return 1;
  }
}
