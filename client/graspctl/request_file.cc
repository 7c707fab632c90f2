#include "request_file.h"

#include <fstream>
#include <iostream>
#include <sstream>

#include "convert/conversion.h"

namespace graspctl {

bool ReadRequest(const std::string& path, grasp::v1::SolveRequest* request, std::string* error) {
  std::stringstream text;
  if (path == "-") {
    text << std::cin.rdbuf();
  } else {
    std::ifstream in(path);
    if (!in) {
      *error = "cannot read request file '" + path + "'";
      return false;
    }
    text << in.rdbuf();
  }
  std::string parse_error;
  if (!grasp::convert::ParseJson(text.str(), request, &parse_error)) {
    *error = "request file '" + path + "' is not a SolveRequest: " + parse_error;
    return false;
  }
  return true;
}

}  // namespace graspctl
