// The name of a gRPC status code (OK, INVALID_ARGUMENT, ...), for metrics
// labels, logs and error lines.
#pragma once

#include <grpcpp/support/status.h>

namespace grasp::convert {

const char* GrpcCodeName(grpc::StatusCode code);

// The trailer in which graspd returns a refused Solve's answer: a serialized
// SolveResponse (status, message, quality, min_margin, warnings) without
// frames, timings or initial values. Its error status alone would leave the
// quality of a refused candidate in the message text.
inline constexpr char kRefusedAnswerTrailer[] = "grasp-response-bin";

// gRPC's retry pushback (the client retry design, A6): a refusal that would
// fail the same way again (a batch over --max-batch-items, a solve over its
// budget) carries "-1", so that clients retrying RESOURCE_EXHAUSTED (which
// also means "at capacity", worth a retry) do not repeat it.
inline constexpr char kRetryPushbackTrailer[] = "grpc-retry-pushback-ms";
inline constexpr char kDoNotRetry[] = "-1";

}  // namespace grasp::convert
