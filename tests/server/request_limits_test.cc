// What graspd does with requests that are malformed, oversized or hostile:
// undecodable bodies, long grasp ids, ids that try to forge log lines, and
// a cache that must stay within its bounds.
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>

#include <chrono>
#include <thread>

#include "grasp/v1/grasp.grpc.pb.h"
#include "graspd_process.h"
#include "requests.h"

namespace graspd::testing {
namespace {

using namespace std::chrono_literals;
using grasp::v1::GraspForceOptimizer;
using grasp::v1::SolveRequest;
using grasp::v1::SolveResponse;

// Calls method with bytes as the request body, whatever they are, and
// reads every response; returns the call's status.
grpc::Status RawCall(const std::shared_ptr<grpc::Channel>& channel, const std::string& method,
                     const std::string& bytes) {
  grpc::GenericStub stub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 20s);
  grpc::CompletionQueue cq;
  void* tag = nullptr;
  bool ok = false;
  auto call = stub.PrepareCall(&context, method, &cq);
  call->StartCall(nullptr);
  cq.Next(&tag, &ok);
  grpc::Slice slice(bytes);
  call->Write(grpc::ByteBuffer(&slice, 1), nullptr);
  cq.Next(&tag, &ok);
  call->WritesDone(nullptr);
  cq.Next(&tag, &ok);
  grpc::ByteBuffer response;
  do {
    call->Read(&response, nullptr);
    cq.Next(&tag, &ok);
  } while (ok);
  grpc::Status status;
  call->Finish(&status, nullptr);
  cq.Next(&tag, &ok);
  cq.Shutdown();
  while (cq.Next(&tag, &ok)) {
  }
  return status;
}

class GraspdRequests : public ::testing::Test {
 protected:
  void Start(std::vector<std::string> flags = {}) {
    server_ = std::make_unique<GraspdProcess>(std::move(flags));
    std::string error;
    ASSERT_TRUE(server_->Start(&error)) << error;
    channel_ = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
    stub_ = GraspForceOptimizer::NewStub(channel_);
  }
  void TearDown() override {
    if (server_) EXPECT_EQ(server_->Terminate(20.0), 0) << server_->Log();
  }
  grpc::Status Solve(const SolveRequest& request, SolveResponse* response = nullptr) {
    SolveResponse ignored;
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + 20s);
    return stub_->Solve(&context, request, response != nullptr ? response : &ignored);
  }
  std::string Metrics() { return HttpGet(server_->metrics_port(), "/metrics"); }

  std::unique_ptr<GraspdProcess> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<GraspForceOptimizer::Stub> stub_;
};

// One valid but huge request (a million flow steps) must not hold a
// solver for as long as it asks: past --max-solve-seconds the solve is
// stopped and the call fails naming the flag; the next call is answered.
TEST_F(GraspdRequests, ASolvePastTheBudgetIsStoppedNamingTheFlag) {
  Start({"--max-solve-seconds", "0.05"});
  SolveResponse response;
  const grpc::Status status = Solve(LongFlow(), &response);
  EXPECT_EQ(status.error_code(), grpc::RESOURCE_EXHAUSTED) << status.error_message();
  EXPECT_NE(status.error_message().find("--max-solve-seconds"), std::string::npos)
      << status.error_message();
  EXPECT_TRUE(Solve(LoadRequest("paper_gravity_margin0.json")).ok());
  EXPECT_EQ(MetricValue(Metrics(), "graspd_requests_total{code=\"RESOURCE_EXHAUSTED\",rpc=\"Solve\"}"),
            1)
      << Metrics();
}

TEST_F(GraspdRequests, UndecodableBodiesAreInvalidArgument) {
  Start();
  // An impossible tag, and a length-delimited field cut short.
  for (const std::string bytes : {std::string("\xff\xff\xff\xff\xff", 5), std::string("\x0a\x05"
                                                                                      "ab")}) {
    for (const char* method : {"/grasp.v1.GraspForceOptimizer/Solve",
                               "/grasp.v1.GraspForceOptimizer/StreamIterations"}) {
      const grpc::Status status = RawCall(channel_, method, bytes);
      EXPECT_EQ(status.error_code(), grpc::INVALID_ARGUMENT) << method;
      EXPECT_EQ(status.error_message(), "request does not parse as grasp.v1.SolveRequest")
          << method;
    }
  }
  // A well-formed body through the same path is served.
  std::string good;
  ASSERT_TRUE(LoadRequest("paper_gravity_margin0.json").SerializeToString(&good));
  EXPECT_TRUE(RawCall(channel_, "/grasp.v1.GraspForceOptimizer/Solve", good).ok());
  EXPECT_GE(
      MetricValue(Metrics(), "graspd_requests_total{code=\"INVALID_ARGUMENT\",rpc=\"Solve\"}"),
      2.0);
}

TEST_F(GraspdRequests, GraspIdsAreLimitedTo256Bytes) {
  Start();
  SolveRequest request = LoadRequest("paper_gravity_margin0.json");
  request.mutable_grasp()->set_id(std::string(256, 'a'));
  EXPECT_TRUE(Solve(request).ok());
  for (const size_t size : {size_t{257}, size_t{1} << 20}) {
    request.mutable_grasp()->set_id(std::string(size, 'b'));
    const grpc::Status status = Solve(request);
    EXPECT_EQ(status.error_code(), grpc::INVALID_ARGUMENT);
    EXPECT_EQ(status.error_message(),
              "grasp.id is " + std::to_string(size) + " bytes; this server accepts at most 256");
  }
}

