// graspctl: solve grasp force requests offline (--local) or against graspd.
#include <pthread.h>
#include <signal.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "convert/conversion.h"
#include "convert/solve_step.h"
#include "convert/status_table.h"
#include "grasp/core/solver.h"
#include "bench.h"
#include "output.h"
#include "remote.h"
#include "report.h"
#include "request_file.h"

namespace {

using grasp::convert::kExitInternal;
using grasp::convert::kExitNotServing;
using grasp::convert::kExitOk;
using grasp::convert::kExitRejected;
using grasp::convert::kExitTransport;
using grasp::convert::kExitUnsafe;
using grasp::convert::kExitUsage;

// Each command's synopsis; `graspctl COMMAND --help` prints one of them
// with the flags shared by every command.
struct Command {
  const char* name;
  const char* usage;
};
const Command kCommands[] = {
    {"solve",
     "  solve   --request FILE.json (--local | --server ADDR) [--json] [--cold-start]\n"
     "          solve one SolveRequest (proto3 JSON; '-' reads stdin) and print\n"
     "          a table, or the SolveResponse as JSON with --json\n"
     "  solve   --requests FILE.jsonl (--local | --server ADDR) [--batch-size N]\n"
     "          [--cold-start]\n"
     "          one SolveRequest per line ('-' reads stdin), sent in SolveBatch\n"
     "          calls of at most N items (default 1000, graspd's limit); prints\n"
     "          one SolveResponse per line, in order, and a count of statuses\n"
     "          on stderr. Exit: 0 when every item is safe (OPTIMAL,\n"
     "          ITERATION_LIMIT), else 6 if any INTERNAL_ERROR, else 5 if any\n"
     "          CONE_VIOLATED, else 3 (some request refused)\n"},
    {"stream",
     "  stream  --request FILE.json (--local | --server ADDR) [--jsonl]\n"
     "          [--html FILE.html] [--svg FILE.svg] [--cold-start]\n"
     "          a line per iteration (phase, index, normal forces, margins, cost),\n"
     "          then the answer; --jsonl prints every SolveEvent as one JSON line;\n"
     "          --html writes a self-contained page with the paper's Fig. 2 plots\n"
     "          and the final forces, --svg the same plots drawn by gnuplot.\n"
     "          graspd warm-starts a grasp id it has solved before (no initial\n"
     "          iterations then): --cold-start shows the whole run\n"},
    {"watch",
     "  watch   --server ADDR [--prefix P] [--sample F] [--jsonl]\n"
     "          other callers' traffic as graspd serves it (WatchTraces): a line\n"
     "          per iteration (grasp id, call, phase, index, normal forces,\n"
     "          margins, cost) and per result, or every TraceEvent as a JSON\n"
     "          line with --jsonl; only ids starting with P; a fraction F of\n"
     "          the calls (default all). Runs until interrupted (exit 0) or\n"
     "          graspd ends the watch (draining: exit 4)\n"},
    {"health",
     "  health  --server ADDR [--service NAME]\n"
     "          grpc.health.v1 Check; exit 0 when SERVING\n"},
    {"bench",
     "  bench   --server ADDR --request FILE.json [--rpc solve|stream|check]\n"
     "          [--concurrency N] [--duration SECONDS] [--warmup SECONDS] [--rate REQ_PER_S]\n"
     "          [--ids N] [--json] [--cold-start]\n"
     "          load: closed loop over N connections, or open loop at a fixed rate;\n"
     "          --ids cycles N distinct grasp ids (0: the file's own); a progress\n"
     "          line per second, then req/s, latency p50/p90/p99/p99.9, errors\n"},
};

const char kCommonUsage[] =
    "\n"
    "flags:\n"
    "  --cold-start        set options.coldStart: no warm start from graspd's cache\n"
    "  --help              this command's usage\n"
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
    "error (unreachable, deadline, authentication, capacity), 5 unsafe answer\n"
    "(CONE_VIOLATED: forces shown, not safe to apply), 6 internal error.\n";

std::string Usage(const std::string& only = "") {
  std::string text = only.empty() ? "usage: graspctl COMMAND [flags]\n\ncommands:\n"
                                  : "usage: graspctl " + only + " [flags]\n\n";
  for (const Command& c : kCommands) {
    if (only.empty() || only == c.name) text += c.usage;
  }
  return text + kCommonUsage;
}

bool KnownCommand(const std::string& name) {
  for (const Command& c : kCommands) {
    if (name == c.name) return true;
  }
  return false;
}

struct Args {
  std::string command;
  std::string request;
  std::string requests;  // solve --requests FILE.jsonl
  int batch_size = 1000;
  bool cold_start = false;
  bool help = false;
  std::string service;
  std::string prefix;        // watch --prefix
  double sample_fraction = 0;  // watch --sample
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
    if (arg == "--help" || arg == "-h") {
      a->help = true;
    } else if (arg == "--cold-start") {
      a->cold_start = true;
    } else if (arg == "--requests") {
      if (!take(&a->requests)) return false;
    } else if (arg == "--batch-size") {
      std::string v;
      if (!take(&v)) return false;
      char* end = nullptr;
      const long n = std::strtol(v.c_str(), &end, 10);
      if (end == v.c_str() || *end != '\0' || n < 1) {
        *error = "--batch-size needs a whole number >= 1";
        return false;
      }
      a->batch_size = static_cast<int>(n);
    } else if (arg == "--local") {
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
    } else if (arg == "--prefix") {
      if (!take(&a->prefix)) return false;
    } else if (arg == "--sample") {
      std::string v;
      if (!take(&v)) return false;
      char* end = nullptr;
      a->sample_fraction = std::strtod(v.c_str(), &end);
      const double f = a->sample_fraction;
      if (end == v.c_str() || *end != '\0' || !(f >= 0 && f <= 1)) {
        *error = "--sample needs a fraction in [0, 1] (0: every call)";
        return false;
      }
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
  if (grasp::convert::Prepare(request, &core, &response)) {
    grasp::SolveHooks hooks;
    if (on_event) {
      hooks.trace_every = std::max(1, request.options().trace_every());
      hooks.on_iteration = [&](const grasp::IterationEvent& e) {
        grasp::v1::SolveEvent event;
        grasp::convert::ToProto(e, event.mutable_iteration());
        return on_event(event);
      };
    }
    grasp::convert::Answer(request,
                           grasp::Solve(core.grasp, core.wrench, core.options, nullptr, hooks),
                           &response);
  }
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
    return grasp::convert::RowOf(response.status()).exit_code;
  }
  return kExitOk;
}

int ReportRpcError(const Args& args, const grpc::Status& status) {
  std::cerr << "graspctl: " << graspctl::DescribeError(args.remote.server, status) << "\n";
  return grasp::convert::ExitCodeOfRpcError(status.error_code());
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

// watch: until SIGINT/SIGTERM (taken by a thread that cancels the call, so
// that the output ends on a whole line) or the server ends the watch.
int WatchCommand(const Args& args) {
  // Blocked before gRPC starts its threads, so that they inherit the mask.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  graspctl::Remote remote(args.remote);
  std::atomic<bool> finished{false}, interrupted{false};
  std::thread waiter([&] {
    int sig = 0;
    sigwait(&signals, &sig);
    if (finished) return;
    interrupted = true;
    remote.Cancel();
  });
  grasp::v1::WatchTracesRequest request;
  request.set_grasp_id_prefix(args.prefix);
  request.set_sample_fraction(args.sample_fraction);
  const grpc::Status status = remote.Watch(request, [&](const grasp::v1::TraceEvent& e) {
    if (args.jsonl) {
      std::cout << grasp::convert::ToJson(e, false) << "\n";
    } else {
      std::cout << e.grasp_id() << " " << e.rpc() << " #" << e.call_id() << " ";
      if (e.event().has_iteration()) {
        graspctl::PrintIterationLine(e.event().iteration(), std::cout);
      } else {
        const grasp::v1::SolveResponse& r = e.event().result();
        std::cout << "result " << grasp::v1::SolveStatus_Name(r.status())
                  << (r.status() == grasp::v1::CONE_VIOLATED ? " UNSAFE" : "") << " iterations "
                  << r.iterations() << " min_margin " << r.min_margin() << " cost " << r.cost()
                  << (r.warm_started() ? " warm" : " cold") << "\n";
      }
    }
    std::cout.flush();
    return true;
  });
  // Wake the signal thread if the watch ended first.
  finished = true;
  if (!interrupted) pthread_kill(waiter.native_handle(), SIGTERM);
  waiter.join();
  if (interrupted) return kExitOk;
  return ReportRpcError(args, status);
}

// --request FILE.json, with --cold-start applied. False: reported, usage.
bool ReadRequestFile(const Args& args, grasp::v1::SolveRequest* request) {
  std::string error;
  if (!graspctl::ReadRequest(args.request, request, &error)) {
    std::cerr << "graspctl: " << error << "\n";
    return false;
  }
  if (args.cold_start) request->mutable_options()->set_cold_start(true);
  return true;
}

// --requests FILE.jsonl: one SolveRequest (proto3 JSON) per line, blank lines
// skipped, '-' for stdin; --cold-start applied. False: reported, usage.
bool ReadRequestLines(const Args& args, std::vector<grasp::v1::SolveRequest>* requests) {
  std::ifstream file;
  std::istream* in = &std::cin;
  if (args.requests != "-") {
    file.open(args.requests);
    if (!file) {
      std::cerr << "graspctl: cannot read requests file '" << args.requests << "'\n";
      return false;
    }
    in = &file;
  }
  std::string line;
  for (int number = 1; std::getline(*in, line); ++number) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    grasp::v1::SolveRequest request;
    std::string error;
    if (!grasp::convert::ParseJson(line, &request, &error)) {
      std::cerr << "graspctl: " << args.requests << " line " << number
                << " is not a SolveRequest: " << error << "\n";
      return false;
    }
    if (args.cold_start) request.mutable_options()->set_cold_start(true);
    requests->push_back(std::move(request));
  }
  return true;
}

// solve --requests: SolveBatch calls of at most --batch-size items (or the
// core, with --local); a SolveResponse per line on stdout, in order.
int SolveManyCommand(const Args& args, const std::vector<grasp::v1::SolveRequest>& requests) {
  std::map<std::string, int> counts;
  bool refused = false, unsafe = false, internal = false;
  const auto emit = [&](size_t item, const grasp::v1::SolveResponse& r) {
    std::cout << grasp::convert::ToJson(r, false) << "\n";
    for (const std::string& w : r.warnings()) {
      std::cerr << "graspctl: item " << item << ": warning: " << w << "\n";
    }
    ++counts[grasp::v1::SolveStatus_Name(r.status())];
    if (Succeeded(r)) return;
    if (r.status() == grasp::v1::CONE_VIOLATED) {
      unsafe = true;
    } else if (r.status() == grasp::v1::INTERNAL_ERROR) {
      internal = true;
    } else {
      refused = true;
    }
  };
  if (args.local) {
    for (size_t i = 0; i < requests.size(); ++i) emit(i, SolveLocally(requests[i], {}));
  } else {
    graspctl::Remote remote(args.remote);
    const size_t size = static_cast<size_t>(args.batch_size);
    for (size_t start = 0; start < requests.size(); start += size) {
      grasp::v1::SolveBatchRequest batch;
      for (size_t i = start; i < std::min(requests.size(), start + size); ++i) {
        *batch.add_requests() = requests[i];
      }
      grasp::v1::SolveBatchResponse response;
      const grpc::Status status = remote.SolveBatch(batch, &response);
      std::cout.flush();
      if (!status.ok()) return ReportRpcError(args, status);
      if (response.responses_size() != batch.requests_size()) {
        std::cerr << "graspctl: SolveBatch answered " << response.responses_size()
                  << " items for " << batch.requests_size() << " requests\n";
        return kExitTransport;
      }
      for (int j = 0; j < response.responses_size(); ++j) emit(start + j, response.responses(j));
    }
  }
  std::cout.flush();
  std::cerr << "graspctl: " << requests.size() << " items:";
  const char* separator = " ";
  for (const auto& [status, n] : counts) {
    std::cerr << separator << status << " " << n;
    separator = ", ";
  }
  std::cerr << "\n";
  if (internal) return kExitInternal;
  if (unsafe) return kExitUnsafe;
  return refused ? kExitRejected : kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 2 && (std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0 ||
                    std::strcmp(argv[1], "help") == 0)) {
    std::cout << Usage();
    return kExitOk;
  }
  Args args;
  std::string error;
  if (!Parse(argc, argv, &args, &error)) {
    const std::string command = KnownCommand(args.command) ? args.command : "";
    std::cerr << "graspctl: " << error << "\n\n" << Usage(command);
    return kExitUsage;
  }
  if (!KnownCommand(args.command)) {
    std::cerr << "graspctl: unknown command '" << args.command << "'\n\n" << Usage();
    return kExitUsage;
  }
  if (args.help) {
    std::cout << Usage(args.command);
    return kExitOk;
  }
  if (args.command == "health") {
    if (args.remote.server.empty()) {
      std::cerr << "graspctl: health needs --server ADDR\n";
      return kExitUsage;
    }
    return HealthCommand(args);
  }
  if (args.command == "watch") {
    if (args.remote.server.empty()) {
      std::cerr << "graspctl: watch needs --server ADDR\n";
      return kExitUsage;
    }
    return WatchCommand(args);
  }
  if (!args.requests.empty() && args.command != "solve") {
    std::cerr << "graspctl: --requests FILE.jsonl is for solve\n";
    return kExitUsage;
  }
  if (args.command == "bench") {
    if (args.remote.server.empty() || args.request.empty()) {
      std::cerr << "graspctl: bench needs --server ADDR and --request FILE.json\n";
      return kExitUsage;
    }
    grasp::v1::SolveRequest request;
    if (!ReadRequestFile(args, &request)) return kExitUsage;
    graspctl::BenchOptions b = args.bench;
    b.remote = args.remote;
    b.json = args.json;
    return graspctl::RunBench(b, request);
  }
  if (args.request.empty() == args.requests.empty()) {
    std::cerr << "graspctl: " << args.command
              << (args.command == "solve" ? " needs one of --request FILE.json and --requests FILE.jsonl\n"
                                          : " needs --request FILE.json\n");
    return kExitUsage;
  }
  if (args.local == !args.remote.server.empty()) {
    std::cerr << "graspctl: give exactly one of --local and --server ADDR\n";
    return kExitUsage;
  }
  if (!args.requests.empty()) {
    std::vector<grasp::v1::SolveRequest> requests;
    if (!ReadRequestLines(args, &requests)) return kExitUsage;
    return SolveManyCommand(args, requests);
  }
  grasp::v1::SolveRequest request;
  if (!ReadRequestFile(args, &request)) return kExitUsage;
  return args.command == "solve" ? SolveCommand(args, request) : StreamCommand(args, request);
}
