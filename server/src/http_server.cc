#include "http_server.h"

#include <CivetServer.h>
#include <google/protobuf/struct.pb.h>
#include <netdb.h>
#include <spdlog/spdlog.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <thread>

#include "convert/conversion.h"
#include "convert/grpc_status.h"
#include "grasp_web_assets.h"
#include "live_view_policy.h"

namespace graspd {
namespace {

bool WriteAll(mg_connection* conn, const std::string& text) {
  return mg_write(conn, text.data(), text.size()) == static_cast<int>(text.size());
}

// headers: extra header lines, each ending in \r\n.
void Reply(mg_connection* conn, int code, const char* reason, const char* type,
           const std::string& body, const std::string& headers = "") {
  WriteAll(conn,
           "HTTP/1.1 " + std::to_string(code) + " " + reason + "\r\nContent-Type: " + type +
               "\r\nCache-Control: no-store\r\nContent-Length: " + std::to_string(body.size()) +
               "\r\n" + headers + "Connection: close\r\n\r\n" + body);
}

// A refusal before the body has been read: civetweb's error reply, which
// also closes the connection at once instead of reading and discarding a
// body that may never end.
void Refuse(mg_connection* conn, int code, const std::string& message) {
  mg_send_http_error(conn, code, "%s", message.c_str());
}

// Where this host reaches a listener bound to address ("host:port", a
// wildcard host meaning loopback).
std::string ReachableHost(const std::string& address) {
  const size_t colon = address.rfind(':');
  std::string host = colon == std::string::npos ? "" : address.substr(0, colon);
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);
  }
  if (host.empty() || host == "0.0.0.0") return "127.0.0.1";
  if (host == "::") return "::1";
  return host;
}

// Opens a TCP connection to host:port and closes it again.
void ConnectOnce(const std::string& host, int port) {
  addrinfo hints{};
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  if (getaddrinfo(host.c_str(), std::to_string(port).c_str(), &hints, &found) != 0) return;
  const int fd = socket(found->ai_family, SOCK_STREAM, 0);
  if (fd >= 0) {
    connect(fd, found->ai_addr, found->ai_addrlen);
    close(fd);
  }
  freeaddrinfo(found);
}

std::string Header(mg_connection* conn, const char* name) {
  const char* value = mg_get_header(conn, name);
  return value != nullptr ? value : "";
}

// Reads the body, chunked or not, up to limit bytes; false when it is
// longer (what was read so far is discarded) or the client stops sending.
bool ReadBody(mg_connection* conn, size_t limit, std::string* body, bool* too_large) {
  char buf[16384];
  *too_large = false;
  for (;;) {
    const int n = mg_read(conn, buf, sizeof buf);
    if (n == 0) return true;
    if (n < 0) return false;
    if (body->size() + static_cast<size_t>(n) > limit) {
      *too_large = true;
      body->clear();
      return false;
    }
    body->append(buf, static_cast<size_t>(n));
  }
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

// Access-Control-Allow-Origin for a configured origin; none otherwise (the
// same origin needs none).
std::string CorsHeaders(const LiveViewPolicy& policy, const std::string& origin) {
  if (!policy.Configured(origin)) return "";
  return "Access-Control-Allow-Origin: " + origin + "\r\nVary: Origin\r\n";
}

// A CORS preflight: answered for configured origins only.
void AnswerPreflight(const LiveViewPolicy& policy, mg_connection* conn, const char* methods) {
  const std::string origin = Header(conn, "Origin");
  if (!policy.Configured(origin)) {
    Reply(conn, 403, "Forbidden", "text/plain", "origin not allowed (--live-view-origins)\n");
    return;
  }
  Reply(conn, 204, "No Content", "text/plain", "",
        CorsHeaders(policy, origin) + "Access-Control-Allow-Methods: " + methods +
            "\r\n"
            "Access-Control-Allow-Headers: Authorization, Content-Type\r\n"
            "Access-Control-Max-Age: 600\r\n");
}

// The live view's origin, token-transport and token checks; false when the
// request was refused (and answered). Nothing of a body is read before.
bool AdmitLiveCall(const LiveViewPolicy& policy, const SolveService* service, mg_connection* conn) {
  const mg_request_info* info = mg_get_request_info(conn);
  if (!policy.OriginAllowed(Header(conn, "Origin"), Header(conn, "Host"))) {
    Refuse(conn, 403, "the live view answers its own pages only (and --live-view-origins)\n");
    return false;
  }
  const std::string authorization = Header(conn, "Authorization");
  if (!authorization.empty() && !policy.TokenAllowedFrom(info->remote_addr)) {
    Refuse(conn, 403,
           "gRPC uses TLS, but this HTTP port does not: a bearer token is accepted here from "
           "loopback only\n");
    return false;
  }
  if (!service->Authorized(authorization)) {
    Refuse(conn, 401, "missing or wrong 'Authorization: Bearer <token>'\n");
    return false;
  }
  return true;
}

}  // namespace

