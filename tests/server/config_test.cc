// graspd's configuration: precedence flag > environment > default, errors
// that name the flag or the variable, and the help generated from the
// Config's own defaults.
#include "config.h"

#include <gtest/gtest.h>
#include <stdlib.h>
#include <unistd.h>

#include <initializer_list>
#include <map>
#include <string>
#include <vector>

namespace graspd {
namespace {

// Each test starts with no GRASPD_* variable set (and puts back those the
// environment had).
class ConfigTest : public ::testing::Test {
 protected:
  void SetUp() override {
    for (char** e = environ; *e != nullptr; ++e) {
      const std::string entry = *e;
      const size_t eq = entry.find('=');
      if (entry.rfind("GRASPD_", 0) == 0 && eq != std::string::npos) {
        saved_[entry.substr(0, eq)] = entry.substr(eq + 1);
      }
    }
    for (const auto& [name, value] : saved_) unsetenv(name.c_str());
  }
  void TearDown() override {
    for (const std::string& name : set_) unsetenv(name.c_str());
    for (const auto& [name, value] : saved_) setenv(name.c_str(), value.c_str(), 1);
  }

  void SetEnv(const std::string& name, const std::string& value) {
    setenv(name.c_str(), value.c_str(), 1);
    set_.push_back(name);
  }

  // Parses graspd's flags; *error gets the message on failure.
  bool Parse(std::initializer_list<std::string> flags, Config* config, std::string* error,
             bool* exit_now = nullptr) {
    std::vector<std::string> args = {"graspd"};
    args.insert(args.end(), flags.begin(), flags.end());
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    bool exit = false;
    const bool ok = ParseConfig(static_cast<int>(args.size()), argv.data(), config, &exit, error);
    if (exit_now != nullptr) *exit_now = exit;
    return ok;
  }

