// Drain under refused traffic: calls refused while draining are not work
// to wait for, so graspd exits as soon as its admitted calls are done.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <thread>

#include "grasp/v1/grasp.grpc.pb.h"
#include "graspd_process.h"
#include "requests.h"

namespace graspd::testing {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

TEST(GraspdDrainTraffic, RefusedCallsDoNotHoldTheDrain) {
  GraspdProcess server({"--drain-timeout=30"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  std::atomic<bool> stop{false};
  std::atomic<int> ok{0}, unavailable{0};
  // A call every 50 ms that keeps coming after it is refused.
  std::thread client([&] {
    auto stub = grasp::v1::GraspForceOptimizer::NewStub(
        grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
    const grasp::v1::SolveRequest request = LoadRequest("paper_gravity_margin0.json");
    for (int i = 0; i < 2000 && !stop; ++i) {
      grpc::ClientContext context;
      context.set_deadline(std::chrono::system_clock::now() + 5s);
      grasp::v1::SolveResponse response;
      const grpc::Status status = stub->Solve(&context, request, &response);
      (status.ok() ? ok : unavailable)++;
      std::this_thread::sleep_for(50ms);
    }
  });
  // Answered once before SIGTERM (a slow machine may take a while to connect).
  for (int i = 0; i < 3000 && ok.load() == 0; ++i) std::this_thread::sleep_for(10ms);
  const auto start = Clock::now();
  const int code = server.Terminate(60.0);
  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
  stop = true;
  client.join();
  EXPECT_EQ(code, 0) << server.Log();
  EXPECT_GT(ok.load(), 0);
  std::cout << "drain with a call every 50 ms and nothing in flight: " << seconds * 1e3 << " ms\n";
  // Required: at most about 1 s with nothing in flight (about 0.2 s here);
  // the old behaviour waited the whole --drain-timeout (30 s here). 5 s
  // allows for a loaded shared machine.
  EXPECT_LT(seconds, 5.0);
}

}  // namespace
}  // namespace graspd::testing
