// The name of a gRPC status code (OK, INVALID_ARGUMENT, ...), for metrics
// labels, logs and error lines.
#pragma once

#include <grpcpp/support/status.h>

namespace grasp::convert {

const char* GrpcCodeName(grpc::StatusCode code);

}  // namespace grasp::convert
