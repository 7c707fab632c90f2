// WatchTraces against a real graspd: other callers' iterations and results,
// prefix filtering and sampling, a watcher that does not read, the watcher
// bound, authentication and drain.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <thread>
#include <vector>

#include "grasp/v1/grasp.grpc.pb.h"
#include "graspd_process.h"
#include "requests.h"

namespace graspd::testing {
namespace {

using namespace std::chrono_literals;
using grasp::v1::GraspForceOptimizer;
using grasp::v1::SolveRequest;
using grasp::v1::SolveResponse;
using grasp::v1::TraceEvent;
using grasp::v1::WatchTracesRequest;
using Clock = std::chrono::steady_clock;

std::unique_ptr<GraspForceOptimizer::Stub> NewStub(const GraspdProcess& server) {
  // A channel of its own: the watcher and the planner are different callers.
  return GraspForceOptimizer::NewStub(
      grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
}

SolveRequest Request(const std::string& id) {
  SolveRequest r = LoadRequest("paper_gravity_margin20.json");
  r.mutable_grasp()->set_id(id);
  return r;
}

grpc::Status Solve(GraspForceOptimizer::Stub* stub, const SolveRequest& request,
                   SolveResponse* response, const std::string& token = "") {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 30s);
  if (!token.empty()) context.AddMetadata("authorization", "Bearer " + token);
  return stub->Solve(&context, request, response);
}

// Waits until graspd reports this many watchers (a watch is subscribed once
// its handler runs, a moment after the client starts the call).
bool WaitForWatchers(const GraspdProcess& server, double n) {
  return MetricOnceItReads(server.metrics_port(), "graspd_trace_watchers", n) == n;
}

// A watch read on a thread of its own, collecting every event.
class Watch {
 public:
  Watch(const GraspdProcess& server, const std::string& prefix, double sample_fraction,
        const std::string& token = "")
      : stub_(NewStub(server)) {
    WatchTracesRequest request;
    request.set_grasp_id_prefix(prefix);
    request.set_sample_fraction(sample_fraction);
    if (!token.empty()) context_.AddMetadata("authorization", "Bearer " + token);
    reader_ = stub_->WatchTraces(&context_, request);
    thread_ = std::thread([this] {
      TraceEvent e;
      while (reader_->Read(&e)) {
        std::lock_guard<std::mutex> lock(mutex_);
        events_.push_back(e);
      }
      std::lock_guard<std::mutex> lock(mutex_);
      status_ = reader_->Finish();
      done_ = true;
    });
  }
  ~Watch() {
    context_.TryCancel();
    thread_.join();
  }
  // Waits for a result for this grasp id (up to 60 s); false if the watch
  // ended or the time ran out first.
  bool WaitForResult(const std::string& id) {
    const auto until = Clock::now() + 60s;
    while (Clock::now() < until) {
      {
        std::lock_guard<std::mutex> lock(mutex_);
        for (const TraceEvent& e : events_) {
          if (e.grasp_id() == id && e.event().has_result()) return true;
        }
        if (done_) return false;
      }
      std::this_thread::sleep_for(5ms);
    }
    return false;
  }
  bool WaitForEnd() {
    const auto until = Clock::now() + 60s;
    while (Clock::now() < until) {
      {
        std::lock_guard<std::mutex> lock(mutex_);
        if (done_) return true;
      }
      std::this_thread::sleep_for(5ms);
    }
    return false;
  }
  std::vector<TraceEvent> events() {
    std::lock_guard<std::mutex> lock(mutex_);
    return events_;
  }
  grpc::Status status() {
    std::lock_guard<std::mutex> lock(mutex_);
    return status_;
  }

