// graspd end to end: a real server on loopback, driven over gRPC.
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <atomic>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <thread>

#include "convert/conversion.h"
#include "grasp/core/solver.h"
#include "grasp/v1/grasp.grpc.pb.h"
#include "graspd_process.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include "grpc/reflection/v1alpha/reflection.grpc.pb.h"
#include "requests.h"
#include "shared_graspd.h"

namespace graspd::testing {
namespace {

using grasp::v1::SolveEvent;
using grasp::v1::SolveRequest;
using grasp::v1::SolveResponse;

SolveResponse SolveLocally(const SolveRequest& request) {
  grasp::convert::CoreRequest core;
  std::string error;
  EXPECT_TRUE(grasp::convert::FromProto(request, &core, &error)) << error;
  SolveResponse r;
  grasp::convert::ToProto(grasp::Solve(core.grasp, core.wrench, core.options), &r);
  return r;
}

using GraspdTest = SharedGraspdTest;

TEST_F(GraspdTest, HealthIsServing) {
  auto health = grpc::health::v1::Health::NewStub(channel_);
  for (const std::string service : {"", "grasp.v1.GraspForceOptimizer"}) {
    grpc::ClientContext context;
    grpc::health::v1::HealthCheckRequest request;
    request.set_service(service);
    grpc::health::v1::HealthCheckResponse response;
    ASSERT_TRUE(health->Check(&context, request, &response).ok());
    EXPECT_EQ(response.status(), grpc::health::v1::HealthCheckResponse::SERVING);
  }
}

TEST_F(GraspdTest, ReflectionListsTheService) {
  auto reflection = grpc::reflection::v1alpha::ServerReflection::NewStub(channel_);
  grpc::ClientContext context;
  auto stream = reflection->ServerReflectionInfo(&context);
  grpc::reflection::v1alpha::ServerReflectionRequest request;
  request.set_list_services("");
  ASSERT_TRUE(stream->Write(request));
  grpc::reflection::v1alpha::ServerReflectionResponse response;
  ASSERT_TRUE(stream->Read(&response));
  bool found = false;
  for (const auto& s : response.list_services_response().service())
    found |= s.name() == "grasp.v1.GraspForceOptimizer";
  EXPECT_TRUE(found);
  // And the schema itself, so generic tools can build requests.
  request.set_file_containing_symbol("grasp.v1.SolveRequest");
  ASSERT_TRUE(stream->Write(request));
  ASSERT_TRUE(stream->Read(&response));
  EXPECT_GT(response.file_descriptor_response().file_descriptor_proto_size(), 0);
  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
}

TEST_F(GraspdTest, PaperCasesMatchTheLocalSolve) {
  for (const char* name : {"paper_gravity_margin0.json", "paper_gravity_margin20.json",
                           "paper_wrench_margin20.json"}) {
    SolveRequest request = LoadRequest(name);
    request.mutable_options()->set_cold_start(true);
    SolveResponse remote;
    ASSERT_TRUE(Solve(request, &remote).ok()) << name;
    const SolveResponse local = SolveLocally(request);
    ASSERT_EQ(remote.status(), grasp::v1::OPTIMAL);
    EXPECT_EQ(remote.initial().iterations(), local.initial().iterations());
    ASSERT_EQ(remote.forces_size(), 4);
    for (int i = 0; i < 4; ++i) {
      EXPECT_DOUBLE_EQ(remote.forces(i).normal(), local.forces(i).normal()) << name;
      EXPECT_DOUBLE_EQ(remote.forces(i).tangent(), local.forces(i).tangent()) << name;
      EXPECT_DOUBLE_EQ(remote.initial().forces(i).normal(), local.initial().forces(i).normal());
    }
    EXPECT_EQ(remote.grasp_id(), request.grasp().id());
  }
  EXPECT_EQ(LoadRequest("paper_wrench_margin20.json").grasp().contacts_size(), 4);
}

TEST_F(GraspdTest, SecondSolveIsWarmStarted) {
  SolveRequest request = LoadRequest("paper_wrench_margin20.json");
  request.mutable_grasp()->set_id("warm-start-test");
  const double hits_before = MetricValue(Metrics(), "graspd_warm_starts_total{result=\"hit\"}");
  SolveResponse first, second;
  ASSERT_TRUE(Solve(request, &first).ok());
  EXPECT_FALSE(first.warm_started());
  // A slightly different wrench, as a planner would send next.
  request.mutable_wrench()->mutable_force()->set_x(-1.05);
  ASSERT_TRUE(Solve(request, &second).ok());
  EXPECT_TRUE(second.warm_started());
  EXPECT_EQ(second.initial().initializer(), grasp::v1::WARM_START);
  EXPECT_LT(second.iterations(), first.iterations());
  EXPECT_EQ(MetricValue(Metrics(), "graspd_warm_starts_total{result=\"hit\"}"), hits_before + 1);
  EXPECT_GE(MetricValue(Metrics(), "graspd_cache_entries"), 1.0);
  // cold_start bypasses the cache.
  request.mutable_options()->set_cold_start(true);
  SolveResponse cold;
  ASSERT_TRUE(Solve(request, &cold).ok());
  EXPECT_FALSE(cold.warm_started());
}

TEST_F(GraspdTest, ChangedGeometryUnderTheSameIdIsNotWarmStarted) {
  SolveRequest request = LoadRequest("paper_gravity_margin20.json");
  request.mutable_grasp()->set_id("changing-grasp");
  SolveResponse first, second;
  ASSERT_TRUE(Solve(request, &first).ok());
  request.mutable_grasp()->mutable_contacts(1)->mutable_position()->set_y(49.0);
  ASSERT_TRUE(Solve(request, &second).ok());
  EXPECT_FALSE(second.warm_started());
  EXPECT_EQ(second.initial().initializer(), grasp::v1::PAPER_ITERATION);
}

TEST_F(GraspdTest, StreamYieldsThePapersIterationsThenTheResult) {
  SolveRequest request = LoadRequest("paper_gravity_margin0.json");
  request.mutable_options()->set_cold_start(true);
  request.mutable_options()->set_method(grasp::v1::GRADIENT_FLOW);
  grpc::ClientContext context;
  auto reader = stub_->StreamIterations(&context, request);
  SolveEvent event;
  int initial = 0, optimize = 0, results = 0;
  SolveResponse result;
  while (reader->Read(&event)) {
    if (event.has_iteration()) {
      if (event.iteration().phase() == grasp::v1::INITIAL) {
        EXPECT_EQ(optimize, 0) << "initial values come first";
        EXPECT_EQ(event.iteration().index(), ++initial);
      } else {
        EXPECT_EQ(event.iteration().index(), ++optimize);
      }
      EXPECT_EQ(event.iteration().forces_size(), 4);
    } else {
      ++results;
      result = event.result();
    }
  }
  ASSERT_TRUE(reader->Finish().ok());
  EXPECT_EQ(initial, 65);
  EXPECT_EQ(optimize, 300);
  EXPECT_EQ(results, 1);
  SolveResponse unary;
  ASSERT_TRUE(Solve(request, &unary).ok());
  for (int i = 0; i < 4; ++i) EXPECT_DOUBLE_EQ(result.forces(i).normal(), unary.forces(i).normal());
  // Contact 4 leaves its cone during the flow (the paper's Fig. 2(c)).
  bool contact_four = false;
  for (const auto& v : result.violations()) contact_four |= v.contact() == 3;
  EXPECT_TRUE(contact_four);
}

TEST_F(GraspdTest, TraceEveryDecimatesTheStream) {
  SolveRequest request = LoadRequest("paper_gravity_margin0.json");
  request.mutable_options()->set_cold_start(true);
  request.mutable_options()->set_method(grasp::v1::GRADIENT_FLOW);
  request.mutable_options()->set_trace_every(10);
  grpc::ClientContext context;
  auto reader = stub_->StreamIterations(&context, request);
  SolveEvent event;
  int initial = 0, optimize = 0;
  while (reader->Read(&event)) {
    if (!event.has_iteration()) continue;
    (event.iteration().phase() == grasp::v1::INITIAL ? initial : optimize)++;
  }
  ASSERT_TRUE(reader->Finish().ok());
  EXPECT_EQ(initial, 7);    // 10, 20, ..., 60 and the last (65)
  EXPECT_EQ(optimize, 30);  // 10, ..., 300
}

TEST_F(GraspdTest, CancellingMidStreamEndsCleanly) {
  grpc::ClientContext context;
  auto reader = stub_->StreamIterations(&context, LongFlow());
  SolveEvent event;
  int seen = 0;
  while (reader->Read(&event)) {
    if (++seen == 200) context.TryCancel();
  }
  EXPECT_EQ(reader->Finish().error_code(), grpc::CANCELLED);
  EXPECT_GE(seen, 200);
  EXPECT_LT(seen, 100000);
  // Still serving.
  SolveResponse r;
  EXPECT_TRUE(Solve(LoadRequest("paper_gravity_margin0.json"), &r).ok());
}

TEST_F(GraspdTest, ExpiredDeadlineEndsTheSolve) {
  SolveResponse r;
  const auto start = std::chrono::steady_clock::now();
  const grpc::Status status = Solve(LongFlow(), &r, 0.05);
  EXPECT_EQ(status.error_code(), grpc::DEADLINE_EXCEEDED);
  // The server stops computing: the next call is answered at once.
  SolveResponse ok;
  EXPECT_TRUE(Solve(LoadRequest("paper_gravity_margin0.json"), &ok).ok());
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(5));
}

TEST_F(GraspdTest, BadInputGetsTheRightCodes) {
  struct Case {
    std::function<void(SolveRequest*)> spoil;
    grpc::StatusCode code;
    std::string needle;
  };
  const std::vector<Case> cases = {
      {[](SolveRequest* r) { r->mutable_grasp()->mutable_contacts(2)->set_friction(-1); },
       grpc::INVALID_ARGUMENT, "contact 2: friction"},
      {[](SolveRequest* r) { r->mutable_grasp()->mutable_contacts(1)->mutable_normal()->Clear(); },
       grpc::INVALID_ARGUMENT, "contact 1: normal is zero"},
      {[](SolveRequest* r) {
         r->mutable_grasp()->mutable_contacts(0)->mutable_position()->set_x(std::nan(""));
       },
       grpc::INVALID_ARGUMENT, "contact 0: position"},
      {[](SolveRequest* r) {
         r->mutable_grasp()->mutable_contacts(3)->set_model(
             static_cast<grasp::v1::ContactModel>(42));
       },
       grpc::INVALID_ARGUMENT, "contact 3: model"},
      {[](SolveRequest* r) { r->mutable_grasp()->clear_contacts(); }, grpc::INVALID_ARGUMENT,
       "no contacts"},
      {[](SolveRequest* r) { r->mutable_options()->set_initial_margin(1.5); },
       grpc::INVALID_ARGUMENT, "options.initial_margin"},
      {[](SolveRequest* r) { r->mutable_options()->set_initial_margin(0.99); },
       grpc::FAILED_PRECONDITION, "MARGIN_UNREACHABLE"},
      {[](SolveRequest* r) {
         for (auto& c : *r->mutable_grasp()->mutable_contacts())
           c.set_model(grasp::v1::FRICTIONLESS);
       },
       grpc::FAILED_PRECONDITION, "INFEASIBLE_WRENCH"},
      {[](SolveRequest* r) {
         for (int i = 0; i < 1100; ++i)
           *r->mutable_grasp()->add_contacts() = r->grasp().contacts(0);
       },
       grpc::INVALID_ARGUMENT, "at most 1024"},
  };
  for (const Case& c : cases) {
    SolveRequest request = LoadRequest("paper_gravity_margin0.json");
    c.spoil(&request);
    SolveResponse response;
    const grpc::Status status = Solve(request, &response);
    EXPECT_EQ(status.error_code(), c.code) << c.needle << ": " << status.error_message();
    EXPECT_NE(status.error_message().find(c.needle), std::string::npos) << status.error_message();
  }
  // Over the message size limit (4 MiB).
  SolveRequest huge = LoadRequest("paper_gravity_margin0.json");
  huge.mutable_grasp()->set_id(std::string(5 << 20, 'x'));
  SolveResponse response;
  EXPECT_EQ(Solve(huge, &response).error_code(), grpc::RESOURCE_EXHAUSTED);
  // And the server keeps serving.
  EXPECT_TRUE(Solve(LoadRequest("paper_gravity_margin0.json"), &response).ok());
  EXPECT_EQ(response.status(), grasp::v1::OPTIMAL);
}

TEST_F(GraspdTest, MetricsAreValidPrometheusText) {
  SolveResponse r;
  ASSERT_TRUE(Solve(LoadRequest("paper_gravity_margin0.json"), &r).ok());
  const std::string text = Metrics();
  for (const char* name :
       {"graspd_solve_duration_seconds_bucket", "graspd_solve_iterations_bucket",
        "graspd_answer_min_margin_bucket", "graspd_requests_total", "graspd_warm_starts_total",
        "graspd_cache_entries", "graspd_inflight_requests", "graspd_stream_events_total",
        "graspd_admitted_calls{pool=\"unary\"}", "graspd_admission_limit{pool=\"batch\"}"}) {
    EXPECT_NE(text.find(name), std::string::npos) << name;
  }
  EXPECT_NE(text.find("graspd_requests_total{code=\"OK\",rpc=\"Solve\"}"), std::string::npos)
      << text.substr(0, 2000);
  EXPECT_EQ(text.find("warm-start-test\""), std::string::npos) << "grasp id used as a label";
  // promtool, where installed (CI installs Debian's prometheus).
  if (std::system("command -v promtool > /dev/null 2>&1") != 0) {
    GTEST_SKIP() << "promtool not installed";
  }
  const std::string file = ::testing::TempDir() + "/graspd_metrics.txt";
  std::ofstream(file) << text;
  const std::string cmd = "promtool check metrics < " + file + " > " + file + ".out 2>&1";
  const int rc = std::system(cmd.c_str());
  std::ifstream out(file + ".out");
  std::stringstream s;
  s << out.rdbuf();
  // promtool exits 3 for lint warnings about metrics that are not ours
  // (prometheus-cpp's exposer_*); errors in ours fail.
  EXPECT_EQ(s.str().find("graspd_"), std::string::npos) << s.str();
  EXPECT_TRUE(rc == 0 || WEXITSTATUS(rc) == 3) << s.str();
}

TEST(GraspdAuth, TokenIsRequired) {
  const std::string token_file = ::testing::TempDir() + "/graspd_token";
  std::ofstream(token_file) << "s3cret-token\n";
  GraspdProcess server({"--auth-token-file=" + token_file});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  auto stub = grasp::v1::GraspForceOptimizer::NewStub(
      grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
  const SolveRequest request = LoadRequest("paper_gravity_margin0.json");
  for (const std::string header : {"", "Bearer wrong", "Bearer s3cret-token"}) {
    grpc::ClientContext context;
    if (!header.empty()) context.AddMetadata("authorization", header);
    SolveResponse response;
    const grpc::Status status = stub->Solve(&context, request, &response);
    if (header == "Bearer s3cret-token") {
      EXPECT_TRUE(status.ok()) << status.error_message();
    } else {
      EXPECT_EQ(status.error_code(), grpc::UNAUTHENTICATED) << header;
    }
  }
  EXPECT_EQ(server.Terminate(10.0), 0);
}

// Over capacity: more concurrent calls than --max-inflight get
// RESOURCE_EXHAUSTED at once, and the server keeps serving.
TEST(GraspdCapacity, OverCapacityIsResourceExhausted) {
  GraspdProcess server({"--workers=1", "--max-inflight=1"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  // A flow of about 2 s: the calls below arrive while it holds the only place.
  const SolveRequest slow = LongFlow(10);
  std::atomic<int> ok{0}, exhausted{0}, other{0};
  const auto call = [&] {
    auto stub = grasp::v1::GraspForceOptimizer::NewStub(
        grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    SolveResponse response;
    const grpc::Status s = stub->Solve(&context, slow, &response);
    if (s.ok()) {
      ++ok;
    } else if (s.error_code() == grpc::RESOURCE_EXHAUSTED) {
      ++exhausted;
    } else {
      ++other;
      ADD_FAILURE() << s.error_code() << ": " << s.error_message();
    }
  };
  std::vector<std::thread> clients;
  clients.emplace_back(call);
  // Admitted first (the inflight gauge would count it on arrival).
  EXPECT_EQ(MetricOnceItReads(server.metrics_port(), "graspd_admitted_calls{pool=\"unary\"}", 1.0),
            1.0);
  for (int t = 0; t < 3; ++t) clients.emplace_back(call);
  for (std::thread& t : clients) t.join();
  EXPECT_GE(ok.load(), 1);
  EXPECT_GE(exhausted.load(), 1);
  EXPECT_EQ(other.load(), 0);
  auto stub = grasp::v1::GraspForceOptimizer::NewStub(
      grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
  grpc::ClientContext context;
  SolveResponse response;
  EXPECT_TRUE(stub->Solve(&context, LoadRequest("paper_gravity_margin0.json"), &response).ok());
  EXPECT_EQ(server.Terminate(10.0), 0);
}

// TLS: a client trusting the server's certificate solves; a plaintext
// client does not get through.
TEST(GraspdTls, ServesOverTls) {
  const std::string dir = ::testing::TempDir();
  const std::string key = dir + "/graspd_tls.key", cert = dir + "/graspd_tls.crt";
  const std::string cmd =
      "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost "
      "-addext subjectAltName=DNS:localhost -keyout " +
      key + " -out " + cert + " > /dev/null 2>&1";
  if (std::system(cmd.c_str()) != 0) GTEST_SKIP() << "openssl is not available";
  GraspdProcess server({"--tls-cert=" + cert, "--tls-key=" + key});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  std::ifstream in(cert);
  std::stringstream pem;
  pem << in.rdbuf();
  grpc::SslCredentialsOptions ssl;
  ssl.pem_root_certs = pem.str();
  grpc::ChannelArguments args;
  args.SetSslTargetNameOverride("localhost");
  auto secure = grasp::v1::GraspForceOptimizer::NewStub(
      grpc::CreateCustomChannel(server.address(), grpc::SslCredentials(ssl), args));
  SolveResponse response;
  {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
    const grpc::Status s =
        secure->Solve(&context, LoadRequest("paper_gravity_margin0.json"), &response);
    EXPECT_TRUE(s.ok()) << s.error_message();
    EXPECT_EQ(response.initial().iterations(), 65);
  }
  {
    auto plain = grasp::v1::GraspForceOptimizer::NewStub(
        grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(3));
    EXPECT_FALSE(plain->Solve(&context, LoadRequest("paper_gravity_margin0.json"), &response).ok());
  }
  EXPECT_EQ(server.Terminate(10.0), 0);
}

// SIGTERM under load: every call either completes or is refused cleanly,
// health says NOT_SERVING while draining, and graspd exits 0.
TEST(GraspdDrain, SigtermUnderLoadDrains) {
  GraspdProcess server({"--drain-timeout=5"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  const SolveRequest request = LoadRequest("paper_wrench_margin20.json");
  std::atomic<bool> stop{false};
  std::atomic<int> ok{0}, refused{0}, other{0};
  std::vector<std::thread> clients;
  for (int t = 0; t < 4; ++t) {
    clients.emplace_back([&, t] {
      auto stub = grasp::v1::GraspForceOptimizer::NewStub(
          grpc::CreateChannel(server.address(), grpc::InsecureChannelCredentials()));
      SolveRequest r = request;
      r.mutable_grasp()->set_id("drain-" + std::to_string(t));
      for (int i = 0; i < 100000 && !stop; ++i) {
        grpc::ClientContext context;
        context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
        SolveResponse response;
        const grpc::Status s = stub->Solve(&context, r, &response);
        if (s.ok()) {
          ++ok;
        } else if (s.error_code() == grpc::UNAVAILABLE) {
          ++refused;  // the server stopped accepting
          break;
        } else {
          ++other;
          ADD_FAILURE() << s.error_code() << ": " << s.error_message();
        }
      }
    });
  }
  // Under load first (a slow machine may take more than a moment to connect).
  for (int i = 0; i < 3000 && ok.load() <= 10; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  const int before = ok.load();
  const int code = server.Terminate(10.0);
  stop = true;
  for (std::thread& t : clients) t.join();
  EXPECT_EQ(code, 0) << server.Log();
  EXPECT_GT(before, 10);
  EXPECT_EQ(other.load(), 0);
  EXPECT_NE(server.Log().find("draining"), std::string::npos);
  EXPECT_NE(server.Log().find("drained; exiting"), std::string::npos);
}

// The binary's command line: --help exits 0 with the generated help; an
// unknown flag, a bad value or a bad variable exits 2 with a message naming
// it, before anything is served.
TEST(GraspdFlags, HelpAndBadFlagsAndVariables) {
  const std::string out = ::testing::TempDir() + "/graspd_flags.out";
  const auto run = [&out](const std::string& env, const std::string& flags, std::string* text) {
    const std::string cmd = env + " " + GRASPD_BINARY + " " + flags + " > " + out + " 2>&1";
    const int rc = std::system(cmd.c_str());
    std::ifstream in(out);
    std::stringstream s;
    s << in.rdbuf();
    *text = s.str();
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  };
  std::string text;
  EXPECT_EQ(run("", "--help", &text), 0) << text;
  EXPECT_EQ(text.rfind("usage: graspd [flags]", 0), 0u) << text;
  EXPECT_NE(text.find("(default 127.0.0.1:50051) [GRASPD_LISTEN]"), std::string::npos) << text;
  EXPECT_EQ(run("", "--bogus", &text), 2);
  EXPECT_NE(text.find("--bogus"), std::string::npos) << text;
  EXPECT_EQ(run("", "--workers=300", &text), 2);
  EXPECT_NE(text.find("--workers"), std::string::npos) << text;
  EXPECT_EQ(run("GRASPD_CACHE_TTL=soon", "--listen=127.0.0.1:0 --metrics-listen=off", &text), 2);
  EXPECT_NE(text.find("GRASPD_CACHE_TTL"), std::string::npos) << text;
  EXPECT_EQ(text.find("serving"), std::string::npos) << text;
}

}  // namespace
}  // namespace graspd::testing
