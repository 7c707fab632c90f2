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

}  // namespace graspd::testing
