#include "remote.h"

#include <chrono>
#include <fstream>
#include <sstream>

#include "convert/grpc_status.h"
#include "grasp/v1/grasp.grpc.pb.h"
#include "grpc/health/v1/health.grpc.pb.h"

namespace graspctl {
std::shared_ptr<grpc::ChannelCredentials> ChannelCredentials(const RemoteOptions& options) {
  if (!options.tls && options.tls_ca.empty()) return grpc::InsecureChannelCredentials();
  grpc::SslCredentialsOptions ssl;
  if (!options.tls_ca.empty()) {
    std::ifstream in(options.tls_ca);
    std::stringstream s;
    s << in.rdbuf();
    ssl.pem_root_certs = s.str();
  }
  return grpc::SslCredentials(ssl);
}

namespace {

// gRPC's retry policy for Solve and SolveBatch refused at capacity: backoff
// with jitter inside the call's deadline, throttled per server address. The
// same as the Python and Node clients'.
grpc::ChannelArguments RetryArguments(int retries) {
  grpc::ChannelArguments args;
  if (retries == 0) {
    args.SetInt(GRPC_ARG_ENABLE_RETRIES, 0);
    return args;
  }
  const std::string service = "\"grasp.v1.GraspForceOptimizer\"";
  args.SetServiceConfigJSON(
      "{\"methodConfig\": [{\"name\": [{\"service\": " + service +
      ", \"method\": \"Solve\"}, {\"service\": " + service +
      ", \"method\": \"SolveBatch\"}], \"retryPolicy\": {\"maxAttempts\": " +
      std::to_string(retries + 1) +
      ", \"initialBackoff\": \"0.05s\", \"maxBackoff\": \"1s\", \"backoffMultiplier\": 2, "
      "\"retryableStatusCodes\": [\"RESOURCE_EXHAUSTED\"]}}], "
      "\"retryThrottling\": {\"maxTokens\": 10, \"tokenRatio\": 0.1}}");
  // A retried call's request is kept until answered: room for a batch of
  // 4 MB (gRPC's default, 256 KiB, holds ~600 items), and no more than
  // graspd's default --max-message-bytes, so that gRPC's own size refusal
  // (which graspd cannot mark "do not retry") is never resent.
  args.SetInt(GRPC_ARG_PER_RPC_RETRY_BUFFER_SIZE, 4 << 20);
  return args;
}

}  // namespace

Remote::Remote(const RemoteOptions& options) : options_(options) {
  channel_ = grpc::CreateCustomChannel(options.server, ChannelCredentials(options),
                                       RetryArguments(options.retries));
}

void Remote::Prepare(grpc::ClientContext* context) const {
  context->set_deadline(std::chrono::system_clock::now() +
                        std::chrono::duration_cast<std::chrono::system_clock::duration>(
                            std::chrono::duration<double>(options_.timeout_seconds)));
  if (!options_.token.empty()) {
    context->AddMetadata("authorization", "Bearer " + options_.token);
  }
}

grpc::Status Remote::Solve(const grasp::v1::SolveRequest& request,
                           grasp::v1::SolveResponse* response,
                           std::optional<grasp::v1::SolveResponse>* refused) {
  grpc::ClientContext context;
  Prepare(&context);
  if (!request.grasp().id().empty()) context.AddMetadata("x-grasp-id", request.grasp().id());
  const grpc::Status status =
      grasp::v1::GraspForceOptimizer::NewStub(channel_)->Solve(&context, request, response);
  if (refused == nullptr) return status;
  refused->reset();
  if (status.ok()) return status;
  const auto& trailers = context.GetServerTrailingMetadata();
  const auto it = trailers.find(grasp::convert::kRefusedAnswerTrailer);
  if (it != trailers.end() &&
      !refused->emplace().ParseFromArray(it->second.data(), static_cast<int>(it->second.size()))) {
    refused->reset();
  }
  return status;
}

grpc::Status Remote::SolveBatch(const grasp::v1::SolveBatchRequest& request,
                                grasp::v1::SolveBatchResponse* response) {
  grpc::ClientContext context;
  Prepare(&context);
  return grasp::v1::GraspForceOptimizer::NewStub(channel_)->SolveBatch(&context, request, response);
}

grpc::Status Remote::Stream(const grasp::v1::SolveRequest& request,
                            const std::function<bool(const grasp::v1::SolveEvent&)>& on_event) {
  grpc::ClientContext context;
  Prepare(&context);
  if (!request.grasp().id().empty()) context.AddMetadata("x-grasp-id", request.grasp().id());
  auto stub = grasp::v1::GraspForceOptimizer::NewStub(channel_);
  auto reader = stub->StreamIterations(&context, request);
  grasp::v1::SolveEvent event;
  while (reader->Read(&event)) {
    if (!on_event(event)) {
      context.TryCancel();
      break;
    }
  }
  return reader->Finish();
}

grpc::Status Remote::Watch(const grasp::v1::WatchTracesRequest& request,
                           const std::function<bool(const grasp::v1::TraceEvent&)>& on_event) {
  grpc::ClientContext context;
  // A watch lasts until it is ended: no deadline, only the token.
  if (!options_.token.empty()) context.AddMetadata("authorization", "Bearer " + options_.token);
  {
    std::lock_guard<std::mutex> lock(watch_mutex_);
    if (cancelled_) return grpc::Status(grpc::CANCELLED, "interrupted");
    watch_context_ = &context;
  }
  auto stub = grasp::v1::GraspForceOptimizer::NewStub(channel_);
  auto reader = stub->WatchTraces(&context, request);
  grasp::v1::TraceEvent event;
  while (reader->Read(&event)) {
    if (!on_event(event)) {
      context.TryCancel();
      break;
    }
  }
  grpc::Status status = reader->Finish();
  std::lock_guard<std::mutex> lock(watch_mutex_);
  watch_context_ = nullptr;
  return status;
}

void Remote::Cancel() {
  std::lock_guard<std::mutex> lock(watch_mutex_);
  cancelled_ = true;
  if (watch_context_ != nullptr) watch_context_->TryCancel();
}

grpc::Status Remote::Health(const std::string& service, std::string* serving_status) {
  grpc::ClientContext context;
  Prepare(&context);
  grpc::health::v1::HealthCheckRequest request;
  request.set_service(service);
  grpc::health::v1::HealthCheckResponse response;
  const grpc::Status status =
      grpc::health::v1::Health::NewStub(channel_)->Check(&context, request, &response);
  *serving_status = grpc::health::v1::HealthCheckResponse::ServingStatus_Name(response.status());
  return status;
}

std::string DescribeError(const std::string& server, const grpc::Status& status) {
  std::string line = std::string(grasp::convert::GrpcCodeName(status.error_code())) + ": " +
                     status.error_message();
  switch (status.error_code()) {
    case grpc::UNAVAILABLE:
      // graspd's own refusal while it shuts down, gRPC's as the shutdown
      // ends a call ("Cancelling all calls"), or no graspd there.
      if (status.error_message().find("graspd is draining") != std::string::npos ||
          status.error_message() == "Cancelling all calls") {
        return "graspd at " + server + " is shutting down (" + line + ")";
      }
      return "cannot reach graspd at " + server + " (" + line + ")";
    case grpc::DEADLINE_EXCEEDED:
      return "no answer from " + server + " before the deadline (" + line + ")";
    case grpc::UNAUTHENTICATED:
      return line + " (pass --token-file)";
    default:
      return line;
  }
}

}  // namespace graspctl
