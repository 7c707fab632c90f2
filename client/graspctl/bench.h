// graspctl bench: load against graspd, closed loop (--concurrency) or open
// loop (--rate), over one grasp id or many, on Solve, StreamIterations or the
// health Check (the cheapest RPC, as a baseline).
#pragma once

#include <string>

#include "grasp/v1/grasp.pb.h"
#include "remote.h"

namespace graspctl {

struct BenchOptions {
  RemoteOptions remote;
  std::string rpc = "solve";  // solve, stream or check
  int concurrency = 4;        // client threads, one connection each
  double duration_seconds = 10.0;
  double warmup_seconds = 0.0;  // run first, not counted (connections, threads)
  double rate = 0.0;            // requests/s in all; 0: closed loop
  int ids = 1;                  // distinct grasp ids cycled through; 0: as in the file
  bool json = false;
  bool progress = true;
};

// Runs the load and prints the summary; returns the exit status.
int RunBench(const BenchOptions& options, const grasp::v1::SolveRequest& request);

}  // namespace graspctl