class HttpServer::MetricsHandler : public CivetHandler {
 public:
  explicit MetricsHandler(Metrics* metrics) : metrics_(metrics) {}
  bool handleGet(CivetServer*, mg_connection* conn) override {
    Reply(conn, 200, "OK", "text/plain; version=0.0.4; charset=utf-8", metrics_->Scrape());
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
  LiveSolveHandler(const Config& config, SolveService* service)
      : config_(config),
        service_(service),
        policy_(config.live_view_origins, !config.tls_cert.empty()) {}

  bool handleOptions(CivetServer*, mg_connection* conn) override {
    AnswerPreflight(policy_, conn, "POST");
    return true;
  }

  bool handlePost(CivetServer*, mg_connection* conn) override {
    const mg_request_info* info = mg_get_request_info(conn);
    const std::string authorization = Header(conn, "Authorization");
    // Everything that needs no body is decided before a byte of it is read.
    if (!AdmitLiveCall(policy_, service_, conn)) return true;
    const std::string cors = CorsHeaders(policy_, Header(conn, "Origin"));
    const size_t limit = static_cast<size_t>(config_.max_message_bytes);
    std::string body;
    bool too_large = info->content_length > static_cast<long long>(limit);
    if (too_large || !ReadBody(conn, limit, &body, &too_large)) {
      Refuse(conn, too_large ? 413 : 400,
             too_large
                 ? "request larger than " + std::to_string(limit) + " bytes (--max-message-bytes)\n"
                 : std::string("request body not received\n"));
      return true;
    }
    grasp::v1::SolveRequest request;
    std::string error;
    if (!grasp::convert::ParseJson(body, &request, &error)) {
      Reply(conn, 400, "Bad Request", "text/plain", "not a SolveRequest: " + error + "\n", cors);
      return true;
    }
    CallInfo call;
    call.rpc = "LiveView";
    call.peer = std::string("http:") + info->remote_addr;
    call.authorization = authorization;
    call.read_only = true;
    // A bound on a browser-started solve; disconnects show as failed writes.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    call.deadline_passed = [deadline] { return std::chrono::steady_clock::now() > deadline; };
    // civetweb gives up a write that has not gone out within its request
    // timeout (--stall-timeout): a reader that long stalled is ended.
    bool stalled = false;
    call.stalled = [&stalled] { return stalled; };
    const auto stall_bound = std::chrono::duration<double>(config_.stall_timeout_seconds * 0.9);

    WriteAll(conn,
             "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\n"
             "X-Accel-Buffering: no\r\n" +
                 cors + "Connection: close\r\n\r\n");
    const EventSink sink = [conn, &stalled, stall_bound](const grasp::v1::SolveEvent& e) {
      const bool result = e.has_result();
      const std::string data = result ? grasp::convert::ToJson(e.result(), false)
                                      : grasp::convert::ToJson(e.iteration(), false);
      const auto start = std::chrono::steady_clock::now();
      const bool ok = WriteAll(conn, std::string("event: ") + (result ? "result" : "iteration") +
                                         "\ndata: " + data + "\n\n");
      if (!ok && std::chrono::steady_clock::now() - start >= stall_bound) stalled = true;
      return ok;
    };
    const auto start = std::chrono::steady_clock::now();
    InflightScope inflight(service_->metrics());
    Outcome outcome = service_->Serve(call, request, &sink);
    CallEnd end = SolveService::EndOf(outcome);
    if (end.code == grpc::OK) {
      grasp::v1::SolveEvent last;
      *last.mutable_result() = outcome.response;
      if (sink(last)) {
        service_->metrics()->CountStreamEvent();
      } else {
        end = {grpc::CANCELLED, stalled ? service_->StalledMessage()
                                        : std::string("client stopped reading the stream")};
        outcome.label = stalled ? "stalled" : "cancelled";
      }
    } else if (!stalled) {
      google::protobuf::Struct error_event;  // {"code": ..., "message": ...}
      (*error_event.mutable_fields())["code"].set_string_value(
          grasp::convert::GrpcCodeName(end.code));
      (*error_event.mutable_fields())["message"].set_string_value(end.message);
      WriteAll(conn, "event: error\ndata: " + grasp::convert::ToJson(error_event, false) + "\n\n");
    }
    service_->Record(call, start, outcome, end);
    return true;
  }

 private:
  const Config config_;
  SolveService* service_;
  const LiveViewPolicy policy_;
};

// /live/watch?prefix=P[&sample=F]: WatchTraces as server-sent events, one
// "trace" event (a TraceEvent as JSON) per event, under the same checks as
// /live/solve and the same --max-watchers bound as WatchTraces.
class HttpServer::LiveWatchHandler : public CivetHandler {
 public:
  LiveWatchHandler(const Config& config, SolveService* service)
      : service_(service), policy_(config.live_view_origins, !config.tls_cert.empty()) {}