TEST_F(GraspdRequests, CacheStaysWithinItsByteBound) {
  Start({"--cache-capacity=100000", "--cache-max-bytes=65536"});
  SolveRequest request = LoadRequest("paper_gravity_margin0.json");
  for (int i = 0; i < 300; ++i) {
    std::string id = "grasp-" + std::to_string(i) + "-";
    id.resize(256, 'x');
    request.mutable_grasp()->set_id(id);
    ASSERT_TRUE(Solve(request).ok());
  }
  const std::string metrics = Metrics();
  const double bytes = MetricValue(metrics, "graspd_cache_bytes");
  const double entries = MetricValue(metrics, "graspd_cache_entries");
  EXPECT_GT(bytes, 60000.0);
  EXPECT_LE(bytes, 65536.0);
  EXPECT_GT(entries, 10.0);
  EXPECT_LT(entries, 300.0);
  std::cout << "300 ids of 256 bytes: " << entries << " entries, " << bytes << " bytes\n";
}

TEST_F(GraspdRequests, CacheGaugeFollowsExpiryAndStaleEntries) {
  Start({"--cache-ttl=1"});
  SolveRequest request = LoadRequest("paper_gravity_margin20.json");
  request.mutable_grasp()->set_id("expiring");
  ASSERT_TRUE(Solve(request).ok());
  EXPECT_EQ(MetricValue(Metrics(), "graspd_cache_entries"), 1.0);
  // Expired entries leave without another request touching them.
  std::this_thread::sleep_for(2500ms);
  EXPECT_EQ(MetricValue(Metrics(), "graspd_cache_entries"), 0.0);
  EXPECT_EQ(MetricValue(Metrics(), "graspd_cache_bytes"), 0.0);
  // A failed solve on a changed grasp drops the stale entry and stores
  // nothing: the gauge says so.
  ASSERT_TRUE(Solve(request).ok());
  request.mutable_options()->set_initial_margin(0.99);  // MARGIN_UNREACHABLE
  request.mutable_grasp()->mutable_contacts(0)->mutable_position()->set_x(1.0);
  EXPECT_EQ(Solve(request).error_code(), grpc::FAILED_PRECONDITION);
  EXPECT_EQ(MetricValue(Metrics(), "graspd_cache_entries"), 0.0);
}

TEST_F(GraspdRequests, ClientStringsCannotForgeOrFloodTheLog) {
  Start();
  SolveRequest request = LoadRequest("paper_gravity_margin0.json");
  request.mutable_grasp()->mutable_contacts(2)->set_friction(-1);  // fails: logged
  request.mutable_grasp()->set_id("evil\n2026-01-01T00:00:00.000+00:00 error graspd: forged");
  EXPECT_EQ(Solve(request).error_code(), grpc::INVALID_ARGUMENT);
  const size_t before = server_->Log().size();
  request.mutable_grasp()->set_id(std::string(1 << 20, 'x'));
  for (int i = 0; i < 20; ++i) EXPECT_EQ(Solve(request).error_code(), grpc::INVALID_ARGUMENT);
  const std::string log = server_->Log();
  EXPECT_NE(log.find("grasp_id=\"evil\\x0a2026-01-01"), std::string::npos) << log;
  EXPECT_EQ(log.find("\n2026-01-01T00:00:00.000+00:00 error graspd: forged"), std::string::npos);
  // 20 refusals of 1 MiB ids: a short line each.
  EXPECT_LT(log.size() - before, 20u * 600u) << log.substr(before, 2000);
  EXPECT_NE(log.find("... (1048576 bytes)"), std::string::npos);
}

TEST_F(GraspdRequests, FailedCallsAreLoggedAtMostTwentyASecondAndTheRestCounted) {
  Start();
  SolveRequest request = LoadRequest("paper_gravity_margin0.json");
  request.mutable_grasp()->mutable_contacts(2)->set_friction(-1);  // fails: logged
  const auto count = [](const std::string& log, const std::string& what) {
    size_t n = 0;
    for (size_t at = log.find(what); at != std::string::npos; at = log.find(what, at + 1)) ++n;
    return n;
  };
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < 100; ++i) EXPECT_EQ(Solve(request).error_code(), grpc::INVALID_ARGUMENT);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::this_thread::sleep_for(1100ms);
  EXPECT_EQ(Solve(request).error_code(), grpc::INVALID_ARGUMENT);
  const std::string log = server_->Log();
  const size_t lines = count(log, "Solve failed: code=INVALID_ARGUMENT");
  // 20 in each second begun (the 100 calls took `seconds`), and the last.
  EXPECT_LE(lines, 20u * (static_cast<size_t>(seconds) + 1) + 1) << log;
  EXPECT_GE(lines, 21u) << log;
  if (seconds < 1.0) {
    EXPECT_NE(log.find("80 failed calls not logged (more than 20 a second)"), std::string::npos)
        << log;
  } else {
    EXPECT_NE(log.find("failed calls not logged (more than 20 a second)"), std::string::npos)
        << log;
  }
  EXPECT_GE(
      MetricValue(Metrics(), "graspd_requests_total{code=\"INVALID_ARGUMENT\",rpc=\"Solve\"}"),
      101.0);  // counted all the same
}

}  // namespace
}  // namespace graspd::testing