 private:
  std::unique_ptr<GraspForceOptimizer::Stub> stub_;
  grpc::ClientContext context_;
  std::unique_ptr<grpc::ClientReader<TraceEvent>> reader_;
  std::thread thread_;
  std::mutex mutex_;
  std::vector<TraceEvent> events_;
  grpc::Status status_;
  bool done_ = false;
};

// The events of each call, by call id.
std::map<uint64_t, std::vector<TraceEvent>> ByCall(const std::vector<TraceEvent>& events) {
  std::map<uint64_t, std::vector<TraceEvent>> calls;
  for (const TraceEvent& e : events) calls[e.call_id()].push_back(e);
  return calls;
}

TEST(GraspdWatchTraces, SeesOtherCallersIterationsAndResultsForItsPrefix) {
  GraspdProcess server({"--workers=2"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  auto watch = std::make_unique<Watch>(server, "arm-", 0);
  ASSERT_TRUE(WaitForWatchers(server, 1));

  auto planner = NewStub(server);
  std::map<std::string, SolveResponse> answers;
  for (const std::string id : {"arm-1", "leg-1", "arm-2", "arm-1", "leg-2"}) {
    SolveResponse r;
    ASSERT_TRUE(Solve(planner.get(), Request(id), &r).ok());
    answers[id] = r;  // the last answer per id
  }
  // A StreamIterations caller is traced too, with its own rpc name.
  {
    grpc::ClientContext context;
    SolveRequest request = Request("arm-stream");
    request.mutable_options()->set_cold_start(true);
    auto reader = planner->StreamIterations(&context, request);
    grasp::v1::SolveEvent e;
    while (reader->Read(&e)) {
    }
    ASSERT_TRUE(reader->Finish().ok());
  }
  ASSERT_TRUE(watch->WaitForResult("arm-stream"));

  const auto calls = ByCall(watch->events());
  std::vector<std::string> ids;
  for (const auto& [call_id, events] : calls) {
    ASSERT_FALSE(events.empty());
    const std::string id = events.front().grasp_id();
    ids.push_back(id);
    int initial = 0, optimize = 0;
    for (size_t i = 0; i + 1 < events.size(); ++i) {
      EXPECT_EQ(events[i].grasp_id(), id);
      ASSERT_TRUE(events[i].event().has_iteration()) << id << " event " << i;
      (events[i].event().iteration().phase() == grasp::v1::INITIAL ? initial : optimize)++;
    }
    ASSERT_TRUE(events.back().event().has_result()) << id;
    const SolveResponse& result = events.back().event().result();
    EXPECT_EQ(result.grasp_id(), id);
    // Every iteration of both phases (trace_every 1), as the caller's own
    // StreamIterations would see them.
    EXPECT_EQ(optimize, result.iterations()) << id;
    EXPECT_EQ(events.back().rpc(), id == "arm-stream" ? "StreamIterations" : "Solve");
    // The second arm-1 is warm-started: no initial phase; the others are
    // cold and show both phases.
    EXPECT_EQ(initial > 0, !result.warm_started()) << id;
    if (!result.warm_started()) EXPECT_EQ(initial, result.initial().iterations()) << id;
  }
  EXPECT_EQ(ids, (std::vector<std::string>{"arm-1", "arm-2", "arm-1", "arm-stream"}));
  // What the watcher saw is what the callers got.
  const SolveResponse& seen = calls.rbegin()->second.back().event().result();
  EXPECT_EQ(seen.status(), grasp::v1::OPTIMAL);
  const auto second_arm1 = std::next(calls.begin(), 2)->second.back().event().result();
  EXPECT_TRUE(second_arm1.warm_started());
  EXPECT_EQ(second_arm1.cost(), answers["arm-1"].cost());
  EXPECT_EQ(second_arm1.iterations(), answers["arm-1"].iterations());
  // Tracing a call changes nothing in its answer.
  EXPECT_EQ(answers["arm-2"].cost(), answers["leg-1"].cost());
  // The watcher ends first (a watcher that stopped reading used to hold
  // graspd's exit; see AWatcherThatStopsReadingDoesNotHoldTheDrain).
  watch.reset();
  EXPECT_EQ(server.Terminate(10.0), 0) << server.Log();
}

TEST(GraspdWatchTraces, SamplesAFractionOfCallsEachWhole) {
  GraspdProcess server({"--workers=2"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  {
    Watch quarter(server, "s-", 0.25);
    Watch all(server, "", 0);
    ASSERT_TRUE(WaitForWatchers(server, 2));
    auto planner = NewStub(server);
    // One call at a time through the watchers: twelve cold calls (88
    // events each) at once would be more than a watcher's queue of 1 024
    // holds, should its reader be slow to start.
    for (int i = 0; i < 12; ++i) {
      SolveResponse r;
      ASSERT_TRUE(Solve(planner.get(), Request("s-" + std::to_string(i)), &r).ok());
      ASSERT_TRUE(all.WaitForResult("s-" + std::to_string(i)));
    }
    ASSERT_TRUE(quarter.WaitForResult("s-11"));
    std::vector<std::string> sampled;
    for (const auto& [call_id, events] : ByCall(quarter.events())) {
      sampled.push_back(events.front().grasp_id());
      // A sampled call comes whole: all the iterations the full watcher saw.
      size_t full = 0;
      for (const TraceEvent& e : all.events()) full += e.call_id() == call_id;
      EXPECT_EQ(events.size(), full) << events.front().grasp_id();
      EXPECT_TRUE(events.back().event().has_result());
    }
    EXPECT_EQ(sampled, (std::vector<std::string>{"s-3", "s-7", "s-11"}));
    EXPECT_EQ(ByCall(all.events()).size(), 12u);
  }
  // The watchers end first (a watcher that stopped reading used to hold
  // graspd's exit to its whole drain timeout; see
  // AWatcherThatStopsReadingDoesNotHoldTheDrain).
  EXPECT_EQ(server.Terminate(10.0), 0) << server.Log();
}

TEST(GraspdWatchTraces, AWatcherThatDoesNotReadNeitherSlowsSolvesNorGrows) {
  // A stall timeout longer than the test: a solve that waited for the
  // watcher would hang instead of finishing.
  GraspdProcess server({"--workers=2", "--stall-timeout=600"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  auto planner = NewStub(server);
  const auto timed_solves = [&](const std::string& prefix, int n) {
    std::vector<double> seconds;
    for (int i = 0; i < n; ++i) {
      SolveRequest request = Request(prefix + std::to_string(i % 50));
      request.mutable_options()->set_cold_start(true);
      SolveResponse r;
      const auto start = Clock::now();
      EXPECT_TRUE(Solve(planner.get(), request, &r).ok());
      seconds.push_back(std::chrono::duration<double>(Clock::now() - start).count());
    }
    std::sort(seconds.begin(), seconds.end());
    return seconds[seconds.size() / 2];
  };
  const double unwatched = timed_solves("p-", 300);

  // Started and never read: the transport's buffers fill, then the queue.
  auto stub = NewStub(server);
  grpc::ClientContext context;
  WatchTracesRequest request;
  auto idle = stub->WatchTraces(&context, request);
  ASSERT_TRUE(WaitForWatchers(server, 1));
  const auto start = Clock::now();
  double dropped = 0;
  int rounds = 0;
  double watched = 0;
  // Until the watcher has certainly lagged: events dropped.
  while (dropped <= 0 && rounds < 100) {
    watched = timed_solves("p-", 300);
    dropped = MetricValue(HttpGet(server.metrics_port(), "/metrics"),
                          "graspd_trace_events_dropped_total");
    ++rounds;
  }
  EXPECT_GT(dropped, 0) << "after " << rounds * 300 << " traced solves";
  // Traced solves do more (iterations converted and queued), but never wait
  // for the watcher: their median stays of the same order.
  EXPECT_LT(watched, 10 * unwatched + 0.005)
      << "median solve " << watched << " s with a stalled watcher, " << unwatched << " s without";
  std::cout << "median solve: " << unwatched * 1e6 << " us unwatched, " << watched * 1e6
            << " us with a watcher that does not read; " << dropped << " events dropped after "
            << std::chrono::duration<double>(Clock::now() - start).count() << " s\n";
  context.TryCancel();
  idle->Finish();
  ASSERT_TRUE(WaitForWatchers(server, 0));
  EXPECT_EQ(server.Terminate(10.0), 0);
}

// A watcher whose client stops reading leaves events graspd cannot send
// (the transport's window is full), so its call cannot complete after its
// handler has returned. graspd's exit waits for no such call: once every
// admitted call is done it gives the rest a second (it used to wait the
// whole --drain-timeout).
TEST(GraspdWatchTraces, AWatcherThatStopsReadingDoesNotHoldTheDrain) {
  GraspdProcess server({"--drain-timeout=30", "--stall-timeout=600"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  auto stub = NewStub(server);
  grpc::ClientContext context;
  WatchTracesRequest request;
  auto idle = stub->WatchTraces(&context, request);
  ASSERT_TRUE(WaitForWatchers(server, 1));
  auto planner = NewStub(server);
  double dropped = 0;
  for (int round = 0; round < 100 && dropped <= 0; ++round) {
    for (int i = 0; i < 100; ++i) {
      SolveRequest r = Request("d-" + std::to_string(i));
      r.mutable_options()->set_cold_start(true);
      SolveResponse response;
      ASSERT_TRUE(Solve(planner.get(), r, &response).ok());
    }
    dropped = MetricValue(HttpGet(server.metrics_port(), "/metrics"),
                          "graspd_trace_events_dropped_total");
  }
  ASSERT_GT(dropped, 0) << "the watcher never lagged";
  const auto start = Clock::now();
  EXPECT_EQ(server.Terminate(60.0), 0) << server.Log();
  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
  std::cout << "exit with a watcher that stopped reading: " << seconds * 1e3 << " ms\n";
  // About 1 s; the old behaviour waited the whole --drain-timeout (30 s
  // here). 10 s allows for a loaded shared machine.
  EXPECT_LT(seconds, 10.0);
  context.TryCancel();
}

TEST(GraspdWatchTraces, WatchersAreBounded) {
  GraspdProcess server({"--max-watchers=2"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  auto first = std::make_unique<Watch>(server, "", 0);
  auto second = std::make_unique<Watch>(server, "", 0);
  ASSERT_TRUE(WaitForWatchers(server, 2));
  {
    Watch third(server, "", 0);
    ASSERT_TRUE(third.WaitForEnd());
    EXPECT_EQ(third.status().error_code(), grpc::RESOURCE_EXHAUSTED);
    EXPECT_NE(third.status().error_message().find("--max-watchers"), std::string::npos)
        << third.status().error_message();
  }
  first.reset();  // frees a place
  ASSERT_TRUE(WaitForWatchers(server, 1));
  auto again = std::make_unique<Watch>(server, "x", 0);
  ASSERT_TRUE(WaitForWatchers(server, 2));
  auto planner = NewStub(server);
  SolveResponse r;
  ASSERT_TRUE(Solve(planner.get(), Request("x1"), &r).ok());
  EXPECT_TRUE(again->WaitForResult("x1"));
  // The watchers end before graspd is stopped (as in the tests above: with
  // a watcher's channel open, graspd's exit could wait out its drain
  // timeout, and Terminate(10) sometimes gave up first).
  again.reset();
  second.reset();
  ASSERT_TRUE(WaitForWatchers(server, 0));
  EXPECT_EQ(server.Terminate(10.0), 0);
}

TEST(GraspdWatchTraces, RefusesBadSampleFractions) {
  GraspdProcess server;
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  for (const double f : {-0.5, 1.5}) {
    Watch bad(server, "", f);
    ASSERT_TRUE(bad.WaitForEnd());
    EXPECT_EQ(bad.status().error_code(), grpc::INVALID_ARGUMENT) << f;
  }
  EXPECT_EQ(server.Terminate(10.0), 0);
}

TEST(GraspdWatchTraces, NeedsTheTokenLikeEveryRpc) {
  const std::string token_file = ::testing::TempDir() + "/graspd_watch_token";
  std::ofstream(token_file) << "w4tch-token\n";
  GraspdProcess server({"--auth-token-file=" + token_file});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  for (const std::string token : {"", "wrong"}) {
    Watch refused(server, "", 0, token);
    ASSERT_TRUE(refused.WaitForEnd());
    EXPECT_EQ(refused.status().error_code(), grpc::UNAUTHENTICATED) << token;
  }
  {
    Watch allowed(server, "", 0, "w4tch-token");
    ASSERT_TRUE(WaitForWatchers(server, 1));
    auto planner = NewStub(server);
    SolveResponse r;
    ASSERT_TRUE(Solve(planner.get(), Request("t1"), &r, "w4tch-token").ok());
    EXPECT_TRUE(allowed.WaitForResult("t1"));
  }
  ASSERT_TRUE(WaitForWatchers(server, 0));
  EXPECT_EQ(server.Terminate(10.0), 0) << server.Log();
}

TEST(GraspdWatchTraces, DrainEndsWatchers) {
  // A long drain timeout: graspd must not wait for watchers to leave.
  GraspdProcess server({"--drain-timeout=60"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  Watch watch(server, "", 0);
  ASSERT_TRUE(WaitForWatchers(server, 1));
  const auto start = Clock::now();
  EXPECT_EQ(server.Terminate(30.0), 0);
  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
  ASSERT_TRUE(watch.WaitForEnd());
  EXPECT_EQ(watch.status().error_code(), grpc::UNAVAILABLE) << watch.status().error_message();
  // Well inside the drain timeout: the watcher did not hold the drain.
  EXPECT_LT(seconds, 30.0);
}

}  // namespace
}  // namespace graspd::testing
