// Warm starts across callers: one caller's answer must never change
// another's. Methods whose answer is defined by their start (a bounded
// gradient flow, the initial values) are never warm-started, and a warm
// start never makes a Newton answer worse.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>

#include "grasp/v1/grasp.grpc.pb.h"
#include "graspd_process.h"
#include "requests.h"
#include "shared_graspd.h"

namespace graspd::testing {
namespace {

using namespace std::chrono_literals;
using grasp::v1::SolveRequest;
using grasp::v1::SolveResponse;

class GraspdWarmStartPolicy : public SharedGraspdTest {
 protected:
  SolveResponse Solve(const SolveRequest& request) {
    SolveResponse response;
    const grpc::Status status = SharedGraspdTest::Solve(request, &response);
    EXPECT_TRUE(status.ok()) << status.error_message();
    return response;
  }
  // Another caller under the same id, with a wrench 100 times larger: its
  // answer lands in the cache.
  void Poison(const SolveRequest& request) {
    SolveRequest other = request;
    other.mutable_options()->set_method(grasp::v1::NEWTON);
    other.mutable_options()->clear_max_iterations();
    auto* force = other.mutable_wrench()->mutable_force();
    force->set_x(force->x() * 100 + 1);
    force->set_y(force->y() * 100 + 1);
    force->set_z(force->z() * 100);
    Solve(other);
  }
};

TEST_F(GraspdWarmStartPolicy, GradientFlowAndInitialOnlyAreNeverWarmStarted) {
  for (const auto method : {grasp::v1::GRADIENT_FLOW, grasp::v1::INITIAL_ONLY}) {
    SolveRequest request = LoadRequest("paper_gravity_margin20.json");
    request.mutable_grasp()->set_id("shared-" + std::to_string(method));
    request.mutable_options()->set_method(method);
    request.mutable_options()->set_max_iterations(50);
    const SolveResponse alone = Solve(request);
    Poison(request);
    const SolveResponse after = Solve(request);
    EXPECT_FALSE(after.warm_started()) << method;
    EXPECT_EQ(after.cost(), alone.cost()) << method;
    ASSERT_EQ(after.forces_size(), alone.forces_size());
    for (int i = 0; i < alone.forces_size(); ++i) {
      EXPECT_EQ(after.forces(i).normal(), alone.forces(i).normal()) << method;
    }
  }
}

// The README's promise: whatever is in the cache, a warm-started answer is
// at least as good as the cold one, also when the iterations are few.
TEST_F(GraspdWarmStartPolicy, AWarmStartNeverMakesAnAnswerWorse) {
  const auto warm_starts = [] {
    const std::string text = HttpGet(server_->metrics_port(), "/metrics");
    return std::pair(MetricValue(text, "graspd_warm_starts_total{result=\"hit\"}"),
                     MetricValue(text, "graspd_warm_starts_total{result=\"rejected\"}"));
  };
  const auto before = warm_starts();
  for (const char* name : {"paper_gravity_margin20.json", "paper_wrench_margin20.json"}) {
    for (int max_iterations : {1, 2, 3, 5, 8, 13, 0}) {
      SolveRequest request = LoadRequest(name);
      request.mutable_grasp()->set_id(std::string("never-worse-") + name);
      request.mutable_options()->set_method(grasp::v1::NEWTON);
      if (max_iterations > 0) request.mutable_options()->set_max_iterations(max_iterations);
      SolveRequest cold_request = request;
      cold_request.mutable_options()->set_cold_start(true);
      const SolveResponse cold = Solve(cold_request);
      Poison(request);
      const SolveResponse warm = Solve(request);
      const std::string where =
          std::string(name) + " max_iterations " + std::to_string(max_iterations);
      if (cold.status() == grasp::v1::OPTIMAL) {
        EXPECT_EQ(warm.status(), grasp::v1::OPTIMAL) << where;
      }
      if (warm.status() == grasp::v1::ITERATION_LIMIT) {
        // Solved again cold: exactly the cold answer.
        EXPECT_FALSE(warm.warm_started()) << where;
        ASSERT_EQ(warm.forces_size(), cold.forces_size());
        for (int i = 0; i < cold.forces_size(); ++i) {
          EXPECT_EQ(warm.forces(i).normal(), cold.forces(i).normal()) << where;
        }
      }
      EXPECT_LE(warm.cost(), cold.cost() + 1e-9 * std::max(1.0, std::abs(cold.cost()))) << where;
      EXPECT_GE(warm.min_margin(), cold.min_margin() - 1e-9) << where;
    }
  }
  // The poisoned starts were tried: used, or given up for a cold solve.
  const auto after = warm_starts();
  std::cout << "warm starts used " << after.first - before.first << ", given up "
            << after.second - before.second << "\n";
  EXPECT_GT(after.first - before.first + after.second - before.second, 0.0);
}

// A warm start the core accepts (the previous answer for a slightly
// different wrench), with too few iterations to finish from it: the answer
// is the cold solve's, not the warm attempt's.
TEST_F(GraspdWarmStartPolicy, AWarmNewtonAtItsIterationLimitIsSolvedAgainCold) {
  SolveRequest first = LoadRequest("paper_wrench_margin20.json");
  first.mutable_grasp()->set_id("solved-again-cold");
  first.mutable_options()->set_method(grasp::v1::NEWTON);
  SolveRequest next = first;
  next.mutable_wrench()->mutable_force()->set_x(-1.05);
  // With iterations enough, this warm start is used.
  Solve(first);
  EXPECT_TRUE(Solve(next).warm_started());
  for (int max_iterations : {1, 2, 3}) {
    Solve(first);  // what the cache holds
    SolveRequest limited = next;
    limited.mutable_options()->set_max_iterations(max_iterations);
    SolveRequest cold_request = limited;
    cold_request.mutable_options()->set_cold_start(true);
    const SolveResponse cold = Solve(cold_request);
    const SolveResponse warm = Solve(limited);
    ASSERT_EQ(cold.status(), grasp::v1::ITERATION_LIMIT) << max_iterations;
    EXPECT_EQ(warm.status(), grasp::v1::ITERATION_LIMIT) << max_iterations;
    EXPECT_FALSE(warm.warm_started()) << max_iterations;
    EXPECT_EQ(warm.cost(), cold.cost()) << max_iterations;
    ASSERT_EQ(warm.forces_size(), cold.forces_size());
    for (int i = 0; i < cold.forces_size(); ++i) {
      EXPECT_EQ(warm.forces(i).normal(), cold.forces(i).normal()) << max_iterations;
      EXPECT_EQ(warm.forces(i).tangent(), cold.forces(i).tangent()) << max_iterations;
    }
  }
}

}  // namespace
}  // namespace graspd::testing
