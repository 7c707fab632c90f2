// graspctl against a running graspd: channel set-up (TLS, bearer token,
// deadline) and the remote calls.
#pragma once

#include <grpcpp/grpcpp.h>

#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <ostream>
#include <string>

#include "grasp/v1/grasp.pb.h"

namespace graspctl {

struct RemoteOptions {
  std::string server;  // host:port
  double timeout_seconds = 10.0;
  bool tls = false;    // TLS with the system's roots (or tls_ca)
  std::string tls_ca;  // PEM roots file; implies tls
  std::string token;   // bearer token; empty: none
  // Solve and SolveBatch calls refused at capacity are sent again this many
  // times (gRPC's retry policy; graspd marks refusals that would fail again).
  int retries = 4;
};

// The channel credentials these options ask for: TLS with the system's
// roots, TLS with the roots in tls_ca, or plaintext.
std::shared_ptr<grpc::ChannelCredentials> ChannelCredentials(const RemoteOptions& options);

class Remote {
 public:
  explicit Remote(const RemoteOptions& options);

  // Each returns a gRPC status; output goes to out.
  // On a refusal (an error status) *refused gets graspd's answer from its
  // trailer, when it sent one that parses.
  grpc::Status Solve(const grasp::v1::SolveRequest& request, grasp::v1::SolveResponse* response,
                     std::optional<grasp::v1::SolveResponse>* refused = nullptr);
  // Calls on_event for every SolveEvent; stops early if it returns false.
  grpc::Status Stream(const grasp::v1::SolveRequest& request,
                      const std::function<bool(const grasp::v1::SolveEvent&)>& on_event);
  // One SolveBatch call: a SolveResponse per request, in order.
  grpc::Status SolveBatch(const grasp::v1::SolveBatchRequest& request,
                          grasp::v1::SolveBatchResponse* response);
  // WatchTraces with no deadline: on_event for every TraceEvent until it
  // returns false, the server ends the watch, or Cancel() is called.
  grpc::Status Watch(const grasp::v1::WatchTracesRequest& request,
                     const std::function<bool(const grasp::v1::TraceEvent&)>& on_event);
  // Ends a Watch in progress (from another thread or a signal-handling one).
  void Cancel();
  grpc::Status Health(const std::string& service, std::string* serving_status);

 private:
  void Prepare(grpc::ClientContext* context) const;
  RemoteOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::mutex watch_mutex_;
  grpc::ClientContext* watch_context_ = nullptr;
  bool cancelled_ = false;
};

// One line for a failed call: code, message, and what it likely means.
std::string DescribeError(const std::string& server, const grpc::Status& status);

}  // namespace graspctl
