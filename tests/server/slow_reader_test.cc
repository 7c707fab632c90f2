// Clients that stop reading, and many streams at once, against a real
// graspd: neither may keep a Solve from being answered, and a stalled
// reader's call is ended after --stall-timeout.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <thread>

#include "convert/conversion.h"
#include "grasp/v1/grasp.grpc.pb.h"
#include "graspd_process.h"
#include "requests.h"

namespace graspd::testing {
namespace {

using namespace std::chrono_literals;
using grasp::v1::GraspForceOptimizer;
using grasp::v1::SolveEvent;
using grasp::v1::SolveRequest;
using grasp::v1::SolveResponse;
using Clock = std::chrono::steady_clock;

// A stream started and never read.
struct IdleStream {
  grpc::ClientContext context;
  std::unique_ptr<grpc::ClientReader<SolveEvent>> reader;
};

std::unique_ptr<IdleStream> OpenIdleStream(GraspForceOptimizer::Stub* stub) {
  auto s = std::make_unique<IdleStream>();
  s->reader = stub->StreamIterations(&s->context, LongFlow());
  return s;
}

// POST /live/solve with a long flow on a connection that reads (almost)
// nothing: a small receive buffer, never read.
int OpenIdleLiveReader(int port) {
  const int fd = ConnectLoopback(port, 4096);
  if (fd < 0) return -1;
  const std::string body = grasp::convert::ToJson(LongFlow(), false);
  SendAll(fd,
          "POST /live/solve HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
          "Content-Length: " +
              std::to_string(body.size()) + "\r\n\r\n" + body);
  return fd;
}

// Waits until graspd has stopped sending stream events (every stream is
// blocked on its reader): the count unchanged over a second.
bool WaitUntilStreamsStall(int metrics_port) {
  double last = -2;
  const auto until = Clock::now() + 60s;
  while (Clock::now() < until) {
    const double now = MetricValue(HttpGet(metrics_port, "/metrics"), "graspd_stream_events_total");
    if (now > 0 && now == last) return true;
    last = now;
    std::this_thread::sleep_for(1s);
  }
  return false;
}

grpc::Status TimedSolve(GraspForceOptimizer::Stub* stub, const SolveRequest& request,
                        SolveResponse* response, double* seconds) {
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 20s);
  const auto start = Clock::now();
  const grpc::Status status = stub->Solve(&context, request, response);
  *seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return status;
}

TEST(GraspdSlowReaders, NonReadingClientsHoldNoSolverSlot) {
  // No solve budget in this file: its streams run long, or stall, on purpose
  // (a budget would end them first, at its own time, not the stall timeout).
  GraspdProcess server({"--workers=2", "--max-streams=16", "--live-view", "--stall-timeout=300",
                        "--max-solve-seconds=0"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  auto stub = GraspForceOptimizer::NewStub(
      grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
  std::vector<std::unique_ptr<IdleStream>> streams;
  std::vector<int> live;
  for (int i = 0; i < 4; ++i) {
    streams.push_back(OpenIdleStream(stub.get()));
    live.push_back(OpenIdleLiveReader(server.metrics_port()));
    ASSERT_GE(live.back(), 0);
  }
  ASSERT_TRUE(WaitUntilStreamsStall(server.metrics_port()));
  // All eight are still open (and blocked in their writes).
  EXPECT_EQ(MetricValue(HttpGet(server.metrics_port(), "/metrics"), "graspd_inflight_requests"),
            8.0);
  SolveRequest request = LoadRequest("paper_gravity_margin0.json");
  request.mutable_options()->set_cold_start(true);
  for (int i = 0; i < 5; ++i) {
    SolveResponse response;
    double seconds = 0;
    const grpc::Status status = TimedSolve(stub.get(), request, &response, &seconds);
    ASSERT_TRUE(status.ok()) << status.error_code() << ": " << status.error_message();
    EXPECT_EQ(response.status(), grasp::v1::OPTIMAL);
    // Usually a millisecond; generous for a shared machine. A Solve that
    // waited for a slot would wait until its 20 s deadline.
    EXPECT_LT(seconds, 5.0);
    std::cout << "Solve beside 8 stalled readers: " << seconds * 1e3 << " ms\n";
  }
  for (auto& s : streams) s->context.TryCancel();
  for (int fd : live) close(fd);
  EXPECT_EQ(server.Terminate(20.0), 0) << server.Log();
}

TEST(GraspdSlowReaders, AStalledReaderIsEndedAfterTheStallTimeout) {
  GraspdProcess server(
      {"--workers=1", "--live-view", "--stall-timeout=1", "--max-solve-seconds=0"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  auto stub = GraspForceOptimizer::NewStub(
      grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
  auto stream = OpenIdleStream(stub.get());
  const int fd = OpenIdleLiveReader(server.metrics_port());
  ASSERT_GE(fd, 0);
  // Both end on their own, and their threads and slots are free again.
  const auto until = Clock::now() + 60s;
  std::string metrics;
  while (Clock::now() < until) {
    metrics = HttpGet(server.metrics_port(), "/metrics");
    if (MetricValue(metrics, "graspd_inflight_requests") == 0.0 &&
        MetricValue(metrics, "graspd_stream_events_total") > 0) {
      break;
    }
    std::this_thread::sleep_for(200ms);
  }
  EXPECT_EQ(MetricValue(metrics, "graspd_inflight_requests"), 0.0) << server.Log();
  EXPECT_EQ(
      MetricValue(metrics, "graspd_requests_total{code=\"CANCELLED\",rpc=\"StreamIterations\"}"),
      1.0);
  EXPECT_EQ(MetricValue(metrics, "graspd_requests_total{code=\"CANCELLED\",rpc=\"LiveView\"}"),
            1.0);
  const std::string log = server.Log();
  EXPECT_NE(log.find("StreamIterations failed: code=CANCELLED"), std::string::npos) << log;
  EXPECT_NE(log.find("client took no data for 1 s (--stall-timeout)"), std::string::npos) << log;
  // The client is told as well (a cancelled call).
  stream->context.TryCancel();
  SolveEvent event;
  while (stream->reader->Read(&event)) {
  }
  EXPECT_FALSE(stream->reader->Finish().ok());
  close(fd);
  SolveResponse response;
  double seconds = 0;
  EXPECT_TRUE(
      TimedSolve(stub.get(), LoadRequest("paper_gravity_margin0.json"), &response, &seconds).ok());
  EXPECT_EQ(server.Terminate(20.0), 0) << server.Log();
}

// 200 long streams at once: graspd admits --max-streams of them and refuses
// the rest itself, with its own message (never gRPC's "Server Threadpool
// Exhausted"), and Solve keeps its own capacity.
TEST(GraspdAdmission, ManyStreamsCannotStarveSolve) {
  GraspdProcess server({"--workers=2", "--max-streams=8", "--max-inflight=8", "--stall-timeout=300",
                        "--max-solve-seconds=0"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  std::vector<std::unique_ptr<GraspForceOptimizer::Stub>> stubs;
  for (int c = 0; c < 4; ++c) {
    grpc::ChannelArguments args;
    args.SetInt("graspd.test_connection", c);  // one connection each
    stubs.push_back(GraspForceOptimizer::NewStub(
        grpc::CreateCustomChannel(server.address(), grpc::InsecureChannelCredentials(), args)));
  }
  std::vector<std::unique_ptr<IdleStream>> streams;
  for (int i = 0; i < 200; ++i) streams.push_back(OpenIdleStream(stubs[i % 4].get()));
  int admitted = 0, refused = 0;
  for (auto& s : streams) {
    SolveEvent event;
    if (s->reader->Read(&event)) {
      ++admitted;  // and read no further
      continue;
    }
    const grpc::Status status = s->reader->Finish();
    EXPECT_EQ(status.error_code(), grpc::RESOURCE_EXHAUSTED) << status.error_message();
    EXPECT_NE(status.error_message().find("--max-streams"), std::string::npos)
        << status.error_message();
    ++refused;
  }
  EXPECT_EQ(admitted, 8);
  EXPECT_EQ(refused, 192);
  // Unary calls, many at once, all answered.
  std::vector<std::thread> clients;
  std::atomic<int> ok{0};
  for (int t = 0; t < 8; ++t) {
    clients.emplace_back([&, t] {
      for (int i = 0; i < 5; ++i) {
        SolveResponse response;
        double seconds = 0;
        const grpc::Status status = TimedSolve(
            stubs[t % 4].get(), LoadRequest("paper_gravity_margin0.json"), &response, &seconds);
        if (status.ok()) {
          ++ok;
        } else {
          ADD_FAILURE() << status.error_code() << ": " << status.error_message();
        }
      }
    });
  }
  for (std::thread& t : clients) t.join();
  EXPECT_EQ(ok.load(), 40);
  EXPECT_EQ(server.Log().find("Threadpool"), std::string::npos);
  for (auto& s : streams) s->context.TryCancel();
  EXPECT_EQ(server.Terminate(20.0), 0) << server.Log();
}

// A burst of 200 slow unary calls at once: graspd admits --max-inflight and
// refuses the others itself; gRPC's pool never refuses first.
TEST(GraspdAdmission, ABurstIsRefusedByGraspdItself) {
  GraspdProcess server({"--workers=2", "--max-inflight=8", "--max-streams=8"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  auto channel = grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials());
  ASSERT_TRUE(channel->WaitForConnected(std::chrono::system_clock::now() + 20s));
  std::atomic<int> ready{0}, ok{0}, refused{0};
  std::vector<std::thread> clients;
  for (int t = 0; t < 200; ++t) {
    clients.emplace_back([&] {
      auto stub = GraspForceOptimizer::NewStub(channel);
      const SolveRequest request = LongFlow();
      ++ready;
      while (ready.load() < 200) std::this_thread::yield();  // all at once
      grpc::ClientContext context;
      context.set_deadline(std::chrono::system_clock::now() + 60s);
      SolveResponse response;
      const grpc::Status status = stub->Solve(&context, request, &response);
      if (status.ok()) {
        ++ok;
      } else if (status.error_code() == grpc::RESOURCE_EXHAUSTED &&
                 status.error_message().find("--max-inflight") != std::string::npos) {
        ++refused;
      } else {
        ADD_FAILURE() << status.error_code() << ": " << status.error_message();
      }
    });
  }
  for (std::thread& t : clients) t.join();
  EXPECT_GE(ok.load(), 8);
  EXPECT_EQ(ok.load() + refused.load(), 200);
  std::cout << "burst of 200: " << ok.load() << " served, " << refused.load()
            << " refused by graspd\n";
  EXPECT_EQ(server.Terminate(20.0), 0) << server.Log();
}

}  // namespace
}  // namespace graspd::testing
