#include "bench.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <map>
#include <mutex>
#include <thread>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "convert/grpc_status.h"
#include "grasp/v1/grasp.grpc.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "json_string.h"

namespace graspctl {
namespace {

using Clock = std::chrono::steady_clock;

struct WorkerResult {
  std::vector<double> latencies;  // seconds
  std::map<std::string, long> errors;
  std::map<std::string, std::string> first_message;  // per code: what to look into
};

double Quantile(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) return 0.0;
  const size_t i = std::min(sorted.size() - 1, static_cast<size_t>(q * sorted.size()));
  return sorted[i];
}

std::shared_ptr<grpc::Channel> Channel(const RemoteOptions& r, int index) {
  grpc::ChannelArguments args;
  args.SetInt("graspctl.bench_connection", index);  // one connection per worker
  return grpc::CreateCustomChannel(r.server, ChannelCredentials(r), args);
}

}  // namespace

int RunBench(const BenchOptions& o, const grasp::v1::SolveRequest& request) {
  const int workers = std::max(1, o.concurrency);
  std::atomic<long> issued{0}, completed{0}, failed{0};
  std::vector<WorkerResult> results(workers);
  const std::string base_id = request.grasp().id().empty() ? "bench" : request.grasp().id();
  // Connections outlive the warm-up, so the measured phase starts warm.
  std::vector<std::shared_ptr<grpc::Channel>> channels;
  for (int w = 0; w < workers; ++w) channels.push_back(Channel(o.remote, w));

  // One phase: every worker issues requests until `end`; `record` keeps
  // their latencies and errors (the warm-up's are dropped).
  const auto phase = [&](double seconds, bool record) {
    issued = 0;
    completed = 0;
    failed = 0;
    const Clock::time_point start = Clock::now();
    const Clock::time_point end =
        start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
    const auto worker = [&](int w) {
      auto stub = grasp::v1::GraspForceOptimizer::NewStub(channels[w]);
      auto health = grpc::health::v1::Health::NewStub(channels[w]);
      grasp::v1::SolveRequest r = request;
      WorkerResult scratch;
      WorkerResult& out = record ? results[w] : scratch;
      out.latencies.reserve(1 << 16);
      for (;;) {
        const long k = issued.fetch_add(1);
        Clock::time_point scheduled = Clock::now();
        if (o.rate > 0.0) {
          // Open loop: request k is due at start + k / rate whatever the
          // server's pace, and its latency counts from then (no coordinated
          // omission).
          scheduled = start + std::chrono::duration_cast<Clock::duration>(
                                  std::chrono::duration<double>(k / o.rate));
          // Past the end, requests still due are not sent: a server that
          // falls behind shows as a throughput below the rate.
          if (scheduled >= end || Clock::now() >= end) break;
          std::this_thread::sleep_until(scheduled);
        } else if (scheduled >= end) {
          break;
        }
        if (o.ids > 0) r.mutable_grasp()->set_id(base_id + "-" + std::to_string(k % o.ids));
        grpc::ClientContext context;
        context.set_deadline(std::chrono::system_clock::now() +
                             std::chrono::duration_cast<std::chrono::system_clock::duration>(
                                 std::chrono::duration<double>(o.remote.timeout_seconds)));
        if (!o.remote.token.empty()) context.AddMetadata("authorization", "Bearer " + o.remote.token);
        // For affinity-aware proxies (HAProxy hashes the grasp id).
        if (!r.grasp().id().empty()) context.AddMetadata("x-grasp-id", r.grasp().id());
        grpc::Status status;
        if (o.rpc == "check") {
          grpc::health::v1::HealthCheckRequest hr;
          grpc::health::v1::HealthCheckResponse hs;
          status = health->Check(&context, hr, &hs);
        } else if (o.rpc == "stream") {
          auto reader = stub->StreamIterations(&context, r);
          grasp::v1::SolveEvent event;
          while (reader->Read(&event)) {
          }
          status = reader->Finish();
        } else {
          grasp::v1::SolveResponse response;
          status = stub->Solve(&context, r, &response);
        }
        const double latency = std::chrono::duration<double>(Clock::now() - scheduled).count();
        if (status.ok()) {
          out.latencies.push_back(latency);
          completed.fetch_add(1);
        } else {
          const std::string code = grasp::convert::GrpcCodeName(status.error_code());
          if (++out.errors[code] == 1) out.first_message[code] = status.error_message();
          failed.fetch_add(1);
        }
      }
    };
    std::vector<std::thread> threads;
    for (int w = 0; w < workers; ++w) threads.emplace_back(worker, w);
    std::atomic<bool> done{false};
    std::thread progress([&] {
      long last = 0;
      Clock::time_point next = start;
      while (!done) {
        // Short naps, so that the phase ends when its workers do.
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
        if (done || !o.progress || Clock::now() < next + std::chrono::seconds(1)) continue;
        next += std::chrono::seconds(1);
        const long now = completed.load();
        const double t = std::chrono::duration<double>(Clock::now() - start).count();
        std::fprintf(stderr, "\r%s%6.1f s  %9ld ok  %6ld errors  %9.0f req/s",
                     record ? "" : "warm-up ", t, now, failed.load(),
                     static_cast<double>(now - last));
        last = now;
      }
    });
    for (std::thread& t : threads) t.join();
    const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
    done = true;
    progress.join();
    if (o.progress) std::fprintf(stderr, "\n");
    return elapsed;
  };
  if (o.warmup_seconds > 0.0) phase(o.warmup_seconds, /*record=*/false);
  const double seconds = phase(o.duration_seconds, /*record=*/true);

  std::vector<double> all;
  std::map<std::string, long> errors;
  std::map<std::string, std::string> messages;
  for (const WorkerResult& r : results) {
    all.insert(all.end(), r.latencies.begin(), r.latencies.end());
    for (const auto& [code, n] : r.errors) errors[code] += n;
    for (const auto& [code, m] : r.first_message) messages.emplace(code, m);
  }
  std::sort(all.begin(), all.end());
  const double rps = all.size() / seconds;
  const double p50 = Quantile(all, 0.5), p90 = Quantile(all, 0.9), p99 = Quantile(all, 0.99),
               p999 = Quantile(all, 0.999);
  if (o.json) {
    std::printf("{\"rpc\": \"%s\", \"concurrency\": %d, \"rate\": %.3f, \"ids\": %d, "
                "\"warmup_seconds\": %.3f, \"seconds\": %.3f, \"ok\": %zu, \"rps\": %.1f, \"latency_seconds\": "
                "{\"p50\": %.9f, \"p90\": %.9f, \"p99\": %.9f, \"p99_9\": %.9f}, \"errors\": {",
                o.rpc.c_str(), workers, o.rate, o.ids, o.warmup_seconds, seconds, all.size(), rps, p50, p90, p99,
                p999);
    bool first = true;
    for (const auto& [code, n] : errors) {
      std::printf("%s\"%s\": %ld", first ? "" : ", ", code.c_str(), n);
      first = false;
    }
    std::printf("}, \"error_messages\": {");
    first = true;
    for (const auto& [code, m] : messages) {
      std::printf("%s\"%s\": %s", first ? "" : ", ", code.c_str(), JsonString(m).c_str());
      first = false;
    }
    std::printf("}}\n");
  } else {
    std::printf("rpc %s, %s, %d connections, %d grasp ids, %.1f s\n", o.rpc.c_str(),
                o.rate > 0 ? ("open loop at " + std::to_string(static_cast<long>(o.rate)) + " req/s").c_str()
                           : "closed loop",
                workers, o.ids, seconds);
    std::printf("  %zu ok, %.0f req/s\n", all.size(), rps);
    std::printf("  latency p50 %.1f us  p90 %.1f us  p99 %.1f us  p99.9 %.1f us\n", p50 * 1e6,
                p90 * 1e6, p99 * 1e6, p999 * 1e6);
    for (const auto& [code, n] : errors) {
      std::printf("  %ld x %s (first: %s)\n", n, code.c_str(), messages[code].c_str());
    }
  }
  return errors.empty() ? 0 : 4;
}

}  // namespace graspctl
