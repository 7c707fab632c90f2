// A real graspd for integration tests: spawned on ephemeral loopback ports,
// ports read from its --ready-file, killed and reaped on destruction so that
// no process outlives a test.
#pragma once

#include <sys/types.h>

#include <string>
#include <vector>

namespace graspd::testing {

class GraspdProcess {
 public:
  explicit GraspdProcess(std::vector<std::string> extra_args = {});
  ~GraspdProcess();
  GraspdProcess(const GraspdProcess&) = delete;
  GraspdProcess& operator=(const GraspdProcess&) = delete;

  // Starts graspd and waits (up to 20 s) until it is serving.
  bool Start(std::string* error);
  // SIGTERM, then waits up to timeout_seconds; returns the exit status, or
  // -1 when it had to be killed.
  int Terminate(double timeout_seconds);
  bool Running();

  std::string address() const { return "127.0.0.1:" + std::to_string(grpc_port_); }
  pid_t pid() const { return pid_; }
  int grpc_port() const { return grpc_port_; }
  int metrics_port() const { return metrics_port_; }
  std::string Log() const;  // its stderr so far

 private:
  std::vector<std::string> args_;
  std::string dir_;
  pid_t pid_ = -1;
  int grpc_port_ = 0;
  int metrics_port_ = 0;
};

// GET http://127.0.0.1:port/path; returns the body ("" on failure).
std::string HttpGet(int port, const std::string& path);
// A TCP connection to 127.0.0.1:port (-1 on failure); rcvbuf > 0 sets a
// small receive buffer first (a client that reads little).
int ConnectLoopback(int port, int rcvbuf = 0);
// Sends raw on a new connection and returns all that comes back until the
// server closes it, or timeout_seconds pass ("" when it cannot connect).
std::string HttpExchange(int port, const std::string& raw, double timeout_seconds = 30.0);
// Writes all of data (false once the peer has gone).
bool SendAll(int fd, const std::string& data);

}  // namespace graspd::testing