  bool handleOptions(CivetServer*, mg_connection* conn) override {
    AnswerPreflight(policy_, conn, "GET");
    return true;
  }

  bool handleGet(CivetServer*, mg_connection* conn) override {
    if (!AdmitLiveCall(policy_, service_, conn)) return true;
    const std::string cors = CorsHeaders(policy_, Header(conn, "Origin"));
    grasp::v1::WatchTracesRequest request;
    std::string value;
    if (CivetServer::getParam(conn, "prefix", value)) request.set_grasp_id_prefix(value);
    if (CivetServer::getParam(conn, "sample", value)) {
      char* end = nullptr;
      request.set_sample_fraction(std::strtod(value.c_str(), &end));
      if (end == value.c_str() || *end != '\0') request.set_sample_fraction(-1);
    }
    TraceHub::Subscription watcher;
    const Outcome refused = service_->Watch(request, &watcher);
    if (refused.refusal != Refusal::kNone) {
      const int code = refused.refusal == Refusal::kAtCapacity ? 429
                       : refused.refusal == Refusal::kDraining ? 503
                                                               : 400;
      Reply(conn, code,
            code == 429   ? "Too Many Requests"
            : code == 503 ? "Service Unavailable"
                          : "Bad Request",
            "text/plain", refused.message + "\n", cors);
      return true;
    }
    if (!WriteAll(conn,
                  "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\n"
                  "Cache-Control: no-store\r\nX-Accel-Buffering: no\r\n" +
                      cors + "Connection: close\r\n\r\n")) {
      return true;
    }
    std::vector<TraceHub::EventPtr> events;
    auto quiet_since = std::chrono::steady_clock::now();
    for (;;) {
      if (!watcher->Take(&events, std::chrono::milliseconds(200))) {
        WriteAll(conn, "event: end\ndata: \"graspd is draining\"\n\n");
        return true;
      }
      for (const TraceHub::EventPtr& e : events) {
        // A write that fails or passes civetweb's request timeout ends the
        // watch; the queue drops meanwhile, the solves never wait.
        if (!WriteAll(conn, "event: trace\ndata: " + grasp::convert::ToJson(*e, false) + "\n\n")) {
          return true;
        }
      }
      const auto now = std::chrono::steady_clock::now();
      if (!events.empty()) {
        quiet_since = now;
      } else if (now - quiet_since > std::chrono::seconds(2)) {
        // A comment line: finds a page that went away while traffic is quiet.
        if (!WriteAll(conn, ": quiet\n\n")) return true;
        quiet_since = now;
      }
    }
  }

 private:
  SolveService* service_;
  const LiveViewPolicy policy_;
};

HttpServer::HttpServer(const Config& config, Metrics* metrics, SolveService* service)
    : config_(config), metrics_(metrics), service_(service) {}

HttpServer::~HttpServer() {
  if (!server_) return;
  // civetweb's accept loop sees a stop only when its poll returns (a second
  // without traffic): a connection to the listener makes it return at once,
  // so that graspd exits as soon as it has drained.
  std::atomic<bool> closed{false};
  std::thread waker([this, &closed] {
    for (int i = 0; i < 100 && !closed; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
      ConnectOnce(listen_host_, port_);
    }
  });
  server_->close();
  closed = true;
  waker.join();
}

int HttpServer::Start(const std::string& address, std::string* error) {
  // Each connection holds a thread while its request is read: many threads,
  // and a short request timeout (which civetweb also applies to each
  // write), so that idle or half-sent connections cannot hold /metrics
  // back. No cross-origin grants beyond the live view's own
  // (civetweb's default is "*").
  const std::vector<std::string> options = {
      "listening_ports",
      address,
      "num_threads",
      std::to_string(config_.http_threads),
      "request_timeout_ms",
      std::to_string(static_cast<long>(config_.stall_timeout_seconds * 1000)),
      "access_control_allow_origin",
      ""};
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
    watch_handler_ = std::make_unique<LiveWatchHandler>(config_, service_);
    server_->addHandler("/live", page_handler_.get());
    server_->addHandler("/live/solve", solve_handler_.get());
    server_->addHandler("/live/watch", watch_handler_.get());
  }
  const std::vector<int> ports = server_->getListeningPorts();
  if (ports.empty()) {
    *error = "no listening port";
    return 0;
  }
  listen_host_ = ReachableHost(address);
  port_ = ports.front();
  return port_;
}

}  // namespace graspd
