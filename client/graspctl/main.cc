// graspctl: solve grasp force requests offline (--local) or against graspd.
#include <cstring>
#include <iostream>
#include <string>
#include <vector>

#include "convert/conversion.h"
#include "grasp/core/solver.h"
#include "output.h"
#include "request_file.h"

namespace {

constexpr int kExitOk = 0;
constexpr int kExitUsage = 2;
constexpr int kExitFailed = 3;

const char kUsage[] =
    "usage: graspctl solve --local --request FILE.json [--json]\n"
    "\n"
    "  solve     solve one SolveRequest (proto3 JSON, '-' for stdin)\n"
    "    --local    solve in this process with the core optimizer\n"
    "    --request  the request file\n"
    "    --json     print the SolveResponse in the proto3 JSON mapping\n"
    "\n"
    "Exit status: 0 solved (OPTIMAL or ITERATION_LIMIT), 2 usage or unreadable\n"
    "request, 3 the request was invalid, infeasible or its margin unreachable.\n";

struct Args {
  std::string command;
  std::string request;
  bool local = false;
  bool json = false;
};

bool Parse(int argc, char** argv, Args* a, std::string* error) {
  if (argc < 2) {
    *error = "missing command";
    return false;
  }
  a->command = argv[1];
  for (int i = 2; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--local") {
      a->local = true;
    } else if (arg == "--json") {
      a->json = true;
    } else if (arg == "--request" && i + 1 < argc) {
      a->request = argv[++i];
    } else if (arg.rfind("--request=", 0) == 0) {
      a->request = arg.substr(10);
    } else {
      *error = "unknown argument '" + arg + "'";
      return false;
    }
  }
  return true;
}

int SolveLocal(const Args& args) {
  grasp::v1::SolveRequest request;
  std::string error;
  if (!graspctl::ReadRequest(args.request, &request, &error)) {
    std::cerr << "graspctl: " << error << "\n";
    return kExitUsage;
  }
  grasp::v1::SolveResponse response;
  grasp::convert::CoreRequest core;
  if (!grasp::convert::FromProto(request, &core, &error)) {
    response.set_status(grasp::v1::INVALID_INPUT);
    response.set_message(error);
  } else {
    const grasp::SolveSummary s =
        grasp::Solve(core.grasp, core.wrench, core.options);
    grasp::convert::ToProto(s, &response);
  }
  response.set_grasp_id(request.grasp().id());
  const bool ok = response.status() == grasp::v1::OPTIMAL ||
                  response.status() == grasp::v1::ITERATION_LIMIT;
  if (args.json) {
    std::cout << grasp::convert::ToJson(response, true) << "\n";
  } else if (ok) {
    graspctl::PrintTable(response, std::cout);
  }
  if (!ok) {
    std::cerr << "graspctl: " << grasp::v1::SolveStatus_Name(response.status())
              << ": " << response.message() << "\n";
    return kExitFailed;
  }
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc >= 2 && (std::strcmp(argv[1], "--help") == 0 ||
                    std::strcmp(argv[1], "-h") == 0 ||
                    std::strcmp(argv[1], "help") == 0)) {
    std::cout << kUsage;
    return kExitOk;
  }
  Args args;
  std::string error;
  if (!Parse(argc, argv, &args, &error)) {
    std::cerr << "graspctl: " << error << "\n" << kUsage;
    return kExitUsage;
  }
  if (args.command != "solve") {
    std::cerr << "graspctl: unknown command '" << args.command << "'\n" << kUsage;
    return kExitUsage;
  }
  if (args.request.empty()) {
    std::cerr << "graspctl: solve needs --request FILE.json\n";
    return kExitUsage;
  }
  if (!args.local) {
    std::cerr << "graspctl: only --local is available in this build\n";
    return kExitUsage;
  }
  return SolveLocal(args);
}
