// graspctl: solve grasp force requests offline (--local) or against graspd.
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

#include "convert/conversion.h"
#include "grasp/core/solver.h"
#include "bench.h"
#include "output.h"
#include "remote.h"
#include "report.h"
#include "request_file.h"

namespace {

constexpr int kExitOk = 0;
constexpr int kExitNotServing = 1;
constexpr int kExitUsage = 2;
constexpr int kExitRejected = 3;    // invalid, infeasible or unreachable request
constexpr int kExitTransport = 4;   // unreachable server, deadline, auth, ...
constexpr int kExitUnsafe = 5;      // CONE_VIOLATED: forces shown, not safe to apply
constexpr int kExitInternal = 6;    // INTERNAL_ERROR: a failure inside graspd or the core

const char kUsage[] =
    "usage: graspctl COMMAND [flags]\n"
    "\n"
    "commands:\n"
    "  solve   --request FILE.json (--local | --server ADDR) [--json]\n"
    "          solve one SolveRequest (proto3 JSON; '-' reads stdin) and print\n"
    "          a table, or the SolveResponse as JSON with --json\n"
    "  stream  --request FILE.json (--local | --server ADDR) [--jsonl]\n"
    "          [--html FILE.html] [--svg FILE.svg]\n"
    "          a line per iteration (phase, index, normal forces, margins, cost),\n"
    "          then the answer; --jsonl prints every SolveEvent as one JSON line;\n"
    "          --html writes a self-contained page with the paper's Fig. 2 plots\n"
    "          and the final forces, --svg the same plots drawn by gnuplot\n"
    "  health  --server ADDR [--service NAME]\n"
    "          grpc.health.v1 Check; exit 0 when SERVING\n"
    "  bench   --server ADDR --request FILE.json [--rpc solve|stream|check]\n"
    "          [--concurrency N] [--duration SECONDS] [--warmup SECONDS] [--rate REQ_PER_S]\n"
    "          [--ids N] [--json]\n"
    "          load: closed loop over N connections, or open loop at a fixed rate;\n"
    "          --ids cycles N distinct grasp ids (0: the file's own); a progress\n"
    "          line per second, then req/s, latency p50/p90/p99/p99.9, errors\n"
    "\n"
    "remote flags:\n"
    "  --server ADDR       graspd address, e.g. 127.0.0.1:50051\n"
    "  --timeout SECONDS   deadline of the call (default 10)\n"
    "  --tls               use TLS with the system's root certificates\n"
    "  --tls-ca FILE       use TLS with these PEM root certificates\n"
    "  --token-file FILE   send 'authorization: Bearer <token>' (or GRASPCTL_TOKEN)\n"
    "\n"
    "exit status: 0 success, 1 not serving, 2 usage or unreadable request,\n"
    "3 request rejected (invalid, infeasible, margin unreachable), 4 transport\n"
    "error (unreachable, deadline, authentication, capacity).\n";

struct Args {
  std::string command;
  std::string request;
  std::string service;
  bool local = false;
  graspctl::BenchOptions bench;
  bool json = false;
  bool jsonl = false;
  std::string html;
  std::string svg;
  graspctl::RemoteOptions remote;
  std::string token_file;
};

bool Parse(int argc, char** argv, Args* a, std::string* error) {
  if (argc < 2) {
    *error = "missing command";
    return false;
  }
  a->command = argv[1];
  for (int i = 2; i < argc; ++i) {
    std::string arg = argv[i];
    std::string value;
    const size_t eq = arg.find('=');
    const bool inline_value = eq != std::string::npos;
    if (inline_value) {
      value = arg.substr(eq + 1);
      arg = arg.substr(0, eq);
    }
    const auto take = [&](std::string* out) {
      if (inline_value) {
        *out = value;
        return true;
      }
      if (i + 1 >= argc) {
        *error = "flag " + arg + " needs a value";
        return false;
      }
      *out = argv[++i];
      return true;
    };
    if (arg == "--local") {
      a->local = true;
    } else if (arg == "--json") {
      a->json = true;
    } else if (arg == "--jsonl") {
      a->jsonl = true;
    } else if (arg == "--tls") {
      a->remote.tls = true;
    } else if (arg == "--request") {
      if (!take(&a->request)) return false;
    } else if (arg == "--server") {
      if (!take(&a->remote.server)) return false;
    } else if (arg == "--rpc") {
      if (!take(&a->bench.rpc)) return false;
      if (a->bench.rpc != "solve" && a->bench.rpc != "stream" && a->bench.rpc != "check") {
        *error = "--rpc is solve, stream or check";
        return false;
      }
    } else if (arg == "--concurrency" || arg == "--duration" || arg == "--warmup" || arg == "--rate" ||
               arg == "--ids") {
      std::string v;
      if (!take(&v)) return false;
      char* end = nullptr;
      const double x = std::strtod(v.c_str(), &end);
      if (end == v.c_str() || *end != '\0' || !(x >= 0)) {
        *error = arg + " needs a number >= 0";
        return false;
      }
      if (arg == "--concurrency") a->bench.concurrency = static_cast<int>(x);
      if (arg == "--duration") a->bench.duration_seconds = x;
      if (arg == "--warmup") a->bench.warmup_seconds = x;
      if (arg == "--rate") a->bench.rate = x;
      if (arg == "--ids") a->bench.ids = static_cast<int>(x);
    } else if (arg == "--html") {
      if (!take(&a->html)) return false;
    } else if (arg == "--svg") {
      if (!take(&a->svg)) return false;
    } else if (arg == "--service") {
      if (!take(&a->service)) return false;
    } else if (arg == "--tls-ca") {
      if (!take(&a->remote.tls_ca)) return false;
    } else if (arg == "--token-file") {
      if (!take(&a->token_file)) return false;
    } else if (arg == "--timeout") {
      std::string t;
      if (!take(&t)) return false;
      char* end = nullptr;
      a->remote.timeout_seconds = std::strtod(t.c_str(), &end);
      if (end == t.c_str() || *end != '\0' || !(a->remote.timeout_seconds > 0)) {
        *error = "--timeout needs a positive number of seconds";
        return false;
      }
    } else {
      *error = "unknown argument '" + arg + "'";
      return false;
    }
  }
  if (!a->token_file.empty()) {
    std::ifstream in(a->token_file);
    if (!in) {
      *error = "cannot read --token-file '" + a->token_file + "'";
      return false;
    }
    std::getline(in, a->remote.token);
  } else if (const char* t = std::getenv("GRASPCTL_TOKEN")) {
    a->remote.token = t;
  }
  return true;
}

bool Succeeded(const grasp::v1::SolveResponse& r) {
  return r.status() == grasp::v1::OPTIMAL || r.status() == grasp::v1::ITERATION_LIMIT;
}

// The core, in this process, with the same conversions as graspd.
grasp::v1::SolveResponse SolveLocally(
    const grasp::v1::SolveRequest& request,
    const std::function<bool(const grasp::v1::SolveEvent&)>& on_event) {
  grasp::v1::SolveResponse response;
  grasp::convert::CoreRequest core;
  std::string error;
  if (!grasp::convert::FromProto(request, &core, &error)) {
    response.set_status(grasp::v1::INVALID_INPUT);
    response.set_message(error);
  } else {
    grasp::SolveHooks hooks;
    if (on_event) {
      hooks.trace_every = std::max(1, request.options().trace_every());
      hooks.on_iteration = [&](const grasp::IterationEvent& e) {
        grasp::v1::SolveEvent event;
        grasp::convert::ToProto(e, event.mutable_iteration());
        return on_event(event);
      };
    }
    grasp::convert::ToProto(
        grasp::Solve(core.grasp, core.wrench, core.options, nullptr, hooks), &response);
  }
  response.set_grasp_id(request.grasp().id());
  return response;
}

int Report(const grasp::v1::SolveResponse& response, bool json) {
  const bool unsafe = response.status() == grasp::v1::CONE_VIOLATED;
  if (json) {
    std::cout << grasp::convert::ToJson(response, true) << "\n";
  } else if (Succeeded(response) || unsafe) {
    graspctl::PrintTable(response, std::cout);
  }
  for (const std::string& w : response.warnings()) {
    std::cerr << "graspctl: warning: " << w << "\n";
  }
  if (!Succeeded(response)) {
    std::cerr << "graspctl: " << grasp::v1::SolveStatus_Name(response.status()) << ": "
              << response.message() << "\n";
    if (unsafe) return kExitUnsafe;
    if (response.status() == grasp::v1::INTERNAL_ERROR) return kExitInternal;
    return kExitRejected;
  }
  return kExitOk;
}

int ReportRpcError(const Args& args, const grpc::Status& status) {
  std::cerr << "graspctl: " << graspctl::DescribeError(args.remote.server, status) << "\n";
  switch (status.error_code()) {
    case grpc::INVALID_ARGUMENT:
    case grpc::FAILED_PRECONDITION: return kExitRejected;
    case grpc::INTERNAL: return kExitInternal;
    default: return kExitTransport;
  }
}

int SolveCommand(const Args& args, const grasp::v1::SolveRequest& request) {
  if (args.local) return Report(SolveLocally(request, {}), args.json);
  graspctl::Remote remote(args.remote);
  grasp::v1::SolveResponse response;
  const grpc::Status status = remote.Solve(request, &response);
  if (!status.ok()) return ReportRpcError(args, status);
  return Report(response, args.json);
}

int StreamCommand(const Args& args, const grasp::v1::SolveRequest& request) {
  grasp::v1::SolveResponse result;
  bool have_result = false;
  graspctl::Trace trace;
  trace.request = request;
  const bool keep = !args.html.empty() || !args.svg.empty();
  const auto on_event = [&](const grasp::v1::SolveEvent& e) {
    if (keep && e.has_iteration()) trace.iterations.push_back(e.iteration());
    if (args.jsonl) {
      std::cout << grasp::convert::ToJson(e, false) << "\n";
    } else if (e.has_iteration()) {
      graspctl::PrintIterationLine(e.iteration(), std::cout);
    }
    if (e.has_result()) {
      result = e.result();
      have_result = true;
    }
    std::cout.flush();
    return true;
  };
  if (args.local) {
    result = SolveLocally(request, on_event);
    if (args.jsonl && Succeeded(result)) {
      grasp::v1::SolveEvent last;
      *last.mutable_result() = result;
      on_event(last);
    }
    have_result = true;
  } else {
    graspctl::Remote remote(args.remote);
    const grpc::Status status = remote.Stream(request, on_event);
    if (!status.ok()) return ReportRpcError(args, status);
  }
  if (!have_result) {
    std::cerr << "graspctl: the stream ended without a result\n";
    return kExitTransport;
  }
  trace.result = result;
  std::string error;
  if (!args.html.empty() && !graspctl::WriteHtmlReport(trace, args.html, &error)) {
    std::cerr << "graspctl: " << error << "\n";
    return kExitUsage;
  }
  if (!args.svg.empty() && !graspctl::WriteSvgReport(trace, args.svg, &error)) {
    std::cerr << "graspctl: " << error << "\n";
    return kExitUsage;
  }
  if (args.jsonl) return Succeeded(result) ? kExitOk : Report(result, false);
  return Report(result, false);
}

int HealthCommand(const Args& args) {
  graspctl::Remote remote(args.remote);
  std::string serving;
  const grpc::Status status = remote.Health(args.service, &serving);
  if (!status.ok()) return ReportRpcError(args, status);
  std::cout << serving << "\n";
  return serving == "SERVING" ? kExitOk : kExitNotServing;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 2 && (std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0 ||
                    std::strcmp(argv[1], "help") == 0)) {
    std::cout << kUsage;
    return kExitOk;
  }
  Args args;
  std::string error;
  if (!Parse(argc, argv, &args, &error)) {
    std::cerr << "graspctl: " << error << "\n\n" << kUsage;
    return kExitUsage;
  }
  if (args.command == "health") {
    if (args.remote.server.empty()) {
      std::cerr << "graspctl: health needs --server ADDR\n";
      return kExitUsage;
    }
    return HealthCommand(args);
  }
  if (args.command == "bench") {
    if (args.remote.server.empty() || args.request.empty()) {
      std::cerr << "graspctl: bench needs --server ADDR and --request FILE.json\n";
      return kExitUsage;
    }
    grasp::v1::SolveRequest request;
    if (!graspctl::ReadRequest(args.request, &request, &error)) {
      std::cerr << "graspctl: " << error << "\n";
      return kExitUsage;
    }
    graspctl::BenchOptions b = args.bench;
    b.remote = args.remote;
    b.json = args.json;
    return graspctl::RunBench(b, request);
  }
  if (args.command != "solve" && args.command != "stream") {
    std::cerr << "graspctl: unknown command '" << args.command << "'\n\n" << kUsage;
    return kExitUsage;
  }
  if (args.request.empty()) {
    std::cerr << "graspctl: " << args.command << " needs --request FILE.json\n";
    return kExitUsage;
  }
  if (args.local == !args.remote.server.empty()) {
    std::cerr << "graspctl: give exactly one of --local and --server ADDR\n";
    return kExitUsage;
  }
  grasp::v1::SolveRequest request;
  if (!graspctl::ReadRequest(args.request, &request, &error)) {
    std::cerr << "graspctl: " << error << "\n";
    return kExitUsage;
  }
  return args.command == "solve" ? SolveCommand(args, request) : StreamCommand(args, request);
}
