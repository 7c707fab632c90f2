// A test fixture with one graspd for a whole test suite (started once,
// drained at the end), and a stub on it for every test.
#pragma once

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <memory>
#include <string>

#include "grasp/v1/grasp.grpc.pb.h"
#include "graspd_process.h"

namespace graspd::testing {

class SharedGraspdTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    server_ = new GraspdProcess();
    std::string error;
    ASSERT_TRUE(server_->Start(&error)) << error;
  }
  static void TearDownTestSuite() {
    if (server_ != nullptr) EXPECT_EQ(server_->Terminate(10.0), 0) << server_->Log();
    delete server_;
    server_ = nullptr;
  }
  void SetUp() override {
    ASSERT_NE(server_, nullptr);
    channel_ = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
    stub_ = grasp::v1::GraspForceOptimizer::NewStub(channel_);
  }
  void TearDown() override { EXPECT_TRUE(server_->Running()) << "graspd died: " << server_->Log(); }

  grpc::Status Solve(const grasp::v1::SolveRequest& request, grasp::v1::SolveResponse* response,
                     double timeout = 10.0) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() +
                         std::chrono::milliseconds(static_cast<int>(timeout * 1000)));
    return stub_->Solve(&context, request, response);
  }

  std::string Metrics() { return HttpGet(server_->metrics_port(), "/metrics"); }

  inline static GraspdProcess* server_ = nullptr;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<grasp::v1::GraspForceOptimizer::Stub> stub_;
};

}  // namespace graspd::testing
