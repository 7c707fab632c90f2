// The trace hub on its own: the per-watcher queue bound and drop count,
// sampling, the prefix filter, the watcher bound, and nothing done when
// nobody watches.
#include "trace_hub.h"

#include <gtest/gtest.h>

#include "metrics.h"

namespace graspd {
namespace {

double Dropped(Metrics& metrics) {
  const std::string text = metrics.Scrape();
  const std::string series = "graspd_trace_events_dropped_total ";
  const size_t at = text.find("\n" + series);
  return at == std::string::npos ? -1 : std::stod(text.substr(at + 1 + series.size()));
}

TEST(TraceHub, CostsNothingWithoutWatchers) {
  Metrics metrics;
  TraceHub hub(&metrics, 4);
  EXPECT_FALSE(hub.Begin("Solve", "a"));
}

TEST(TraceHub, QueueIsBoundedAndDropsAreCounted) {
  Metrics metrics;
  TraceHub hub(&metrics, 4);
  std::string error;
  bool draining = false;
  TraceHub::Subscription w = hub.Subscribe("", 0, &error, &draining);
  ASSERT_TRUE(w);
  const TraceHub::Call call = hub.Begin("Solve", "a");
  ASSERT_TRUE(call);
  const size_t extra = 476;
  size_t filled = 0;
  for (size_t i = 0; i < TraceHub::kQueueEvents + extra; ++i) {
    call.Iteration([&](grasp::v1::Iteration* it) {
      it->set_index(static_cast<int>(i) + 1);
      ++filled;
    });
  }
  // A full queue costs no conversion.
  EXPECT_EQ(filled, TraceHub::kQueueEvents);
  EXPECT_EQ(w->dropped(), extra);
  EXPECT_EQ(Dropped(metrics), static_cast<double>(extra));
  std::vector<TraceHub::EventPtr> events;
  ASSERT_TRUE(w->Take(&events, std::chrono::milliseconds(0)));
  // The oldest were kept: a lagging watcher sees a gap, then new events.
  ASSERT_EQ(events.size(), TraceHub::kQueueEvents);
  EXPECT_EQ(events.front()->event().iteration().index(), 1);
  EXPECT_EQ(events.back()->event().iteration().index(), static_cast<int>(TraceHub::kQueueEvents));
  call.Result(grasp::v1::SolveResponse());
  ASSERT_TRUE(w->Take(&events, std::chrono::milliseconds(0)));
  ASSERT_EQ(events.size(), 1u);
  EXPECT_TRUE(events.front()->event().has_result());
  EXPECT_EQ(events.front()->call_id(), 1u);
  EXPECT_EQ(events.front()->grasp_id(), "a");
  EXPECT_EQ(events.front()->rpc(), "Solve");
}

TEST(TraceHub, PrefixAndSampling) {
  Metrics metrics;
  TraceHub hub(&metrics, 4);
  std::string error;
  bool draining = false;
  TraceHub::Subscription arm = hub.Subscribe("arm-", 0, &error, &draining);
  TraceHub::Subscription third = hub.Subscribe("", 1.0 / 3, &error, &draining);
  int arm_calls = 0, third_calls = 0;
  for (int i = 0; i < 30; ++i) {
    const TraceHub::Call c = hub.Begin("Solve", (i % 2 ? "arm-" : "leg-") + std::to_string(i));
    if (!c) continue;
    c.Result(grasp::v1::SolveResponse());
    std::vector<TraceHub::EventPtr> events;
    arm->Take(&events, std::chrono::milliseconds(0));
    arm_calls += static_cast<int>(events.size());
    for (const auto& e : events) EXPECT_EQ(e->grasp_id().rfind("arm-", 0), 0u);
    third->Take(&events, std::chrono::milliseconds(0));
    third_calls += static_cast<int>(events.size());
  }
  EXPECT_EQ(arm_calls, 15);
  EXPECT_EQ(third_calls, 10);
}

TEST(TraceHub, WatchersAreBoundedAndClosedOnDrain) {
  Metrics metrics;
  TraceHub hub(&metrics, 2);
  std::string error;
  bool draining = false;
  TraceHub::Subscription a = hub.Subscribe("", 0, &error, &draining);
  {
    TraceHub::Subscription b = hub.Subscribe("", 0, &error, &draining);
    ASSERT_TRUE(b);
    EXPECT_FALSE(hub.Subscribe("", 0, &error, &draining));
    EXPECT_FALSE(draining);
    EXPECT_NE(error.find("--max-watchers"), std::string::npos) << error;
  }
  TraceHub::Subscription c = hub.Subscribe("", 0, &error, &draining);
  ASSERT_TRUE(c);
  EXPECT_EQ(hub.watchers(), 2);
  hub.CloseAll();
  std::vector<TraceHub::EventPtr> events;
  EXPECT_FALSE(a->Take(&events, std::chrono::milliseconds(1000)));
  EXPECT_FALSE(hub.Subscribe("", 0, &error, &draining));
  EXPECT_TRUE(draining);
}

}  // namespace
}  // namespace graspd
