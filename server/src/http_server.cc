#include "http_server.h"

#include <chrono>
#include <cstring>

#include <CivetServer.h>
#include <google/protobuf/struct.pb.h>
#include <prometheus/text_serializer.h>
#include <spdlog/spdlog.h>

#include "convert/conversion.h"
#include "convert/grpc_status.h"
#include "grasp_web_assets.h"

namespace graspd {
namespace {

bool WriteAll(mg_connection* conn, const std::string& text) {
  return mg_write(conn, text.data(), text.size()) == static_cast<int>(text.size());
}

void Reply(mg_connection* conn, int code, const char* reason, const char* type,
           const std::string& body) {
  WriteAll(conn, "HTTP/1.1 " + std::to_string(code) + " " + reason +
                     "\r\nContent-Type: " + type +
                     "\r\nCache-Control: no-store\r\nContent-Length: " +
                     std::to_string(body.size()) + "\r\nConnection: close\r\n\r\n" + body);
}

std::string LivePage() {
  std::string page = grasp::web::kLivePage;
  const auto put = [&page](const char* key, const char* value) {
    const size_t at = page.find(key);
    if (at != std::string::npos) page.replace(at, std::strlen(key), value);
  };
  put("@CSS@", grasp::web::kUplotCss);
  put("@JS@", grasp::web::kUplotJs);  // last: nothing inside it is replaced
  return page;
}

}  // namespace

class HttpServer::MetricsHandler : public CivetHandler {
 public:
  explicit MetricsHandler(Metrics* metrics) : metrics_(metrics) {}
  bool handleGet(CivetServer*, mg_connection* conn) override {
    const std::string text =
        prometheus::TextSerializer().Serialize(metrics_->registry()->Collect());
    Reply(conn, 200, "OK", "text/plain; version=0.0.4; charset=utf-8", text);
    return true;
  }

 private:
  Metrics* metrics_;
};

class HttpServer::LivePageHandler : public CivetHandler {
 public:
  LivePageHandler() : page_(LivePage()) {}
  bool handleGet(CivetServer*, mg_connection* conn) override {
    Reply(conn, 200, "OK", "text/html; charset=utf-8", page_);
    return true;
  }

 private:
  const std::string page_;
};

class HttpServer::LiveSolveHandler : public CivetHandler {
 public:
  LiveSolveHandler(const Config& config, GraspService* service)
      : config_(config), service_(service) {}

  bool handlePost(CivetServer*, mg_connection* conn) override {
    const mg_request_info* info = mg_get_request_info(conn);
    if (info->content_length > config_.max_message_bytes) {
      Reply(conn, 413, "Payload Too Large", "text/plain", "request larger than --max-message-bytes\n");
      return true;
    }
    const std::string body = CivetServer::getPostData(conn);
    grasp::v1::SolveRequest request;
    std::string error;
    if (!grasp::convert::ParseJson(body, &request, &error)) {
      Reply(conn, 400, "Bad Request", "text/plain", "not a SolveRequest: " + error + "\n");
      return true;
    }
    CallInfo call;
    call.rpc = "LiveView";
    call.peer = std::string("http:") + info->remote_addr;
    if (const char* auth = mg_get_header(conn, "Authorization")) call.authorization = auth;
    call.read_only = true;
    // A bound on a browser-started solve; disconnects show as failed writes.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    call.deadline_passed = [deadline] { return std::chrono::steady_clock::now() > deadline; };

    WriteAll(conn,
             "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\n"
             "X-Accel-Buffering: no\r\nConnection: close\r\n\r\n");
    const EventSink sink = [conn](const grasp::v1::SolveEvent& e) {
      const bool result = e.has_result();
      const std::string data = result ? grasp::convert::ToJson(e.result(), false)
                                      : grasp::convert::ToJson(e.iteration(), false);
      return WriteAll(conn, std::string("event: ") + (result ? "result" : "iteration") +
                                "\ndata: " + data + "\n\n");
    };
    grasp::v1::SolveResponse response;
    const grpc::Status status = service_->Serve(call, request, &response, &sink);
    if (!status.ok()) {
      google::protobuf::Struct error_event;  // {"code": ..., "message": ...}
      (*error_event.mutable_fields())["code"].set_string_value(
          grasp::convert::GrpcCodeName(status.error_code()));
      (*error_event.mutable_fields())["message"].set_string_value(status.error_message());
      WriteAll(conn, "event: error\ndata: " + grasp::convert::ToJson(error_event, false) + "\n\n");
    }
    return true;
  }

 private:
  const Config config_;
  GraspService* service_;
};

HttpServer::HttpServer(const Config& config, Metrics* metrics, GraspService* service)
    : config_(config), metrics_(metrics), service_(service) {}

HttpServer::~HttpServer() {
  if (server_) server_->close();
}

int HttpServer::Start(const std::string& address, std::string* error) {
  const std::vector<std::string> options = {
      "listening_ports", address, "num_threads", "4", "request_timeout_ms", "65000"};
  try {
    server_ = std::make_unique<CivetServer>(options);
  } catch (const std::exception& e) {
    *error = e.what();
    return 0;
  }
  metrics_handler_ = std::make_unique<MetricsHandler>(metrics_);
  server_->addHandler("/metrics", metrics_handler_.get());
  if (config_.live_view && service_ != nullptr) {
    page_handler_ = std::make_unique<LivePageHandler>();
    solve_handler_ = std::make_unique<LiveSolveHandler>(config_, service_);
    server_->addHandler("/live", page_handler_.get());
    server_->addHandler("/live/solve", solve_handler_.get());
  }
  const std::vector<int> ports = server_->getListeningPorts();
  if (ports.empty()) {
    *error = "no listening port";
    return 0;
  }
  return ports.front();
}

}  // namespace graspd
