// What graspd does with requests that are malformed, oversized or hostile:
// undecodable bodies, long grasp ids, ids that try to forge log lines, and
// a cache that must stay within its bounds.
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <poll.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <sstream>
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

// A raw HTTP/2 client that does what gRPC's own never would: it announces
// one message of `announced` bytes on a SolveBatch stream and sends as much
// of it as graspd's flow control lets it, never the last byte. Returns the
// bytes graspd accepted before it reset the stream or the connection, or
// stopped granting window (no progress for 5 s).
size_t BytesAcceptedOfAnUnfinishedMessage(int port, uint32_t announced) {
  const int fd = ConnectLoopback(port);
  if (fd < 0) return 0;
  const auto frame = [](uint8_t type, uint8_t flags, uint32_t stream, const std::string& payload) {
    std::string f;
    const size_t n = payload.size();
    f += static_cast<char>(n >> 16), f += static_cast<char>(n >> 8), f += static_cast<char>(n);
    f += static_cast<char>(type), f += static_cast<char>(flags);
    for (int b = 3; b >= 0; --b) f += static_cast<char>(stream >> (8 * b));
    return f + payload;
  };
  // HPACK literal fields without indexing (names and values under 127 bytes).
  const auto field = [](const std::string& name, const std::string& value) {
    return std::string(1, '\0') + static_cast<char>(name.size()) + name +
           static_cast<char>(value.size()) + value;
  };
  const std::string headers = field(":method", "POST") + field(":scheme", "http") +
                              field(":path", "/grasp.v1.GraspForceOptimizer/SolveBatch") +
                              field(":authority", "localhost") +
                              field("content-type", "application/grpc") + field("te", "trailers");
  const std::string start =
      "PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + frame(4, 0, 0, "") + frame(1, 4, 1, headers);
  std::string prefix(5, '\0');  // uncompressed, then the announced length
  for (int b = 0; b < 4; ++b) prefix[1 + b] = static_cast<char>(announced >> (8 * (3 - b)));
  if (!SendAll(fd, start)) return 0;
  int64_t connection_window = 65535, stream_window = 65535;
  size_t sent = 0;  // message bytes, the 5-byte prefix included
  const size_t total = static_cast<size_t>(announced) + 5 - 1;
  std::string in;
  const std::string zeros(16384, '\0');
  bool ended = false;
  auto last_progress = std::chrono::steady_clock::now();
  while (!ended && sent < total &&
         std::chrono::steady_clock::now() - last_progress < std::chrono::seconds(5)) {
    const int64_t room = std::min<int64_t>(
        {connection_window, stream_window, 16384, static_cast<int64_t>(total - sent)});
    if (room > 0) {
      std::string payload = sent == 0 ? prefix.substr(0, std::min<int64_t>(room, 5)) : "";
      payload += zeros.substr(0, static_cast<size_t>(room) - payload.size());
      if (!SendAll(fd, frame(0, 0, 1, payload))) break;
      sent += payload.size();
      connection_window -= static_cast<int64_t>(payload.size());
      stream_window -= static_cast<int64_t>(payload.size());
      last_progress = std::chrono::steady_clock::now();
    }
    pollfd p{fd, POLLIN, 0};
    while (poll(&p, 1, room > 0 ? 0 : 100) > 0) {
      char buf[65536];
      const ssize_t n = recv(fd, buf, sizeof buf, 0);
      if (n <= 0) {
        ended = true;  // the connection was closed
        break;
      }
      in.append(buf, static_cast<size_t>(n));
      while (in.size() >= 9) {
        const auto byte = [&in](size_t at) {
          return static_cast<uint32_t>(static_cast<uint8_t>(in[at]));
        };
        const size_t len = (byte(0) << 16) | (byte(1) << 8) | byte(2);
        if (in.size() < 9 + len) break;
        const uint32_t type = byte(3), flags = byte(4);
        const uint32_t stream =
            ((byte(5) << 24) | (byte(6) << 16) | (byte(7) << 8) | byte(8)) & 0x7fffffffu;
        const auto u32 = [&byte](size_t at) {
          return (byte(at) << 24) | (byte(at + 1) << 16) | (byte(at + 2) << 8) | byte(at + 3);
        };
        if (type == 4 && !(flags & 1)) {  // SETTINGS: the initial window; acknowledged
          for (size_t at = 9; at + 6 <= 9 + len; at += 6) {
            if (((byte(at) << 8) | byte(at + 1)) == 4) {
              stream_window += static_cast<int64_t>(u32(at + 2)) - 65535;
            }
          }
          SendAll(fd, frame(4, 1, 0, ""));
        } else if (type == 8 && len == 4) {  // WINDOW_UPDATE
          (stream == 0 ? connection_window : stream_window) += u32(9) & 0x7fffffffu;
        } else if (type == 3 || type == 7) {  // RST_STREAM, GOAWAY
          ended = true;
        }
        in.erase(0, 9 + len);
      }
    }
  }
  close(fd);
  return sent;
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
  EXPECT_EQ(
      MetricValue(Metrics(), "graspd_requests_total{code=\"RESOURCE_EXHAUSTED\",rpc=\"Solve\"}"), 1)
      << Metrics();
}

