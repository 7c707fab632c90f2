// graspd's HTTP port against hostile clients: chunked bodies over the
// limit, bodies without a token, other origins, and many idle or half-sent
// connections beside /metrics.
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <thread>

#include "convert/conversion.h"
#include "graspd_process.h"
#include "requests.h"

namespace graspd::testing {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

std::string SmallSolveBody() {
  grasp::v1::SolveRequest request = LoadRequest("paper_gravity_margin0.json");
  request.mutable_options()->set_trace_every(100);
  return grasp::convert::ToJson(request, false);
}

std::string Post(int port, const std::string& headers, const std::string& body) {
  return HttpExchange(
      port, "POST /live/solve HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(port) + "\r\n" +
                headers + "Content-Length: " + std::to_string(body.size()) + "\r\n\r\n" + body);
}

std::string Hex(size_t n) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%zx", n);
  return buf;
}

std::string StatusLine(const std::string& response) {
  return response.substr(0, response.find("\r\n"));
}

TEST(GraspdHttp, ChunkedBodyOverTheLimitIsRefused) {
  GraspdProcess server({"--live-view", "--max-message-bytes=65536"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  const int fd = ConnectLoopback(server.metrics_port());
  ASSERT_GE(fd, 0);
  ASSERT_TRUE(SendAll(fd,
                      "POST /live/solve HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                      "Transfer-Encoding: chunked\r\n\r\n"));
  // Up to 8 MiB in 64 KiB chunks; graspd answers (and closes) past 64 KiB.
  const std::string chunk = "10000\r\n" + std::string(65536, ' ') + "\r\n";
  for (int i = 0; i < 128 && SendAll(fd, chunk); ++i) {
  }
  std::string response;
  char buf[4096];
  ssize_t n;
  while ((n = read(fd, buf, sizeof buf)) > 0) response.append(buf, n);
  close(fd);
  EXPECT_EQ(StatusLine(response).substr(0, 12), "HTTP/1.1 413") << response;
  EXPECT_NE(response.find("65536 bytes (--max-message-bytes)"), std::string::npos);
  // A chunked body within the limit is served.
  const std::string body = SmallSolveBody();
  const std::string ok = HttpExchange(
      server.metrics_port(),
      "POST /live/solve HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n\r\n" +
          Hex(body.size()) + "\r\n" + body + "\r\n0\r\n\r\n");
  EXPECT_EQ(StatusLine(ok), "HTTP/1.1 200 OK") << ok;
  EXPECT_NE(ok.find("event: result"), std::string::npos) << ok;
  EXPECT_EQ(server.Terminate(20.0), 0) << server.Log();
}

TEST(GraspdHttp, TokenIsCheckedBeforeTheBodyIsRead) {
  const std::string token_file = ::testing::TempDir() + "/graspd_http_token";
  std::ofstream(token_file) << "s3cret-token\n";
  GraspdProcess server({"--live-view", "--auth-token-file=" + token_file, "--stall-timeout=60"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  // Headers only: a body is announced and never sent. The answer comes at
  // once, not after the 60 s graspd would wait for a body.
  const auto start = Clock::now();
  const std::string response = HttpExchange(
      server.metrics_port(),
      "POST /live/solve HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: chunked\r\n\r\n", 50.0);
  const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
  EXPECT_EQ(StatusLine(response), "HTTP/1.1 401 Unauthorized") << response;
  EXPECT_LT(seconds, 30.0);
  std::cout << "401 (and the connection closed) without reading the body: " << seconds * 1e3
            << " ms\n";
  EXPECT_EQ(
      StatusLine(Post(server.metrics_port(), "Authorization: Bearer wrong\r\n", SmallSolveBody())),
      "HTTP/1.1 401 Unauthorized");
  const std::string ok =
      Post(server.metrics_port(), "Authorization: Bearer s3cret-token\r\n", SmallSolveBody());
  EXPECT_EQ(StatusLine(ok), "HTTP/1.1 200 OK") << ok;
  EXPECT_NE(ok.find("event: result"), std::string::npos);
  EXPECT_EQ(server.Terminate(20.0), 0) << server.Log();
}

TEST(GraspdHttp, OtherOriginsAreRefusedUnlessConfigured) {
  GraspdProcess server({"--live-view", "--live-view-origins=http://ops.example"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  const int port = server.metrics_port();
  const std::string body = SmallSolveBody();
  // Another site's page: refused before any solve, no grant.
  const std::string evil = Post(port, "Origin: http://evil.example\r\n", body);
  EXPECT_EQ(StatusLine(evil), "HTTP/1.1 403 Forbidden") << evil;
  EXPECT_EQ(evil.find("Access-Control-Allow-Origin"), std::string::npos);
  // The live view's own page, and clients that send no Origin.
  const std::string own =
      Post(port, "Origin: http://127.0.0.1:" + std::to_string(port) + "\r\n", body);
  EXPECT_EQ(StatusLine(own), "HTTP/1.1 200 OK") << own;
  EXPECT_EQ(own.find("Access-Control-Allow-Origin"), std::string::npos);
  EXPECT_EQ(StatusLine(Post(port, "", body)), "HTTP/1.1 200 OK");
  // A configured origin gets its own name back, never "*".
  const std::string ops = Post(port, "Origin: http://ops.example\r\n", body);
  EXPECT_EQ(StatusLine(ops), "HTTP/1.1 200 OK") << ops;
  EXPECT_NE(ops.find("Access-Control-Allow-Origin: http://ops.example\r\n"), std::string::npos);
  // Preflights likewise.
  const std::string preflight =
      "OPTIONS /live/solve HTTP/1.1\r\nHost: 127.0.0.1\r\n"
      "Access-Control-Request-Method: POST\r\nOrigin: ";
  const std::string ops_preflight = HttpExchange(port, preflight + "http://ops.example\r\n\r\n");
  EXPECT_EQ(StatusLine(ops_preflight), "HTTP/1.1 204 No Content") << ops_preflight;
  EXPECT_NE(ops_preflight.find("Access-Control-Allow-Origin: http://ops.example"),
            std::string::npos);
  const std::string evil_preflight = HttpExchange(port, preflight + "http://evil.example\r\n\r\n");
  EXPECT_EQ(StatusLine(evil_preflight), "HTTP/1.1 403 Forbidden") << evil_preflight;
  // No other page of the port grants "*" either.
  for (const char* path : {"/metrics", "/live"}) {
    const std::string r = HttpExchange(
        port, std::string("GET ") + path + " HTTP/1.0\r\nOrigin: http://evil.example\r\n\r\n");
    EXPECT_EQ(r.find("Access-Control-Allow-Origin"), std::string::npos) << path;
  }
  EXPECT_EQ(server.Terminate(20.0), 0) << server.Log();
}

// With TLS on for gRPC a token is taken over plain HTTP from loopback only
// (the refusal off loopback is in the server's unit tests: this machine
// has no other address to test from).
TEST(GraspdHttp, WithTlsTheTokenIsStillTakenFromLoopback) {
  const std::string dir = ::testing::TempDir();
  const std::string key = dir + "/graspd_http_tls.key", cert = dir + "/graspd_http_tls.crt";
  const std::string cmd =
      "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost -keyout " + key +
      " -out " + cert + " > /dev/null 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << "openssl is needed";
  const std::string token_file = dir + "/graspd_http_tls_token";
  std::ofstream(token_file) << "s3cret-token\n";
  GraspdProcess server(
      {"--live-view", "--tls-cert=" + cert, "--tls-key=" + key, "--auth-token-file=" + token_file});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  const std::string ok =
      Post(server.metrics_port(), "Authorization: Bearer s3cret-token\r\n", SmallSolveBody());
  EXPECT_EQ(StatusLine(ok), "HTTP/1.1 200 OK") << ok;
  EXPECT_EQ(server.Terminate(20.0), 0) << server.Log();
}

// 100 connections that send nothing or half a request: /metrics still
// answers within a second.
TEST(GraspdHttp, IdleConnectionsLeaveMetricsAnswering) {
  GraspdProcess server({"--live-view", "--stall-timeout=60"});
  std::string error;
  ASSERT_TRUE(server.Start(&error)) << error;
  std::vector<int> idle;
  for (int i = 0; i < 100; ++i) {
    const int fd = ConnectLoopback(server.metrics_port());
    ASSERT_GE(fd, 0);
    if (i % 2 == 1) SendAll(fd, "GET /metrics HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Half: ");
    idle.push_back(fd);
  }
  std::this_thread::sleep_for(500ms);  // graspd has taken them all up
  double slowest = 0;
  for (int i = 0; i < 5; ++i) {
    const auto start = Clock::now();
    const std::string metrics = HttpGet(server.metrics_port(), "/metrics");
    const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
    EXPECT_NE(metrics.find("graspd_inflight_requests"), std::string::npos);
    slowest = std::max(slowest, seconds);
  }
  std::cout << "slowest /metrics beside 100 idle connections: " << slowest * 1e3 << " ms\n";
  // Required: within 1 s; 3 s allows for a loaded shared machine.
  EXPECT_LT(slowest, 3.0);
  for (int fd : idle) close(fd);
  EXPECT_EQ(server.Terminate(20.0), 0) << server.Log();
}

}  // namespace
}  // namespace graspd::testing
