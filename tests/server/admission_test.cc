// Admission pools and solver slots on their own.
#include "admission.h"

#include <gtest/gtest.h>

#include <atomic>
#include <thread>

#include "solver_slots.h"

namespace graspd {
namespace {

TEST(AdmissionTest, EachPoolHasItsOwnBound) {
  Admission admission(2, 1);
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

TEST(AdmissionTest, RefusedCallsAreNotCountedAndDrainingRefusesAll) {
  Admission admission(1, 1);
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
  Admission admission(3, 3);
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

}  // namespace
}  // namespace graspd
