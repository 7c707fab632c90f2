// Solve on gRPC's callback API: short solves answered on the callback
// thread, the others on graspd's solver pool; Health/Check is never held
// by a long solve, and a pooled call is cancelled and drained as any call.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <thread>
#include <vector>

#include "grasp/v1/grasp.grpc.pb.h"
#include "graspd_process.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "requests.h"
#include "shared_graspd.h"

namespace graspd::testing {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using grasp::v1::SolveRequest;
using grasp::v1::SolveResponse;

constexpr char kOnCallback[] = "graspd_unary_solves_total{thread=\"callback\"}";
constexpr char kOnPool[] = "graspd_unary_solves_total{thread=\"pool\"}";

grpc::Status SolveOn(const std::string& address, const SolveRequest& request,
                     SolveResponse* response, grpc::ClientContext* context = nullptr) {
  auto stub = grasp::v1::GraspForceOptimizer::NewStub(
      grpc::CreateChannel(address, grpc::InsecureChannelCredentials()));
  grpc::ClientContext own;
  if (context == nullptr) {
    context = &own;
    context->set_deadline(std::chrono::system_clock::now() + 60s);
  }
  return stub->Solve(context, request, response);
}

using CallbackSolveTest = SharedGraspdTest;

TEST_F(CallbackSolveTest, ShortSolvesStayOnTheCallbackThreadOthersGoToThePool) {
  SolveRequest paper = LoadRequest("paper_wrench_margin20.json");
  paper.mutable_options()->set_cold_start(true);
  const std::string before = Metrics();
  SolveResponse inline_answer;
  ASSERT_TRUE(Solve(paper, &inline_answer).ok());
  std::string now = Metrics();
  EXPECT_EQ(MetricValue(now, kOnCallback), MetricValue(before, kOnCallback) + 1);
  EXPECT_EQ(MetricValue(now, kOnPool), MetricValue(before, kOnPool));

  // The same solve with an explicit iteration cap goes to the pool, and
  // gets the same answer.
  SolveRequest capped = paper;
  capped.mutable_options()->set_max_iterations(100);
  SolveResponse pooled;
  ASSERT_TRUE(Solve(capped, &pooled).ok());
  EXPECT_EQ(pooled.status(), inline_answer.status());
  EXPECT_EQ(pooled.iterations(), inline_answer.iterations());
  ASSERT_EQ(pooled.forces_size(), inline_answer.forces_size());
  for (int i = 0; i < pooled.forces_size(); ++i) {
    EXPECT_EQ(pooled.forces(i).SerializeAsString(), inline_answer.forces(i).SerializeAsString());
  }
  // A quality (up to a second solve) goes to the pool too.
  SolveRequest quality = paper;
  quality.mutable_options()->set_report_quality(true);
  SolveResponse with_quality;
  ASSERT_TRUE(Solve(quality, &with_quality).ok());
  EXPECT_TRUE(with_quality.has_quality());
  // (A pooled call is counted after it is queued, so a worker can answer it
  // before the count moves.)
  EXPECT_EQ(MetricOnceItReads(server_->metrics_port(), kOnPool, MetricValue(before, kOnPool) + 2),
            MetricValue(before, kOnPool) + 2);
  now = Metrics();
  EXPECT_EQ(MetricValue(now, kOnCallback), MetricValue(before, kOnCallback) + 1);
}

// A Solve's request is parsed into an arena that starts in a 4 KiB block of
// its call; a bigger one takes more blocks and is answered all the same.
TEST_F(CallbackSolveTest, ARequestBiggerThanTheFirstArenaBlockIsAnswered) {
  SolveRequest big = LoadRequest("paper_wrench_margin20.json");
  big.mutable_grasp()->set_id("big-" + std::string(200, 'x'));
  const int k = big.grasp().contacts_size();
  for (int c = 1; c < 16; ++c) {
    for (int i = 0; i < k; ++i) *big.mutable_grasp()->add_contacts() = big.grasp().contacts(i);
  }
  ASSERT_GT(big.ByteSizeLong(), 4096u);
  SolveResponse response;
  const grpc::Status status = Solve(big, &response);
  ASSERT_TRUE(status.ok()) << status.error_code() << ": " << status.error_message();
  EXPECT_EQ(response.grasp_id(), big.grasp().id());
  EXPECT_EQ(response.forces_size(), big.grasp().contacts_size());
}

// gRPC's callback threads serve Health/Check too: with both workers busy
// in long solves (about two seconds each), a Check is answered at once.
// (Two workers: gRPC 1.51 has two callback threads here, which two long
// solves run on them would both hold.)
TEST(GraspdCallbackSolve, HealthIsAnsweredWhileLongSolvesHoldTheWorkers) {
  GraspdProcess server({"--workers=2", "--max-inflight=8"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  // Connected and answered once before the solves, so that the timed
  // checks below measure only waiting for a thread.
  auto channel = grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials());
  ASSERT_TRUE(channel->WaitForConnected(std::chrono::system_clock::now() + 30s));
  auto health = grpc::health::v1::Health::NewStub(channel);
  {
    grpc::ClientContext context;
    grpc::health::v1::HealthCheckRequest request;
    grpc::health::v1::HealthCheckResponse response;
    ASSERT_TRUE(health->Check(&context, request, &response).ok());
  }
  std::atomic<int> solved{0};
  std::vector<std::thread> solvers;
  for (int i = 0; i < 4; ++i) {
    solvers.emplace_back([&] {
      SolveResponse response;
      const grpc::Status s = SolveOn(server.address(), LongFlow(10), &response);
      EXPECT_TRUE(s.ok()) << s.error_message();
      if (s.ok()) ++solved;
    });
  }
  EXPECT_EQ(MetricOnceItReads(server.metrics_port(), "graspd_admitted_calls{pool=\"unary\"}", 4.0),
            4.0);
  Clock::duration slowest{};
  int checks = 0;
  for (; checks < 20 && solved.load() == 0; ++checks) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + 10s);
    grpc::health::v1::HealthCheckRequest request;
    grpc::health::v1::HealthCheckResponse response;
    const auto start = Clock::now();
    ASSERT_TRUE(health->Check(&context, request, &response).ok());
    slowest = std::max(slowest, Clock::now() - start);
    EXPECT_EQ(response.status(), grpc::health::v1::HealthCheckResponse::SERVING);
    std::this_thread::sleep_for(20ms);
  }
  for (std::thread& t : solvers) t.join();
  EXPECT_EQ(solved.load(), 4);
  EXPECT_GE(checks, 5) << "the solves ended before the checks: make them longer";
  // A Check held behind a solve would take most of two seconds; 600 ms
  // allows for a loaded shared machine.
  EXPECT_LT(slowest, 600ms) << std::chrono::duration<double>(slowest).count() << " s";
  const std::string metrics = HttpGet(server.metrics_port(), "/metrics");
  EXPECT_EQ(MetricValue(metrics, kOnPool), 4);
  EXPECT_EQ(server.Terminate(10.0), 0);
}

