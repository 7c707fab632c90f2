// Admission pools, solver slots and the solver pool on their own.
#include "admission.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <thread>

#include "solver_pool.h"
#include "solver_slots.h"

namespace graspd {
namespace {

TEST(AdmissionTest, EachPoolHasItsOwnBound) {
  Admission admission(2, 1, 1);
  Admission::Ticket u1 = admission.Admit(Admission::Pool::kUnary);
  Admission::Ticket u2 = admission.Admit(Admission::Pool::kUnary);
  Admission::Ticket s1 = admission.Admit(Admission::Pool::kStream);
  EXPECT_TRUE(u1 && u2 && s1);
  EXPECT_FALSE(admission.Admit(Admission::Pool::kUnary));
  EXPECT_FALSE(admission.Admit(Admission::Pool::kStream));
  EXPECT_EQ(admission.admitted(), 3);
  {
    Admission::Ticket moved = std::move(u1);
    EXPECT_FALSE(u1);
    EXPECT_EQ(admission.admitted(), 3);
  }
  EXPECT_EQ(admission.admitted(), 2);
  EXPECT_TRUE(admission.Admit(Admission::Pool::kUnary));
}

// Batches are long calls: a full batch pool leaves the unary places alone,
// and full unary and stream pools leave batches theirs.
TEST(AdmissionTest, BatchesHaveAPoolOfTheirOwn) {
  Admission admission(1, 1, 2);
  EXPECT_EQ(admission.limit(Admission::Pool::kBatch), 2);
  Admission::Ticket u = admission.Admit(Admission::Pool::kUnary);
  Admission::Ticket s = admission.Admit(Admission::Pool::kStream);
  ASSERT_TRUE(u && s);
  {
    Admission::Ticket b1 = admission.Admit(Admission::Pool::kBatch);
    Admission::Ticket b2 = admission.Admit(Admission::Pool::kBatch);
    EXPECT_TRUE(b1 && b2);
    EXPECT_FALSE(admission.Admit(Admission::Pool::kBatch));
    EXPECT_EQ(admission.admitted(), 4);
  }
  EXPECT_EQ(admission.admitted(), 2);
  EXPECT_TRUE(admission.Admit(Admission::Pool::kBatch));
  EXPECT_FALSE(admission.Admit(Admission::Pool::kUnary));  // still held by u
}

TEST(AdmissionTest, RefusedCallsAreNotCountedAndDrainingRefusesAll) {
  Admission admission(1, 1, 1);
  for (int i = 0; i < 10; ++i) {
    Admission::Ticket t = admission.Admit(Admission::Pool::kUnary);
    EXPECT_TRUE(t);
  }
  Admission::Ticket held = admission.Admit(Admission::Pool::kStream);
  admission.StartDraining();
  EXPECT_TRUE(admission.draining());
  EXPECT_FALSE(admission.Admit(Admission::Pool::kUnary));
  EXPECT_FALSE(admission.Admit(Admission::Pool::kStream));
  EXPECT_EQ(admission.admitted(), 1);  // the stream admitted before
}

TEST(AdmissionTest, ConcurrentCallersNeverOvershoot) {
  Admission admission(3, 3, 3);
  std::atomic<int> inside{0}, most{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < 8; ++t) {
    threads.emplace_back([&] {
      for (int i = 0; i < 2000; ++i) {
        const Admission::Ticket ticket = admission.Admit(Admission::Pool::kUnary);
        if (!ticket) continue;
        const int now = ++inside;
        int seen = most.load();
        while (now > seen && !most.compare_exchange_weak(seen, now)) {
        }
        --inside;
      }
    });
  }
  for (std::thread& t : threads) t.join();
  EXPECT_LE(most.load(), 3);
  EXPECT_EQ(admission.admitted(), 0);
}

TEST(SolverSlotsTest, AHoldReleasedLetsAnotherIn) {
  SolverSlots slots(1);
  SolverSlots::Hold a(&slots), b(&slots);
  ASSERT_TRUE(a.Acquire(nullptr));
  EXPECT_TRUE(a.Acquire(nullptr));               // held already
  EXPECT_FALSE(b.Acquire([] { return true; }));  // would wait: told to stop
  a.Release();
  EXPECT_TRUE(b.Acquire([] { return true; }));
}

TEST(SolverSlotsTest, AWaiterGetsTheSlotWhenFreed) {
  SolverSlots slots(1);
  auto a = std::make_unique<SolverSlots::Hold>(&slots);
  ASSERT_TRUE(a->Acquire(nullptr));
  std::atomic<bool> got{false};
  std::thread waiter([&] {
    SolverSlots::Hold b(&slots);
    got = b.Acquire([] { return false; });
  });
  a.reset();  // the destructor releases
  waiter.join();
  EXPECT_TRUE(got.load());
}

TEST(SolverSlotsTest, TryAcquireNeverWaits) {
  SolverSlots slots(1);
  SolverSlots::Hold a(&slots), b(&slots);
  ASSERT_TRUE(a.TryAcquire());
  EXPECT_TRUE(a.TryAcquire());  // held already
  EXPECT_FALSE(b.TryAcquire());
  a.Release();
  EXPECT_TRUE(b.TryAcquire());
}

// A gate the pool's tasks wait on, so that the test decides when they run.
struct Gate {
  void Open() {
    {
      std::lock_guard<std::mutex> lock(mutex);
      open = true;
    }
    opened.notify_all();
  }
  void Wait() {
    std::unique_lock<std::mutex> lock(mutex);
    opened.wait(lock, [this] { return open; });
  }
  std::mutex mutex;
  std::condition_variable opened;
  bool open = false;
};

TEST(SolverPoolTest, QueueIsBoundedAndEveryQueuedTaskRuns) {
  Gate gate;
  std::atomic<int> started{0}, ran{0};
  {
    SolverPool pool(1, 2);
    EXPECT_EQ(pool.capacity(), 2);
    // The one thread takes the first task and blocks in it.
    ASSERT_TRUE(pool.Submit([&] {
      ++started;
      gate.Wait();
      ++ran;
    }));
    while (started.load() == 0) std::this_thread::yield();
    ASSERT_TRUE(pool.Submit([&] { ++ran; }));
    ASSERT_TRUE(pool.Submit([&] { ++ran; }));
    EXPECT_FALSE(pool.Submit([&] { ++ran; }));  // two wait already: refused, never run
    gate.Open();
  }  // the destructor runs what was queued
  EXPECT_EQ(ran.load(), 3);
}

TEST(SolverPoolTest, TasksRunOnThePoolsThreadsAtOnce) {
  Gate gate;
  std::atomic<int> running{0};
  SolverPool pool(3, 3);
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE(pool.Submit([&] {
      ++running;
      gate.Wait();
    }));
  }
  // Three threads: all three run together (with fewer, the rest would
  // wait behind the gate).
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (running.load() < 3 && std::chrono::steady_clock::now() < give_up) {
    std::this_thread::yield();
  }
  EXPECT_EQ(running.load(), 3);
  gate.Open();
}

}  // namespace
}  // namespace graspd
