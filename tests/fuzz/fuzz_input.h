// Both fuzz targets read their input the same way: the bytes as a
// grasp.v1.SolveRequest, binary protobuf first, else proto3 JSON.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

#include <google/protobuf/stubs/logging.h>

#include "convert/conversion.h"

inline bool ParseFuzzInput(const uint8_t* data, size_t size, grasp::v1::SolveRequest* request) {
  // Invalid UTF-8 in a string field is refused by the parse; not worth a
  // libprotobuf log line per input.
  static const bool silenced = (google::protobuf::SetLogHandler(nullptr), true);
  (void)silenced;
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  std::string error;
  return request->ParseFromString(bytes) || grasp::convert::ParseJson(bytes, request, &error);
}