// gRPC takes a message's bytes in before graspd's handler or the message
// size limit sees them; the memory quota (--grpc-memory-bytes) is what cuts
// a client off that announces 1 GiB and sends all but the last byte. Without
// it graspd took the whole GiB (1.5 GB of RSS for a 1.5 GB message).
TEST_F(GraspdRequests, AnUnfinishedHugeMessageIsCutOffNearTheMemoryQuota) {
  Start({"--grpc-memory-bytes", std::to_string(64 << 20)});
  const size_t accepted = BytesAcceptedOfAnUnfinishedMessage(server_->grpc_port(), 1u << 30);
  EXPECT_GT(accepted, size_t{1} << 20);  // the client did send: the bound is the server's
  EXPECT_LT(accepted, size_t{256} << 20);
  EXPECT_TRUE(Solve(LoadRequest("paper_gravity_margin0.json")).ok());
}

TEST_F(GraspdRequests, TheDefaultMemoryQuotaCutsOffAnUnfinishedHugeMessage) {
  Start();
  const size_t accepted = BytesAcceptedOfAnUnfinishedMessage(server_->grpc_port(), 1u << 30);
  EXPECT_LT(accepted, size_t{768} << 20);  // the quota is 256 MiB
  EXPECT_TRUE(Solve(LoadRequest("paper_gravity_margin0.json")).ok());
}

// gRPC never accepts again once accept4 has failed with EMFILE (a known
// gRPC bug). graspd raises its soft open-file limit to the hard one, so a
// burst of idle connections past the soft limit it was started with leaves
// it accepting new clients.
TEST_F(GraspdRequests, IdleConnectionsPastTheInheritedSoftFileLimitLeaveItAccepting) {
  rlimit saved{};
  ASSERT_EQ(getrlimit(RLIMIT_NOFILE, &saved), 0);
  if (saved.rlim_max < 4096) GTEST_SKIP() << "hard open-file limit " << saved.rlim_max;
  rlimit low = saved;
  low.rlim_cur = 256;  // graspd inherits it
  ASSERT_EQ(setrlimit(RLIMIT_NOFILE, &low), 0);
  Start();
  ASSERT_EQ(setrlimit(RLIMIT_NOFILE, &saved), 0);
  std::ifstream limits("/proc/" + std::to_string(server_->pid()) + "/limits");
  std::string line, soft, hard;
  while (std::getline(limits, line)) {
    if (line.rfind("Max open files", 0) != 0) continue;
    std::istringstream fields(line.substr(14));
    fields >> soft >> hard;
  }
  EXPECT_EQ(soft, hard) << "graspd's open-file limits: " << soft << " / " << hard;
  std::vector<int> idle;
  for (int i = 0; i < 400; ++i) idle.push_back(ConnectLoopback(server_->grpc_port()));
  std::this_thread::sleep_for(500ms);  // accepted meanwhile (or, at 256, refused)
  for (int fd : idle) {
    if (fd >= 0) close(fd);
  }
  EXPECT_TRUE(Solve(LoadRequest("paper_gravity_margin0.json")).ok()) << server_->Log();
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
  // A TTL of 5 s: the scrape right after the solve finds the entry even on
  // a machine that stalls for a second or two.
  Start({"--cache-ttl=5"});
  SolveRequest request = LoadRequest("paper_gravity_margin20.json");
  request.mutable_grasp()->set_id("expiring");
  ASSERT_TRUE(Solve(request).ok());
  EXPECT_EQ(MetricValue(Metrics(), "graspd_cache_entries"), 1.0);
  // Expired entries leave without another request touching them.
  std::this_thread::sleep_for(6500ms);
  EXPECT_EQ(MetricValue(Metrics(), "graspd_cache_entries"), 0.0);
  EXPECT_EQ(MetricValue(Metrics(), "graspd_cache_bytes"), 0.0);
  // A failed solve on a changed grasp drops the stale entry and stores
  // nothing: the gauge says so.
  ASSERT_TRUE(Solve(request).ok());
  EXPECT_EQ(MetricValue(Metrics(), "graspd_cache_entries"), 1.0);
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
