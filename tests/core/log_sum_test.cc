// LogSum and its Frexp against the library: Frexp gives std::frexp's
// results bit for bit, and LogSum the sum of the terms' logs, over terms
// from subnormal to near the largest double.
#include "log_sum.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

namespace grasp::internal {
namespace {

TEST(LogSum, FrexpIsTheLibrarysFrexp) {
  std::vector<double> values = {1.0,
                                -1.0,
                                0.5,
                                0.75,
                                3.0,
                                0.0,
                                -0.0,
                                std::numeric_limits<double>::min(),
                                std::numeric_limits<double>::denorm_min(),
                                std::numeric_limits<double>::min() / 3.0,
                                std::numeric_limits<double>::max(),
                                std::numeric_limits<double>::infinity(),
                                -std::numeric_limits<double>::infinity()};
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> mantissa(-1.0, 1.0);
  std::uniform_int_distribution<int> exponent(-1074, 1023);
  for (int i = 0; i < 100000; ++i) values.push_back(std::ldexp(mantissa(rng), exponent(rng)));
  for (double x : values) {
    int e_library = 0, e = 0;
    const double m_library = std::frexp(x, &e_library);
    const double m = Frexp(x, &e);
    EXPECT_EQ(std::signbit(m), std::signbit(m_library)) << x;
    EXPECT_EQ(m, m_library) << x;
    EXPECT_EQ(e, e_library) << x;
  }
  int e = 0;
  EXPECT_TRUE(std::isnan(Frexp(std::numeric_limits<double>::quiet_NaN(), &e)));
}

TEST(LogSum, IsTheSumOfTheLogs) {
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> log_term(-700.0, 700.0);
  for (int trial = 0; trial < 1000; ++trial) {
    LogSum logs;
    double expected = 0.0;
    for (int i = 0; i < 1 + trial % 40; ++i) {
      const double term = std::exp(log_term(rng));
      logs.Add(term);
      expected += std::log(term);
    }
    EXPECT_NEAR(logs.Value(), expected, 1e-12 * (1.0 + std::abs(expected)));
  }
  // A subnormal term and a huge one, whose product a double cannot hold.
  LogSum logs;
  logs.Add(std::numeric_limits<double>::denorm_min());
  logs.Add(std::numeric_limits<double>::max());
  logs.Add(std::numeric_limits<double>::max());
  EXPECT_NEAR(logs.Value(),
              std::log(std::numeric_limits<double>::denorm_min()) +
                  2.0 * std::log(std::numeric_limits<double>::max()),
              1e-12 * 2000.0);
}

}  // namespace
}  // namespace grasp::internal
