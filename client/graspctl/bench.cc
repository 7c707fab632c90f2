#include "bench.h"

#include <grpcpp/grpcpp.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <iostream>
#include <map>
#include <mutex>
#include <thread>
#include <vector>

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

// Open loop: requests are sent at their scheduled times whatever the number
// in flight (asynchronous calls, no thread waits for an answer), so that a
// server that falls behind shows as latency, not as requests the generator
// never sent. Each call keeps when it was due and when it went out: the send
// lag tells the generator falling behind (late sends) from the server
// (late answers).
struct OpenCall {
  grpc::ClientContext context;
  grasp::v1::SolveRequest request;
  grasp::v1::SolveResponse response;
  grpc::health::v1::HealthCheckRequest health_request;
  grpc::health::v1::HealthCheckResponse health_response;
  Clock::time_point scheduled, sent;
  int connection = 0;
};

constexpr long kMaxInFlightPerConnection = 32;

struct OpenLoopResult {
  std::mutex mutex;
  WorkerResult out;
  std::vector<double> send_lags;  // seconds, sent - scheduled
};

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
        if (!o.remote.token.empty())
          context.AddMetadata("authorization", "Bearer " + o.remote.token);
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
  // The open loop (Solve and Check): one sender thread per connection, each
  // sending its share of the schedule (request k is due at start + k / rate
  // and goes out on connection k % connections) without waiting for answers;
  // answers are counted on gRPC's callback threads.
  OpenLoopResult open;
  const auto open_phase = [&](double seconds, bool record) {
    const Clock::time_point start = Clock::now();
    const Clock::time_point end =
        start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
    std::atomic<long> in_flight{0}, done{0};
    std::mutex idle_mutex;
    std::condition_variable idle, slot_freed;
    std::vector<std::atomic<long>> per_connection(workers);
    OpenLoopResult scratch;
    OpenLoopResult& sink = record ? open : scratch;
    const auto finish = [&](OpenCall* call, const grpc::Status& status) {
      const Clock::time_point now = Clock::now();
      {
        std::lock_guard<std::mutex> lock(sink.mutex);
        if (status.ok()) {
          sink.out.latencies.push_back(
              std::chrono::duration<double>(now - call->scheduled).count());
          sink.send_lags.push_back(
              std::chrono::duration<double>(call->sent - call->scheduled).count());
        } else {
          const std::string code = grasp::convert::GrpcCodeName(status.error_code());
          if (++sink.out.errors[code] == 1) sink.out.first_message[code] = status.error_message();
        }
      }
      if (status.ok()) {
        completed.fetch_add(1);
      } else {
        failed.fetch_add(1);
      }
      per_connection[call->connection].fetch_sub(1);
      slot_freed.notify_all();
      delete call;
      done.fetch_add(1);
      if (in_flight.fetch_sub(1) == 1) {
        std::lock_guard<std::mutex> lock(idle_mutex);
        idle.notify_all();
      }
    };
    completed = 0;
    failed = 0;
    const auto sender = [&](int w) {
      auto stub = grasp::v1::GraspForceOptimizer::NewStub(channels[w]);
      auto health = grpc::health::v1::Health::NewStub(channels[w]);
      for (long k = w;; k += workers) {
        const Clock::time_point scheduled = start + std::chrono::duration_cast<Clock::duration>(
                                                        std::chrono::duration<double>(k / o.rate));
        // Past the end, requests still due are not sent: they would have
        // been late because of the generator.
        if (scheduled >= end || Clock::now() >= end) break;
        std::this_thread::sleep_until(scheduled);
        // At most kMaxInFlightPerConnection calls in flight per connection
        // (h2load -m's role): a server far behind is not flooded without
        // bound; a call held back here is late, which its latency (from
        // the scheduled time) and the send lag show.
        while (per_connection[w].load() >= kMaxInFlightPerConnection && Clock::now() < end) {
          std::unique_lock<std::mutex> lock(idle_mutex);
          slot_freed.wait_for(lock, std::chrono::milliseconds(1));
        }
        auto* call = new OpenCall;
        call->connection = w;
        per_connection[w].fetch_add(1);
        call->scheduled = scheduled;
        call->context.set_deadline(std::chrono::system_clock::now() +
                                   std::chrono::duration_cast<std::chrono::system_clock::duration>(
                                       std::chrono::duration<double>(o.remote.timeout_seconds)));
        if (!o.remote.token.empty()) {
          call->context.AddMetadata("authorization", "Bearer " + o.remote.token);
        }
        in_flight.fetch_add(1);
        if (o.rpc == "check") {
          call->sent = Clock::now();
          health->async()->Check(&call->context, &call->health_request, &call->health_response,
                                 [call, &finish](grpc::Status status) { finish(call, status); });
        } else {
          call->request = request;
          if (o.ids > 0)
            call->request.mutable_grasp()->set_id(base_id + "-" + std::to_string(k % o.ids));
          // For affinity-aware proxies (HAProxy hashes the grasp id).
          if (!call->request.grasp().id().empty()) {
            call->context.AddMetadata("x-grasp-id", call->request.grasp().id());
          }
          call->sent = Clock::now();
          stub->async()->Solve(&call->context, &call->request, &call->response,
                               [call, &finish](grpc::Status status) { finish(call, status); });
        }
      }
    };
    std::vector<std::thread> threads;
    for (int w = 0; w < workers; ++w) threads.emplace_back(sender, w);
    std::atomic<bool> stop{false};
    std::thread progress([&] {
      long last = 0;
      Clock::time_point next = start;
      while (!stop) {
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
        if (stop || !o.progress || Clock::now() < next + std::chrono::seconds(1)) continue;
        next += std::chrono::seconds(1);
        const long now = completed.load();
        const double t = std::chrono::duration<double>(Clock::now() - start).count();
        std::fprintf(stderr, "\r%s%6.1f s  %9ld ok  %6ld errors  %9.0f req/s  %6ld in flight",
                     record ? "" : "warm-up ", t, now, failed.load(),
                     static_cast<double>(now - last), in_flight.load());
        last = now;
      }
    });
    for (std::thread& t : threads) t.join();
    // Every call sent is waited for (each ends by its deadline at the latest).
    {
      std::unique_lock<std::mutex> lock(idle_mutex);
      idle.wait(lock, [&] { return in_flight.load() == 0; });
    }
    const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
    stop = true;
    progress.join();
    if (o.progress) std::fprintf(stderr, "\n");
    return elapsed;
  };
  const bool open_loop = o.rate > 0.0 && o.rpc != "stream";
  const auto run = [&](double s, bool record) {
    return open_loop ? open_phase(s, record) : phase(s, record);
  };
  if (o.warmup_seconds > 0.0) run(o.warmup_seconds, /*record=*/false);
  const double seconds = run(o.duration_seconds, /*record=*/true);
  if (open_loop) results = {std::move(open.out)};
  std::vector<double> lags = std::move(open.send_lags);
  std::sort(lags.begin(), lags.end());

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
    std::printf(
        "{\"rpc\": \"%s\", \"concurrency\": %d, \"rate\": %.3f, \"ids\": %d, "
        "\"warmup_seconds\": %.3f, \"seconds\": %.3f, \"ok\": %zu, \"rps\": %.1f, "
        "\"latency_seconds\": "
        "{\"p50\": %.9f, \"p90\": %.9f, \"p99\": %.9f, \"p99_9\": %.9f}, ",
        o.rpc.c_str(), workers, o.rate, o.ids, o.warmup_seconds, seconds, all.size(), rps, p50, p90,
        p99, p999);
    if (open_loop) {
      // How late the generator itself sent (open loop): near zero when the
      // latencies above are the server's.
      std::printf("\"send_lag_seconds\": {\"p50\": %.9f, \"p99\": %.9f, \"max\": %.9f}, ",
                  Quantile(lags, 0.5), Quantile(lags, 0.99), lags.empty() ? 0.0 : lags.back());
    }
    std::printf("\"errors\": {");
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
    std::printf(
        "rpc %s, %s, %d connections, %d grasp ids, %.1f s\n", o.rpc.c_str(),
        o.rate > 0
            ? ("open loop at " + std::to_string(static_cast<long>(o.rate)) + " req/s").c_str()
            : "closed loop",
        workers, o.ids, seconds);
    std::printf("  %zu ok, %.0f req/s\n", all.size(), rps);
    std::printf("  latency p50 %.1f us  p90 %.1f us  p99 %.1f us  p99.9 %.1f us\n", p50 * 1e6,
                p90 * 1e6, p99 * 1e6, p999 * 1e6);
    if (open_loop) {
      std::printf("  sent late by p50 %.1f us  p99 %.1f us  max %.1f us\n",
                  Quantile(lags, 0.5) * 1e6, Quantile(lags, 0.99) * 1e6,
                  lags.empty() ? 0.0 : lags.back() * 1e6);
    }
    for (const auto& [code, n] : errors) {
      std::printf("  %ld x %s (first: %s)\n", n, code.c_str(), messages[code].c_str());
    }
  }
  return errors.empty() ? 0 : 4;
}

}  // namespace graspctl
