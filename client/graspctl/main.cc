// graspctl: solve grasp force requests offline (--local) or against graspd.
#include <pthread.h>
#include <signal.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "bench.h"
#include "convert/conversion.h"
#include "convert/solve_step.h"
#include "convert/status_table.h"
#include "grasp/cli/flags.h"
#include "grasp/core/solver.h"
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

struct Args {
  std::string command;
  std::string request;
  std::string requests;   // solve --requests FILE.jsonl
  int batch_size = 1000;  // graspd's --max-batch-items default
  bool cold_start = false;
  std::string service;
  std::string prefix;          // watch --prefix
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

const char kExitStatus[] =
    "exit status: 0 success, 1 not serving, 2 usage or unreadable request,\n"
    "3 request rejected (invalid, infeasible, margin unreachable), 4 transport\n"
    "error (unreachable, deadline, authentication, capacity), 5 unsafe answer\n"
    "(CONE_VIOLATED: forces shown, not safe to apply), 6 internal error.";

// The command line: a CLI11 subcommand per command, each with its own flags
// bound to Args, whose initial values are the defaults the help shows.
class CommandLine {
 public:
  explicit CommandLine(Args* a) {
    app_.formatter(formatter_);
    app_.description("graspctl solves grasp force requests offline (--local) or against graspd.");
    app_.footer(std::string("`graspctl COMMAND --help`: a command's flags.\n\n") + kExitStatus);
    app_.option_defaults()
        ->always_capture_default()
        ->multi_option_policy(CLI::MultiOptionPolicy::TakeLast)
        ->group("flags");
    app_.set_help_flag("-h,--help", "this text");

    CLI::App* solve = Command("solve",
                              "solve with --local or against --server ADDR: "
                              "one SolveRequest (--request) and print a table, "
                              "or the SolveResponse as JSON with --json; or one "
                              "SolveRequest per line (--requests), sent in SolveBatch "
                              "calls of at most --batch-size items: one SolveResponse "
                              "per line, in order, and a count of statuses on stderr. "
                              "Exit then: 0 when every item is safe (OPTIMAL, "
                              "ITERATION_LIMIT), else 6 if any INTERNAL_ERROR, else 5 "
                              "if any CONE_VIOLATED, else 3 (some request refused)");
    Request(solve, a);
    solve
        ->add_option("--requests", a->requests,
                     "one SolveRequest (proto3 JSON) per line; '-' reads stdin")
        ->option_text("FILE.jsonl");
    solve
        ->add_option("--batch-size", a->batch_size,
                     "items per SolveBatch call (graspd's --max-batch-items)")
        ->option_text("N")
        ->transform(grasp::cli::Number(1, std::numeric_limits<int>::max()));
    Local(solve, a);
    solve->add_flag("--json", a->json, "print the SolveResponse as JSON");
    ColdStart(solve, a);
    Remote(solve, a);
    solve
        ->add_option("--retries", a->remote.retries,
                     "times a call graspd refused at capacity (RESOURCE_EXHAUSTED) is sent "
                     "again, after gRPC's backoff with jitter (0 to 4; default 4)")
        ->option_text("N")
        ->group("remote flags")
        ->transform(grasp::cli::Number(0, 4));

    CLI::App* stream = Command("stream",
                               "a SolveRequest (--request) with --local or against "
                               "--server ADDR: a line per iteration (phase, index, normal forces, "
                               "margins, cost), then the answer. graspd warm-starts a "
                               "grasp id it has solved before (no initial iterations "
                               "then): --cold-start shows the whole run");
    Request(stream, a);
    Local(stream, a);
    stream->add_flag("--jsonl", a->jsonl, "print every SolveEvent as one JSON line");
    stream
        ->add_option("--html", a->html,
                     "write a self-contained page with the paper's Fig. 2 plots and the "
                     "final forces")
        ->option_text("FILE.html");
    stream->add_option("--svg", a->svg, "write the same plots drawn by gnuplot")
        ->option_text("FILE.svg");
    ColdStart(stream, a);
    Remote(stream, a);

    CLI::App* watch = Command("watch",
                              "other callers' traffic as graspd serves it "
                              "(WatchTraces): a line per iteration (grasp id, call, "
                              "phase, index, normal forces, margins, cost) and per "
                              "result. Runs until interrupted (exit 0) or graspd ends "
                              "the watch (draining: exit 4)");
    watch->add_option("--prefix", a->prefix, "only grasp ids starting with P")->option_text("P");
    watch->add_option("--sample", a->sample_fraction, "a fraction F of the calls (0: every call)")
        ->option_text("F")
        ->transform(grasp::cli::Number(0.0, 1.0, "a fraction in [0, 1]"));
    watch->add_flag("--jsonl", a->jsonl, "print every TraceEvent as one JSON line");
    Remote(watch, a, /*deadline=*/false);

    CLI::App* health = Command("health", "grpc.health.v1 Check; exit 0 when SERVING");
    health->add_option("--service", a->service, "the service asked about (default: the server)")
        ->option_text("NAME");
    Remote(health, a);

    CLI::App* bench = Command(
        "bench",
        "load on --server ADDR with --request: a closed loop over N connections, or an open "
        "loop at a fixed rate; a progress line per second, "
        "then req/s, latency p50/p90/p99/p99.9, errors by code");
    Request(bench, a);
    graspctl::BenchOptions& b = a->bench;
    bench->add_option("--rpc", b.rpc, "what each request calls")
        ->option_text("solve|stream|check")
        ->check(grasp::cli::OneOf({"solve", "stream", "check"}));
    const auto whole = grasp::cli::Number(0, std::numeric_limits<int>::max());
    const auto seconds = grasp::cli::Number(0.0, std::numeric_limits<double>::max());
    bench->add_option("--concurrency", b.concurrency, "client threads, one connection each")
        ->option_text("N")
        ->transform(whole);
    bench->add_option("--duration", b.duration_seconds, "seconds of counted load")
        ->option_text("SECONDS")
        ->transform(seconds);
    bench
        ->add_option("--warmup", b.warmup_seconds,
                     "seconds of the same load first, on the same connections, not counted")
        ->option_text("SECONDS")
        ->transform(seconds);
    bench
        ->add_option("--rate", b.rate,
                     "requests/s in all, latency counted from each request's scheduled "
                     "time (0: closed loop)")
        ->option_text("REQ_PER_S")
        ->transform(seconds);
    bench->add_option("--ids", b.ids, "distinct grasp ids cycled through (0: the file's own)")
        ->option_text("N")
        ->transform(whole);
    bench->add_flag("--json", a->json, "print the summary as JSON");
    ColdStart(bench, a);
    Remote(bench, a);
  }