 private:
  std::map<std::string, std::string> saved_;
  std::vector<std::string> set_;
};

TEST_F(ConfigTest, WithoutFlagOrVariableTheDefaultHolds) {
  Config config;
  std::string error;
  ASSERT_TRUE(Parse({}, &config, &error)) << error;
  const Config defaults;
  EXPECT_EQ(config.listen, "127.0.0.1:50051");
  EXPECT_EQ(config.listen, defaults.listen);
  EXPECT_EQ(config.metrics_listen, defaults.metrics_listen);
  EXPECT_EQ(config.cache_ttl_seconds, defaults.cache_ttl_seconds);
  EXPECT_EQ(config.cache_max_bytes, defaults.cache_max_bytes);
  EXPECT_EQ(config.max_watchers, defaults.max_watchers);
  EXPECT_EQ(config.max_solve_seconds, 10.0);
  EXPECT_EQ(config.grpc_memory_bytes, 256L << 20);
  EXPECT_EQ(config.stream_idle_seconds, 60.0);
  config.workers = 3;
  EXPECT_EQ(config.ResolvedMaxBatches(), 6);  // 2 per worker
  EXPECT_EQ(config.log_level, "info");
  EXPECT_FALSE(config.log_json);
  EXPECT_FALSE(config.live_view);
}

TEST_F(ConfigTest, TheVariableWinsOverTheDefault) {
  SetEnv("GRASPD_CACHE_TTL", "30");
  SetEnv("GRASPD_LISTEN", "127.0.0.1:0");
  SetEnv("GRASPD_LIVE_VIEW", "true");
  SetEnv("GRASPD_CACHE_MAX_BYTES", "1099511627776");  // 1 TiB: a long
  SetEnv("GRASPD_MAX_BATCHES", "5");
  Config config;
  std::string error;
  ASSERT_TRUE(Parse({}, &config, &error)) << error;
  EXPECT_EQ(config.ResolvedMaxBatches(), 5);
  EXPECT_EQ(config.cache_ttl_seconds, 30);
  EXPECT_EQ(config.listen, "127.0.0.1:0");
  EXPECT_TRUE(config.live_view);
  EXPECT_EQ(config.cache_max_bytes, 1L << 40);
}

TEST_F(ConfigTest, TheFlagWinsOverTheVariable) {
  SetEnv("GRASPD_CACHE_TTL", "30");
  SetEnv("GRASPD_WORKERS", "3");
  SetEnv("GRASPD_LIVE_VIEW", "true");
  Config config;
  std::string error;
  ASSERT_TRUE(Parse({"--cache-ttl=5", "--workers", "2", "--live-view=false"}, &config, &error))
      << error;
  EXPECT_EQ(config.cache_ttl_seconds, 5);
  EXPECT_EQ(config.workers, 2);
  EXPECT_FALSE(config.live_view);
}

TEST_F(ConfigTest, ABadVariableIsRefusedNamingIt) {
  SetEnv("GRASPD_WORKERS", "lots");
  Config config;
  std::string error;
  EXPECT_FALSE(Parse({}, &config, &error));
  EXPECT_NE(error.find("GRASPD_WORKERS"), std::string::npos) << error;
  EXPECT_NE(error.find("lots"), std::string::npos) << error;
}

TEST_F(ConfigTest, ABadVariableOfAFlagIsRefusedNamingIt) {
  SetEnv("GRASPD_LOG_JSON", "maybe");
  Config config;
  std::string error;
  EXPECT_FALSE(Parse({}, &config, &error));
  EXPECT_NE(error.find("GRASPD_LOG_JSON"), std::string::npos) << error;
}

TEST_F(ConfigTest, AGoodFlagHidesABadVariable) {
  // The variable is not read when the flag is given.
  SetEnv("GRASPD_WORKERS", "lots");
  Config config;
  std::string error;
  ASSERT_TRUE(Parse({"--workers=1"}, &config, &error)) << error;
  EXPECT_EQ(config.workers, 1);
}

TEST_F(ConfigTest, BadFlagsAreRefusedNamingTheFlag) {
  const std::vector<std::pair<std::vector<std::string>, std::string>> cases = {
      {{"--bogus"}, "--bogus"},
      {{"--workers=300"}, "--workers"},
      {{"--cache-ttl=soon"}, "--cache-ttl"},
      {{"--stall-timeout=0"}, "--stall-timeout"},
      {{"--max-solve-seconds=-1"}, "--max-solve-seconds"},
      {{"--grpc-memory-bytes=1000"}, "--grpc-memory-bytes"},
      {{"--stream-idle-timeout=0"}, "--stream-idle-timeout"},
      {{"--max-batches=-1"}, "--max-batches"},
      {{"--log-level=loud"}, "--log-level"},
      {{"--listen="}, "--listen"},
      {{"--max-contacts"}, "--max-contacts"},  // no value
      {{"stray"}, "stray"},
  };
  for (const auto& [flags, named] : cases) {
    Config config;
    std::string error;
    std::vector<std::string> args = {"graspd"};
    args.insert(args.end(), flags.begin(), flags.end());
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    bool exit_now = false;
    EXPECT_FALSE(
        ParseConfig(static_cast<int>(args.size()), argv.data(), &config, &exit_now, &error))
        << flags[0];
    EXPECT_NE(error.find(named), std::string::npos) << flags[0] << ": " << error;
  }
}

TEST_F(ConfigTest, WholeNumbersAreDecimal) {
  Config config;
  std::string error;
  ASSERT_TRUE(Parse({"--workers=010"}, &config, &error)) << error;
  EXPECT_EQ(config.workers, 10);  // not octal 8
}

TEST_F(ConfigTest, TheLastOfARepeatedFlagWins) {
  Config config;
  std::string error;
  ASSERT_TRUE(Parse({"--workers=1", "--workers=2"}, &config, &error)) << error;
  EXPECT_EQ(config.workers, 2);
}

TEST_F(ConfigTest, TlsCertAndKeyGoTogether) {
  Config config;
  std::string error;
  EXPECT_FALSE(Parse({"--tls-cert=cert.pem"}, &config, &error));
  EXPECT_NE(error.find("--tls-key"), std::string::npos) << error;
}

TEST_F(ConfigTest, HelpExitsAndShowsTheConfigsDefaults) {
  Config config;
  std::string error;
  bool exit_now = false;
  testing::internal::CaptureStdout();
  ASSERT_TRUE(Parse({"--help"}, &config, &error, &exit_now)) << error;
  const std::string help = testing::internal::GetCapturedStdout();
  EXPECT_TRUE(exit_now);
  EXPECT_EQ(help, Usage());
  const Config defaults;
  for (const std::string& shown :
       {"(default " + defaults.listen + ")", "(default " + defaults.metrics_listen + ")",
        "(default " + std::to_string(defaults.cache_capacity) + ")",
        "(default " + std::to_string(defaults.cache_max_bytes) + ")",
        "(default " + defaults.log_level + ")", std::string("[GRASPD_LISTEN]"),
        std::string("[GRASPD_READY_FILE]"), std::string("--live-view")}) {
    EXPECT_NE(help.find(shown), std::string::npos) << shown << "\n" << help;
  }
}

}  // namespace
}  // namespace graspd
