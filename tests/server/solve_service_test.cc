// The SolveService without a transport: outcomes for answers, refusals
// (auth, draining, capacity, cancellation) and item limits; warm starts
// through the cache; the metrics it keeps.
#include "solve_service.h"

#include <gtest/gtest.h>

#include <string>

#include "requests.h"

namespace graspd {
namespace {

grasp::v1::SolveRequest PaperRequest(const std::string& id) {
  grasp::v1::SolveRequest r = testing::LoadRequest("paper_gravity_margin20.json");
  r.mutable_grasp()->set_id(id);
  return r;
}

class SolveServiceTest : public ::testing::Test {
 protected:
  SolveServiceTest() : cache_(100, 1 << 20, 600) {
    config_.workers = 1;
    config_.max_inflight = 1;
  }
  Config config_;
  Metrics metrics_;
  WarmStartCache cache_;
};

TEST_F(SolveServiceTest, AnswersAndWarmStartsThroughTheCache) {
  SolveService service(config_, &metrics_, &cache_, "");
  const CallInfo call;
  const Outcome first = service.Serve(call, PaperRequest("g"), nullptr);
  ASSERT_EQ(first.refusal, Refusal::kNone) << first.message;
  EXPECT_EQ(first.response.status(), grasp::v1::OPTIMAL);
  EXPECT_FALSE(first.response.warm_started());
  EXPECT_EQ(first.method, "newton");
  EXPECT_EQ(first.label, "optimal");
  EXPECT_EQ(SolveService::EndOf(first).code, grpc::OK);
  const Outcome second = service.Serve(call, PaperRequest("g"), nullptr);
  EXPECT_TRUE(second.response.warm_started());
  EXPECT_EQ(cache_.size(), 1u);
  // A read-only call neither reads nor writes the cache.
  CallInfo read_only;
  read_only.read_only = true;
  EXPECT_FALSE(service.Serve(read_only, PaperRequest("g"), nullptr).response.warm_started());
  EXPECT_FALSE(service.Serve(read_only, PaperRequest("h"), nullptr).response.warm_started());
  EXPECT_EQ(cache_.size(), 1u);
}

TEST_F(SolveServiceTest, StatusesAreDataAndMapThroughTheTable) {
  SolveService service(config_, &metrics_, &cache_, "");
  grasp::v1::SolveRequest invalid = PaperRequest("i");
  invalid.mutable_grasp()->mutable_contacts(1)->set_friction(-1);
  const Outcome bad = service.Serve(CallInfo{}, invalid, nullptr);
  EXPECT_EQ(bad.refusal, Refusal::kNone);
  EXPECT_EQ(bad.response.status(), grasp::v1::INVALID_INPUT);
  EXPECT_EQ(bad.response.grasp_id(), "i");
  EXPECT_EQ(SolveService::EndOf(bad).code, grpc::INVALID_ARGUMENT);
  EXPECT_EQ(SolveService::EndOf(bad).message, bad.response.message());

  grasp::v1::SolveRequest unreachable = PaperRequest("u");
  unreachable.mutable_options()->set_initial_margin(0.99);
  const Outcome u = service.Serve(CallInfo{}, unreachable, nullptr);
  EXPECT_EQ(u.response.status(), grasp::v1::MARGIN_UNREACHABLE);
  const CallEnd end = SolveService::EndOf(u);
  EXPECT_EQ(end.code, grpc::FAILED_PRECONDITION);
  EXPECT_EQ(end.message.rfind("MARGIN_UNREACHABLE: ", 0), 0u) << end.message;

  grasp::v1::SolveRequest long_id = PaperRequest(std::string(kMaxGraspIdBytes + 1, 'x'));
  const Outcome l = service.Serve(CallInfo{}, long_id, nullptr);
  EXPECT_EQ(l.response.status(), grasp::v1::INVALID_INPUT);
  EXPECT_NE(l.response.message().find("at most 256"), std::string::npos);
}

TEST_F(SolveServiceTest, RefusesWithoutTheToken) {
  SolveService service(config_, &metrics_, &cache_, "tok");
  CallInfo call;
  const Outcome refused = service.Serve(call, PaperRequest("a"), nullptr);
  EXPECT_EQ(refused.refusal, Refusal::kUnauthenticated);
  EXPECT_EQ(SolveService::EndOf(refused).code, grpc::UNAUTHENTICATED);
  call.authorization = "Bearer tok";
  EXPECT_EQ(service.Serve(call, PaperRequest("a"), nullptr).refusal, Refusal::kNone);
}

TEST_F(SolveServiceTest, RefusesPastCapacityAndWhileDraining) {
  SolveService service(config_, &metrics_, &cache_, "");
  Outcome refused;
  const Admission::Ticket held = service.Admit(CallInfo{}, Admission::Pool::kUnary, &refused);
  ASSERT_TRUE(held);
  EXPECT_FALSE(service.Admit(CallInfo{}, Admission::Pool::kUnary, &refused));
  EXPECT_EQ(refused.refusal, Refusal::kAtCapacity);
  EXPECT_NE(refused.message.find("--max-inflight"), std::string::npos);
  EXPECT_EQ(SolveService::EndOf(refused).code, grpc::RESOURCE_EXHAUSTED);
  service.StartDraining();
  EXPECT_EQ(service.Serve(CallInfo{}, PaperRequest("a"), nullptr).refusal, Refusal::kDraining);
  EXPECT_EQ(SolveService::EndOf(service.Serve(CallInfo{}, PaperRequest("a"), nullptr)).code,
            grpc::UNAVAILABLE);
}

TEST_F(SolveServiceTest, CancellationAndDeadlineAreRefusals) {
  SolveService service(config_, &metrics_, &cache_, "");
  CallInfo cancelled;
  cancelled.cancelled = [] { return true; };
  const Outcome c = service.Answer(cancelled, PaperRequest("c"), nullptr);
  EXPECT_EQ(c.refusal, Refusal::kCancelled);
  EXPECT_EQ(c.response.status(), grasp::v1::CANCELLED);
  EXPECT_EQ(SolveService::EndOf(c).code, grpc::CANCELLED);
  CallInfo late;
  late.deadline_passed = [] { return true; };
  const Outcome d = service.Answer(late, PaperRequest("d"), nullptr);
  EXPECT_EQ(d.refusal, Refusal::kDeadline);
  EXPECT_EQ(SolveService::EndOf(d).code, grpc::DEADLINE_EXCEEDED);
  // Nothing was cached for either.
  EXPECT_EQ(cache_.size(), 0u);
}

TEST_F(SolveServiceTest, TracedIteratesGoToTheSink) {
  SolveService service(config_, &metrics_, &cache_, "");
  int iterations = 0;
  const EventSink sink = [&iterations](const grasp::v1::SolveEvent& e) {
    iterations += e.has_iteration() ? 1 : 0;
    return true;
  };
  grasp::v1::SolveRequest request = PaperRequest("");
  const Outcome out = service.Serve(CallInfo{}, request, &sink);
  ASSERT_EQ(out.response.status(), grasp::v1::OPTIMAL);
  EXPECT_EQ(iterations, out.response.iterations() + out.response.initial().iterations());
  // A sink whose reader went away ends the call as cancelled.
  const EventSink gone = [](const grasp::v1::SolveEvent&) { return false; };
  const Outcome g = service.Serve(CallInfo{}, request, &gone);
  EXPECT_EQ(g.refusal, Refusal::kCancelled);
  EXPECT_EQ(g.message, "client stopped reading the stream");
}

TEST_F(SolveServiceTest, RecordCountsTheCall) {
  SolveService service(config_, &metrics_, &cache_, "");
  CallInfo call;
  call.rpc = "Test";
  const Outcome out = service.Serve(call, PaperRequest("m"), nullptr);
  service.Record(call, std::chrono::steady_clock::now(), out, SolveService::EndOf(out));
  const std::string text = metrics_.Scrape();
  EXPECT_NE(text.find("graspd_requests_total{code=\"OK\",rpc=\"Test\"} 1"), std::string::npos)
      << text;
}

// The admission gauges count the places held per pool (not the calls
// refused there), beside each pool's limit: tests wait on them to know a
// call was admitted, where the inflight gauge counts arrivals.
TEST_F(SolveServiceTest, AdmissionGaugesCountThePlacesHeld) {
  config_.max_batches = 2;
  SolveService service(config_, &metrics_, &cache_, "");
  const auto gauge = [this, &service](const std::string& series) {
    service.ReportAdmission();
    return testing::MetricValue(metrics_.Scrape(), series);
  };
  EXPECT_EQ(gauge("graspd_admission_limit{pool=\"unary\"}"), 1.0);
  EXPECT_EQ(gauge("graspd_admission_limit{pool=\"batch\"}"), 2.0);
  EXPECT_EQ(gauge("graspd_admitted_calls{pool=\"unary\"}"), 0.0);
  Outcome refused;
  {
    const Admission::Ticket unary = service.Admit(CallInfo{}, Admission::Pool::kUnary, &refused);
    const Admission::Ticket batch = service.Admit(CallInfo{}, Admission::Pool::kBatch, &refused);
    ASSERT_TRUE(unary && batch);
    EXPECT_FALSE(service.Admit(CallInfo{}, Admission::Pool::kUnary, &refused));
    EXPECT_EQ(gauge("graspd_admitted_calls{pool=\"unary\"}"), 1.0);
    EXPECT_EQ(gauge("graspd_admitted_calls{pool=\"batch\"}"), 1.0);
    EXPECT_EQ(gauge("graspd_admitted_calls{pool=\"stream\"}"), 0.0);
  }
  EXPECT_EQ(gauge("graspd_admitted_calls{pool=\"unary\"}"), 0.0);
  EXPECT_EQ(gauge("graspd_admitted_calls{pool=\"batch\"}"), 0.0);
}

}  // namespace
}  // namespace graspd