  bool Known(const std::string& name) const {
    for (const CLI::App* c : app_.get_subcommands({})) {
      if (c->get_name() == name) return true;
    }
    return false;
  }
  std::string Help(const std::string& command = "") const {
    if (command.empty()) return app_.help();
    return app_.get_subcommand(command)->help("graspctl");
  }
  CLI::App& app() { return app_; }

 private:
  CLI::App* Command(const char* name, const char* description) {
    CLI::App* c = app_.add_subcommand(name, description);
    c->group("commands");
    c->footer(kExitStatus);
    c->option_defaults()->group("flags");
    c->set_help_flag("-h,--help", "this command's usage");
    return c;
  }
  static void Request(CLI::App* c, Args* a) {
    c->add_option("--request", a->request, "one SolveRequest (proto3 JSON); '-' reads stdin")
        ->option_text("FILE.json");
  }
  static void Local(CLI::App* c, Args* a) {
    c->add_flag("--local", a->local, "solve with the core in this process (no --server)");
  }
  static void ColdStart(CLI::App* c, Args* a) {
    c->add_flag("--cold-start", a->cold_start,
                "set options.coldStart: no warm start from graspd's cache");
  }
  // `deadline`: the command's calls have one (watch's call has none: it
  // runs until a signal, so --timeout would do nothing there).
  static void Remote(CLI::App* c, Args* a, bool deadline = true) {
    graspctl::RemoteOptions& r = a->remote;
    const char* group = "remote flags";
    c->add_option("--server", r.server, "graspd address, e.g. 127.0.0.1:50051")
        ->option_text("ADDR")
        ->group(group);
    if (deadline) {
      c->add_option("--timeout", r.timeout_seconds, "deadline of the call")
          ->option_text("SECONDS")
          ->group(group)
          ->transform(grasp::cli::Number(std::numeric_limits<double>::min(),
                                         std::numeric_limits<double>::max(),
                                         "a positive number of seconds"));
    }
    c->add_flag("--tls", r.tls, "use TLS with the system's root certificates")->group(group);
    c->add_option("--tls-ca", r.tls_ca, "use TLS with these PEM root certificates")
        ->option_text("FILE")
        ->group(group);
    c->add_option("--token-file", a->token_file,
                  "send 'authorization: Bearer <token>' (or the token in GRASPCTL_TOKEN)")
        ->option_text("FILE")
        ->group(group);
  }

  std::shared_ptr<grasp::cli::Formatter> formatter_ = std::make_shared<grasp::cli::Formatter>();
  CLI::App app_{"", "graspctl"};
};

// The command line into *a. False: *error says why (a usage error).
bool Parse(int argc, char** argv, CommandLine* line, Args* a, std::string* error) {
  a->command = argv[1];
  try {
    line->app().parse(argc, argv);
  } catch (const CLI::CallForHelp&) {
    throw;
  } catch (const CLI::ParseError& e) {
    *error = grasp::cli::ParseErrorMessage(e, line->app(), "graspctl " + a->command);
    return false;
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
    grasp::convert::Answer(
        request, grasp::Solve(core.grasp, core.wrench, core.options, nullptr, hooks), &response);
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
  std::optional<grasp::v1::SolveResponse> refused;
  const grpc::Status status = remote.Solve(request, &response, &refused);
  // A refused solve is reported as --local reports it (its answer, and the
  // exit status of its own status), from graspd's trailer.
  if (refused) return Report(*refused, args.json);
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
        std::cerr << "graspctl: SolveBatch answered " << response.responses_size() << " items for "
                  << batch.requests_size() << " requests\n";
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
  Args args;
  CommandLine line(&args);
  if (argc >= 2 && (std::strcmp(argv[1], "--help") == 0 || std::strcmp(argv[1], "-h") == 0 ||
                    std::strcmp(argv[1], "help") == 0)) {
    std::cout << line.Help();
    return kExitOk;
  }
  if (argc < 2) {
    std::cerr << "graspctl: missing command\n\n" << line.Help();
    return kExitUsage;
  }
  if (!line.Known(argv[1])) {
    std::cerr << "graspctl: unknown command '" << argv[1] << "'\n\n" << line.Help();
    return kExitUsage;
  }
  std::string error;
  try {
    if (!Parse(argc, argv, &line, &args, &error)) {
      std::cerr << "graspctl: " << error << "\n\n" << line.Help(args.command);
      return kExitUsage;
    }
  } catch (const CLI::CallForHelp&) {
    std::cout << line.Help(args.command);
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
              << (args.command == "solve"
                      ? " needs one of --request FILE.json and --requests FILE.jsonl\n"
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
