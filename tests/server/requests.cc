#include "requests.h"

#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <sstream>
#include <thread>

#include "convert/conversion.h"
#include "graspd_process.h"

namespace graspd::testing {

grasp::v1::SolveRequest LoadRequest(const std::string& name) {
  std::ifstream in(std::string(TEST_DATA_DIR) + "/" + name);
  std::stringstream s;
  s << in.rdbuf();
  grasp::v1::SolveRequest r;
  std::string error;
  EXPECT_TRUE(grasp::convert::ParseJson(s.str(), &r, &error)) << name << ": " << error;
  return r;
}

grasp::v1::SolveRequest LongFlow(int copies) {
  grasp::v1::SolveRequest request = LoadRequest("paper_gravity_margin20.json");
  request.mutable_options()->set_cold_start(true);
  request.mutable_options()->set_method(grasp::v1::GRADIENT_FLOW);
  request.mutable_options()->set_max_iterations(1000000);
  const int k = request.grasp().contacts_size();
  for (int c = 1; c < copies; ++c) {
    for (int i = 0; i < k; ++i) {
      *request.mutable_grasp()->add_contacts() = request.grasp().contacts(i);
    }
  }
  return request;
}

double MetricValue(const std::string& text, const std::string& series) {
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(series + " ", 0) == 0) return std::stod(line.substr(series.size() + 1));
  }
  return -1.0;
}

double MetricOnceItReads(int metrics_port, const std::string& series, double value) {
  double read = -1;
  for (int i = 0; i < 300 && read != value; ++i) {
    read = MetricValue(HttpGet(metrics_port, "/metrics"), series);
    if (read != value) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return read;
}

}  // namespace graspd::testing