// A pooled call cancelled by its client stops computing: the one worker is
// free for the next call long before the cancelled solve would have ended.
TEST(GraspdCallbackSolve, CancellingAPooledSolveFreesTheWorker) {
  GraspdProcess server({"--workers=1"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 60s);
  grpc::Status cancelled;
  std::thread solver([&] {
    SolveResponse response;
    cancelled = SolveOn(server.address(), LongFlow(50), &response, &context);  // ~10 s
  });
  std::this_thread::sleep_for(300ms);
  const auto start = Clock::now();
  context.TryCancel();
  solver.join();
  EXPECT_EQ(cancelled.error_code(), grpc::CANCELLED);
  SolveResponse response;
  // Through the pool as well (a quality), so it needs the worker.
  SolveRequest next = LoadRequest("paper_wrench_margin20.json");
  next.mutable_options()->set_report_quality(true);
  EXPECT_TRUE(SolveOn(server.address(), next, &response).ok());
  EXPECT_LT(Clock::now() - start, 3s);
  EXPECT_EQ(server.Terminate(10.0), 0);
}

// A batch's items queue behind other calls' work one at a time: a Solve
// that comes while a long batch holds the one worker is answered after the
// item being solved, not after the batch.
TEST(GraspdCallbackSolve, ASolveIsAnsweredBetweenABatchsItems) {
  GraspdProcess server({"--workers=1"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  grasp::v1::SolveBatchRequest batch;
  for (int i = 0; i < 10; ++i) *batch.add_requests() = LongFlow();  // ~0.2 s each
  grasp::v1::SolveBatchResponse batch_response;
  grpc::Status batch_status;
  Clock::time_point batch_end;
  std::thread batcher([&] {
    auto stub = grasp::v1::GraspForceOptimizer::NewStub(
        grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + 60s);
    batch_status = stub->SolveBatch(&context, batch, &batch_response);
    batch_end = Clock::now();
  });
  std::this_thread::sleep_for(300ms);
  SolveResponse response;
  EXPECT_TRUE(SolveOn(server.address(), LoadRequest("paper_wrench_margin20.json"), &response).ok());
  const Clock::time_point solve_end = Clock::now();
  batcher.join();
  ASSERT_TRUE(batch_status.ok()) << batch_status.error_message();
  EXPECT_EQ(batch_response.responses_size(), 10);
  // The batch had most of its ~2 s left when the Solve was answered.
  EXPECT_LT(solve_end, batch_end - 500ms);
  EXPECT_EQ(server.Terminate(10.0), 0);
}

// SIGTERM with a pooled call computing: the call finishes with its answer
// and graspd then exits 0.
TEST(GraspdCallbackSolve, DrainLetsAPooledSolveFinish) {
  GraspdProcess server({"--workers=1", "--drain-timeout=30"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  grpc::Status status;
  SolveResponse response;
  std::thread solver([&] { status = SolveOn(server.address(), LongFlow(5), &response); });  // ~1 s
  // Admitted before SIGTERM (a call that arrives after it is refused).
  EXPECT_EQ(MetricOnceItReads(server.metrics_port(), "graspd_admitted_calls{pool=\"unary\"}", 1.0),
            1.0);
  const int code = server.Terminate(30.0);
  solver.join();
  EXPECT_TRUE(status.ok()) << status.error_code() << ": " << status.error_message();
  EXPECT_EQ(response.iterations(), 1000000);
  EXPECT_EQ(code, 0) << server.Log();
  // The drain began with the solve in flight (not after it ended).
  EXPECT_NE(server.Log().find("draining (1 in flight"), std::string::npos) << server.Log();
  EXPECT_NE(server.Log().find("drained; exiting"), std::string::npos);
}

}  // namespace
}  // namespace graspd::testing
