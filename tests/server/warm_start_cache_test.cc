// The warm-start cache on its own: LRU order, TTL (through its clock hook),
// the geometry fingerprint, the byte bound and expiry purging.
#include "warm_start_cache.h"

#include <gtest/gtest.h>

#include "support/grasps.h"

namespace graspd {
namespace {

using Clock = WarmStartCache::Clock;

grasp::ForceMatrix Forces(double value, int contacts = 4) {
  grasp::ForceMatrix f(contacts, 4);
  f.setConstant(value);
  return f;
}

// A clock the test moves by hand.
struct FakeClock {
  Clock::time_point now = Clock::time_point() + std::chrono::hours(1);
  std::function<Clock::time_point()> Hook() {
    return [this] { return now; };
  }
};

constexpr size_t kLots = size_t{1} << 30;

TEST(WarmStartCacheTest, HitReturnsTheStoredForces) {
  WarmStartCache cache(10, kLots, 600);
  cache.Put("a", 7, Forces(1.5));
  grasp::ForceMatrix got;
  ASSERT_EQ(cache.Get("a", 7, &got), WarmStartCache::Lookup::kHit);
  EXPECT_EQ(got, Forces(1.5));
  EXPECT_EQ(cache.Get("b", 7, &got), WarmStartCache::Lookup::kMiss);
}

TEST(WarmStartCacheTest, LeastRecentlyUsedIsEvictedFirst) {
  WarmStartCache cache(2, kLots, 600);
  grasp::ForceMatrix got;
  cache.Put("a", 1, Forces(1));
  cache.Put("b", 1, Forces(2));
  ASSERT_EQ(cache.Get("a", 1, &got), WarmStartCache::Lookup::kHit);  // b is now the oldest use
  cache.Put("c", 1, Forces(3));
  EXPECT_EQ(cache.size(), 2u);
  EXPECT_EQ(cache.Get("b", 1, &got), WarmStartCache::Lookup::kMiss);
  EXPECT_EQ(cache.Get("a", 1, &got), WarmStartCache::Lookup::kHit);
  EXPECT_EQ(cache.Get("c", 1, &got), WarmStartCache::Lookup::kHit);
}

TEST(WarmStartCacheTest, ChangedFingerprintIsStaleAndDropped) {
  WarmStartCache cache(10, kLots, 600);
  grasp::ForceMatrix got;
  cache.Put("a", 1, Forces(1));
  EXPECT_EQ(cache.Get("a", 2, &got), WarmStartCache::Lookup::kStale);
  EXPECT_EQ(cache.size(), 0u);
  EXPECT_EQ(cache.bytes(), 0u);
}

TEST(WarmStartCacheTest, EntriesExpireAfterTheTtl) {
  FakeClock clock;
  WarmStartCache cache(10, kLots, 60);
  cache.SetClockForTesting(clock.Hook());
  grasp::ForceMatrix got;
  cache.Put("a", 1, Forces(1));
  clock.now += std::chrono::seconds(59);
  EXPECT_EQ(cache.Get("a", 1, &got), WarmStartCache::Lookup::kHit);
  clock.now += std::chrono::seconds(2);
  EXPECT_EQ(cache.Get("a", 1, &got), WarmStartCache::Lookup::kStale);
  EXPECT_EQ(cache.size(), 0u);
}

TEST(WarmStartCacheTest, AHitDoesNotExtendTheTtl) {
  // The TTL counts from the Put: a warm start is only as fresh as the
  // answer it came from, however often it is used.
  FakeClock clock;
  WarmStartCache cache(10, kLots, 60);
  cache.SetClockForTesting(clock.Hook());
  grasp::ForceMatrix got;
  cache.Put("a", 1, Forces(1));
  for (int i = 0; i < 5; ++i) {
    clock.now += std::chrono::seconds(10);
    ASSERT_EQ(cache.Get("a", 1, &got), WarmStartCache::Lookup::kHit) << i;
  }
  clock.now += std::chrono::seconds(11);  // 61 s after the Put
  EXPECT_EQ(cache.Get("a", 1, &got), WarmStartCache::Lookup::kStale);
}

TEST(WarmStartCacheTest, ReplacingAnEntryRestartsItsTtl) {
  FakeClock clock;
  WarmStartCache cache(10, kLots, 60);
  cache.SetClockForTesting(clock.Hook());
  grasp::ForceMatrix got;
  cache.Put("a", 1, Forces(1));
  clock.now += std::chrono::seconds(50);
  cache.Put("a", 1, Forces(2));
  clock.now += std::chrono::seconds(50);  // 100 s after the first Put
  ASSERT_EQ(cache.Get("a", 1, &got), WarmStartCache::Lookup::kHit);
  EXPECT_EQ(got, Forces(2));
  clock.now += std::chrono::seconds(11);
  EXPECT_EQ(cache.Get("a", 1, &got), WarmStartCache::Lookup::kStale);
}

TEST(WarmStartCacheTest, PurgingKeepsTheFreshAmongTheExpired) {
  // Expiry goes by the time stored, not by the order of use.
  FakeClock clock;
  WarmStartCache cache(10, kLots, 60);
  cache.SetClockForTesting(clock.Hook());
  grasp::ForceMatrix got;
  cache.Put("old", 1, Forces(1));
  clock.now += std::chrono::seconds(40);
  cache.Put("young", 1, Forces(2));
  ASSERT_EQ(cache.Get("old", 1, &got), WarmStartCache::Lookup::kHit);  // most recently used
  clock.now += std::chrono::seconds(30);                               // old 70 s, young 30 s
  cache.PurgeExpired();
  EXPECT_EQ(cache.size(), 1u);
  EXPECT_EQ(cache.Get("young", 1, &got), WarmStartCache::Lookup::kHit);
  EXPECT_EQ(cache.Get("old", 1, &got), WarmStartCache::Lookup::kMiss);
}

TEST(WarmStartCacheTest, ExpiredEntriesArePurgedWithoutBeingLookedUp) {
  FakeClock clock;
  WarmStartCache cache(100, kLots, 60);
  cache.SetClockForTesting(clock.Hook());
  size_t observed = 999;
  cache.SetObserver([&observed](size_t entries, size_t) { observed = entries; });
  for (int i = 0; i < 10; ++i) cache.Put("old-" + std::to_string(i), 1, Forces(i));
  clock.now += std::chrono::seconds(30);
  cache.Put("young", 1, Forces(0));
  EXPECT_EQ(observed, 11u);
  clock.now += std::chrono::seconds(31);  // the ten are 61 s old, young 31 s
  cache.PurgeExpired();
  EXPECT_EQ(cache.size(), 1u);
  EXPECT_EQ(observed, 1u);
  // A Put purges too.
  clock.now += std::chrono::seconds(30);
  cache.Put("newest", 1, Forces(0));
  EXPECT_EQ(cache.size(), 1u);
  EXPECT_EQ(observed, 1u);
}

TEST(WarmStartCacheTest, BytesAreBounded) {
  const size_t one = WarmStartCache::EntryBytes(std::string(200, 'x'), Forces(0));
  WarmStartCache cache(1000000, 10 * one, 600);
  for (int i = 0; i < 100; ++i) {
    std::string id = std::to_string(i);
    id.resize(200, 'x');
    cache.Put(id, 1, Forces(i));
    EXPECT_LE(cache.bytes(), 10 * one);
  }
  EXPECT_EQ(cache.size(), 10u);
  EXPECT_EQ(cache.bytes(), 10 * one);
  // The most recent ten are the ones kept.
  grasp::ForceMatrix got;
  std::string last = "99";
  last.resize(200, 'x');
  EXPECT_EQ(cache.Get(last, 1, &got), WarmStartCache::Lookup::kHit);
  std::string first = "0";
  first.resize(200, 'x');
  EXPECT_EQ(cache.Get(first, 1, &got), WarmStartCache::Lookup::kMiss);
}

TEST(WarmStartCacheTest, TheByteBoundEvictsTheLeastRecentlyUsed) {
  const size_t one = WarmStartCache::EntryBytes("a", Forces(0));
  WarmStartCache cache(1000, 2 * one, 600);
  grasp::ForceMatrix got;
  cache.Put("a", 1, Forces(1));
  cache.Put("b", 1, Forces(2));
  ASSERT_EQ(cache.Get("a", 1, &got), WarmStartCache::Lookup::kHit);  // b is now the oldest use
  cache.Put("c", 1, Forces(3));
  EXPECT_EQ(cache.size(), 2u);
  EXPECT_EQ(cache.bytes(), 2 * one);
  EXPECT_EQ(cache.Get("b", 1, &got), WarmStartCache::Lookup::kMiss);
  EXPECT_EQ(cache.Get("a", 1, &got), WarmStartCache::Lookup::kHit);
  EXPECT_EQ(cache.Get("c", 1, &got), WarmStartCache::Lookup::kHit);
}

TEST(WarmStartCacheTest, AnEmptyIdIsNotKept) {
  WarmStartCache cache(10, kLots, 600);
  cache.Put("", 1, Forces(1));
  EXPECT_EQ(cache.size(), 0u);
}

TEST(WarmStartCacheTest, AnEntryLargerThanTheBoundIsNotKept) {
  WarmStartCache cache(10, 1000, 600);
  cache.Put("small", 1, Forces(1));
  ASSERT_EQ(cache.size(), 1u);
  cache.Put("huge", 1, Forces(1, 1000));  // 32 kB of forces
  EXPECT_EQ(cache.size(), 1u);
  EXPECT_LE(cache.bytes(), 1000u);
}

TEST(WarmStartCacheTest, ReplacingAnEntryKeepsTheAccountsRight) {
  WarmStartCache cache(10, kLots, 600);
  cache.Put("a", 1, Forces(1, 4));
  cache.Put("a", 2, Forces(2, 40));
  EXPECT_EQ(cache.size(), 1u);
  EXPECT_EQ(cache.bytes(), WarmStartCache::EntryBytes("a", Forces(2, 40)));
  grasp::ForceMatrix got;
  ASSERT_EQ(cache.Get("a", 2, &got), WarmStartCache::Lookup::kHit);
  EXPECT_EQ(got.rows(), 40);
}

TEST(WarmStartCacheTest, ZeroCapacityKeepsNothing) {
  WarmStartCache cache(0, kLots, 600);
  cache.Put("a", 1, Forces(1));
  EXPECT_EQ(cache.size(), 0u);
}

TEST(FingerprintTest, SeesEveryInputThatShapesTheForces) {
  const grasp::Grasp base = grasp::testing::PaperGrasp();
  const uint64_t f = Fingerprint(base);
  EXPECT_EQ(Fingerprint(grasp::testing::PaperGrasp()), f);
  std::vector<std::function<void(grasp::Grasp*)>> changes = {
      [](grasp::Grasp* g) { g->contacts[1].position.y() += 1e-9; },
      [](grasp::Grasp* g) { g->contacts[0].normal.x() += 1e-9; },
      [](grasp::Grasp* g) { g->contacts[2].friction += 0.01; },
      [](grasp::Grasp* g) { g->contacts[3].torsional_friction += 0.01; },
      [](grasp::Grasp* g) { g->contacts[0].max_normal_force = 3.0; },
      [](grasp::Grasp* g) { g->contacts.pop_back(); },
  };
  for (size_t i = 0; i < changes.size(); ++i) {
    grasp::Grasp g = base;
    changes[i](&g);
    EXPECT_NE(Fingerprint(g), f) << "change " << i;
  }
  // -0 and +0 are the same position.
  grasp::Grasp a = base, b = base;
  a.contacts[0].position.z() = 0.0;
  b.contacts[0].position.z() = -0.0;
  EXPECT_EQ(Fingerprint(a), Fingerprint(b));
}

TEST(WarmStartCacheTest, StoringAnIdAgainUpdatesItsEntryAsTheMostRecent) {
  FakeClock clock;
  WarmStartCache cache(2, kLots, 60);
  cache.SetClockForTesting(clock.Hook());
  grasp::ForceMatrix got;
  cache.Put("a", 1, Forces(1));
  cache.Put("b", 1, Forces(2));
  const size_t bytes = cache.bytes();
  clock.now += std::chrono::seconds(50);
  cache.Put("a", 3, Forces(4));  // same size: updated in place
  EXPECT_EQ(cache.size(), 2u);
  EXPECT_EQ(cache.bytes(), bytes);
  ASSERT_EQ(cache.Get("a", 3, &got), WarmStartCache::Lookup::kHit);
  EXPECT_EQ(got, Forces(4));
  // "a" is now both the most recently used and the most recently stored.
  cache.Put("c", 1, Forces(3));
  EXPECT_EQ(cache.Get("b", 1, &got), WarmStartCache::Lookup::kMiss);
  clock.now += std::chrono::seconds(20);  // 70 s after b and the first a, 20 s after a's update
  EXPECT_EQ(cache.Get("a", 3, &got), WarmStartCache::Lookup::kHit);
}

}  // namespace
}  // namespace graspd
