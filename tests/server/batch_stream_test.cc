// SolveBatch and SolveStream against a real graspd: statuses as data, order,
// warm starts, quality, the documented limits, deadlines, cancellation,
// auth and drain.
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <future>
#include <iostream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "grasp/v1/grasp.grpc.pb.h"
#include "graspd_process.h"
#include "requests.h"

namespace graspd::testing {
namespace {

using namespace std::chrono_literals;
using grasp::v1::GraspForceOptimizer;
using grasp::v1::SolveBatchRequest;
using grasp::v1::SolveBatchResponse;
using grasp::v1::SolveRequest;
using grasp::v1::SolveResponse;

SolveRequest Feasible(const std::string& id) {
  SolveRequest r = LoadRequest("paper_gravity_margin0.json");
  r.mutable_grasp()->set_id(id);
  r.mutable_options()->set_cold_start(true);
  return r;
}

SolveRequest Infeasible(const std::string& id) {
  SolveRequest r = Feasible(id);
  for (auto& c : *r.mutable_grasp()->mutable_contacts()) c.set_model(grasp::v1::FRICTIONLESS);
  return r;
}

SolveRequest Invalid(const std::string& id) {
  SolveRequest r = Feasible(id);
  r.mutable_grasp()->mutable_contacts(2)->set_friction(-1);
  return r;
}

SolveRequest Unreachable(const std::string& id) {
  SolveRequest r = Feasible(id);
  r.mutable_options()->set_initial_margin(0.99);
  r.mutable_options()->set_report_quality(true);
  return r;
}

// A flow of seconds: a million steps on 200 contacts (a sphere).
SolveRequest SlowFlow() {
  SolveRequest slow = Feasible("slow");
  auto* contacts = slow.mutable_grasp()->mutable_contacts();
  const grasp::v1::Contact soft = contacts->Get(0);
  contacts->Clear();
  for (int i = 0; i < 200; ++i) {
    const double th = 2.399963 * i, z = 1.0 - (2.0 * i + 1.0) / 200.0;
    const double r = std::sqrt(1.0 - z * z);
    grasp::v1::Contact* c = contacts->Add();
    *c = soft;
    c->clear_tangent();
    c->clear_bitangent();
    c->mutable_position()->set_x(50 * r * std::cos(th));
    c->mutable_position()->set_y(50 * r * std::sin(th));
    c->mutable_position()->set_z(50 * z);
    c->mutable_normal()->set_x(-r * std::cos(th));
    c->mutable_normal()->set_y(-r * std::sin(th));
    c->mutable_normal()->set_z(-z);
  }
  slow.mutable_options()->set_method(grasp::v1::GRADIENT_FLOW);
  slow.mutable_options()->set_max_iterations(1000000);
  return slow;
}

class Server {
 public:
  explicit Server(std::vector<std::string> flags = {}) : process_(std::move(flags)) {
    std::string error;
    started_ = process_.Start(&error);
    EXPECT_TRUE(started_) << error;
    channel_ = grpc::CreateChannel(process_.address(), grpc::InsecureChannelCredentials());
    stub_ = GraspForceOptimizer::NewStub(channel_);
  }
  grpc::Status Batch(const SolveBatchRequest& batch, SolveBatchResponse* response,
                     std::chrono::milliseconds timeout = 30s, const std::string& token = "") {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + timeout);
    if (!token.empty()) context.AddMetadata("authorization", "Bearer " + token);
    return stub_->SolveBatch(&context, batch, response);
  }
  GraspdProcess& process() { return process_; }
  GraspForceOptimizer::Stub* stub() { return stub_.get(); }
  std::shared_ptr<grpc::Channel> channel() { return channel_; }
  bool started() const { return started_; }

 private:
  GraspdProcess process_;
  bool started_ = false;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<GraspForceOptimizer::Stub> stub_;
};

double SumNormal(const SolveResponse& r) {
  double sum = 0;
  for (const auto& f : r.forces()) sum += f.normal();
  return sum;
}

TEST(GraspdBatch, MixedItemsAreDataInOrder) {
  Server server;
  ASSERT_TRUE(server.started());
  SolveBatchRequest batch;
  *batch.add_requests() = Feasible("item-0");
  *batch.add_requests() = Infeasible("item-1");
  *batch.add_requests() = Invalid("item-2");
  *batch.add_requests() = Unreachable("item-3");
  SolveRequest quality = Feasible("item-4");
  quality.mutable_options()->set_report_quality(true);
  *batch.add_requests() = quality;
  SolveRequest long_id = Feasible(std::string(300, 'x'));
  *batch.add_requests() = long_id;
  // Many more feasible items, so that several workers take part.
  for (int i = 6; i < 200; ++i) *batch.add_requests() = Feasible("item-" + std::to_string(i));

  SolveBatchResponse response;
  const grpc::Status status = server.Batch(batch, &response);
  ASSERT_TRUE(status.ok()) << status.error_message();
  ASSERT_EQ(response.responses_size(), batch.requests_size());
  for (int i = 0; i < response.responses_size(); ++i) {
    EXPECT_EQ(response.responses(i).grasp_id(), batch.requests(i).grasp().id()) << i;
  }
  EXPECT_EQ(response.responses(0).status(), grasp::v1::OPTIMAL);
  EXPECT_EQ(response.responses(1).status(), grasp::v1::INFEASIBLE_WRENCH);
  EXPECT_FALSE(response.responses(1).message().empty());
  EXPECT_EQ(response.responses(2).status(), grasp::v1::INVALID_INPUT);
  EXPECT_NE(response.responses(2).message().find("contact 2: friction"), std::string::npos)
      << response.responses(2).message();
  const SolveResponse& unreachable = response.responses(3);
  EXPECT_EQ(unreachable.status(), grasp::v1::MARGIN_UNREACHABLE);
  ASSERT_TRUE(unreachable.has_quality());
  EXPECT_LT(unreachable.quality().max_margin(), 0.99);
  EXPECT_GT(unreachable.quality().max_margin(), 0.0);
  EXPECT_EQ(response.responses(4).status(), grasp::v1::OPTIMAL);
  ASSERT_TRUE(response.responses(4).has_quality());
  // The same grasp and wrench: one largest margin, whatever was asked.
  EXPECT_NEAR(response.responses(4).quality().max_margin(), unreachable.quality().max_margin(),
              1e-4);
  EXPECT_EQ(response.responses(5).status(), grasp::v1::INVALID_INPUT);
  EXPECT_NE(response.responses(5).message().find("at most 256"), std::string::npos);

  // Each answer is the one Solve gives.
  SolveResponse single;
  grpc::ClientContext context;
  ASSERT_TRUE(server.stub()->Solve(&context, Feasible("single"), &single).ok());
  for (int i = 6; i < response.responses_size(); ++i) {
    ASSERT_EQ(response.responses(i).status(), grasp::v1::OPTIMAL) << i;
    EXPECT_NEAR(SumNormal(response.responses(i)), SumNormal(single), 1e-9) << i;
  }
  const std::string metrics = HttpGet(server.process().metrics_port(), "/metrics");
  EXPECT_EQ(MetricValue(metrics, "graspd_batch_items_total{rpc=\"SolveBatch\",status=\"OPTIMAL\"}"),
            196);
  EXPECT_EQ(
      MetricValue(metrics, "graspd_batch_items_total{rpc=\"SolveBatch\",status=\"INVALID_INPUT\"}"),
      2);
  EXPECT_EQ(MetricValue(metrics, "graspd_batch_items_count{rpc=\"SolveBatch\"}"), 1);
  EXPECT_EQ(MetricValue(metrics, "graspd_batch_items_sum{rpc=\"SolveBatch\"}"), 200);
  EXPECT_EQ(MetricValue(metrics, "graspd_requests_total{code=\"OK\",rpc=\"SolveBatch\"}"), 1);
}

TEST(GraspdBatch, ItemsUseTheWarmStartCache) {
  Server server;
  ASSERT_TRUE(server.started());
  SolveRequest request = LoadRequest("paper_gravity_margin20.json");
  request.mutable_grasp()->set_id("warm");
  SolveResponse first;
  grpc::ClientContext context;
  ASSERT_TRUE(server.stub()->Solve(&context, request, &first).ok());
  EXPECT_FALSE(first.warm_started());
  SolveBatchRequest batch;
  *batch.add_requests() = request;
  SolveRequest cold = request;
  cold.mutable_options()->set_cold_start(true);
  *batch.add_requests() = cold;
  SolveBatchResponse response;
  ASSERT_TRUE(server.Batch(batch, &response).ok());
  ASSERT_EQ(response.responses_size(), 2);
  EXPECT_TRUE(response.responses(0).warm_started());
  EXPECT_FALSE(response.responses(1).warm_started());
}

TEST(GraspdBatch, OverTheItemLimitIsRefusedNamingIt) {
  Server server({"--max-batch-items=5"});
  ASSERT_TRUE(server.started());
  SolveBatchRequest batch;
  for (int i = 0; i < 5; ++i) *batch.add_requests() = Feasible("f" + std::to_string(i));
  SolveBatchResponse response;
  ASSERT_TRUE(server.Batch(batch, &response).ok());
  EXPECT_EQ(response.responses_size(), 5);
  *batch.add_requests() = Feasible("f5");
  response.Clear();
  const grpc::Status status = server.Batch(batch, &response);
  EXPECT_EQ(status.error_code(), grpc::RESOURCE_EXHAUSTED);
  EXPECT_NE(status.error_message().find("at most 5 (--max-batch-items)"), std::string::npos)
      << status.error_message();
  EXPECT_EQ(response.responses_size(), 0);
  // Over the byte limit: gRPC's own refusal, and graspd keeps serving.
  Server small({"--max-message-bytes=65536"});
  ASSERT_TRUE(small.started());
  SolveBatchRequest big;
  while (big.ByteSizeLong() < 70000) *big.add_requests() = Feasible(std::string(200, 'b'));
  EXPECT_EQ(small.Batch(big, &response).error_code(), grpc::RESOURCE_EXHAUSTED);
  SolveBatchRequest one;
  *one.add_requests() = Feasible("after");
  EXPECT_TRUE(small.Batch(one, &response).ok());
}

// Batches are long calls with a pool of their own: a batch in flight takes
// none of the --max-inflight places Solve needs (before, ten clients looping
// 1 000-item batches left 72 % of other Solves refused at capacity), and a
// batch past --max-batches is refused naming it.
TEST(GraspdBatch, BatchesTakeNoSolvePlace) {
  Server server({"--workers=1", "--max-inflight=1", "--max-batches=1"});
  ASSERT_TRUE(server.started());
  SolveBatchRequest long_batch;
  for (int i = 0; i < 50; ++i) *long_batch.add_requests() = LongFlow();
  grpc::ClientContext held;
  held.set_deadline(std::chrono::system_clock::now() + 60s);
  SolveBatchResponse held_response;
  grpc::Status held_status;
  std::promise<void> held_done;
  server.stub()->async()->SolveBatch(&held, &long_batch, &held_response, [&](grpc::Status s) {
    held_status = std::move(s);
    held_done.set_value();
  });
  // Admitted before the next call (the inflight gauge counts arrivals: CI
  // once saw the second batch overtake the first between the two).
  EXPECT_EQ(MetricOnceItReads(server.process().metrics_port(),
                              "graspd_admitted_calls{pool=\"batch\"}", 1.0),
            1.0);
  EXPECT_EQ(MetricValue(HttpGet(server.process().metrics_port(), "/metrics"),
                        "graspd_admission_limit{pool=\"batch\"}"),
            1.0);
  SolveBatchRequest one;
  *one.add_requests() = Feasible("second-batch");
  SolveBatchResponse second_response;
  const grpc::Status second = server.Batch(one, &second_response);
  EXPECT_EQ(second.error_code(), grpc::RESOURCE_EXHAUSTED);
  EXPECT_NE(second.error_message().find("(1 batches in flight, --max-batches)"), std::string::npos)
      << second.error_message();
  // The only unary place is Solve's: answered behind the batch's current item.
  for (int i = 0; i < 3; ++i) {
    SolveResponse ok;
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + 30s);
    const grpc::Status status = server.stub()->Solve(&context, Feasible("solve"), &ok);
    EXPECT_TRUE(status.ok()) << status.error_message();
    EXPECT_EQ(ok.status(), grasp::v1::OPTIMAL);
  }
  held.TryCancel();
  held_done.get_future().wait();
  EXPECT_EQ(held_status.error_code(), grpc::CANCELLED) << held_status.error_message();
}

TEST(GraspdBatch, UndecodableBatchIsInvalidArgument) {
  Server server;
  ASSERT_TRUE(server.started());
  grpc::GenericStub stub(server.channel());
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 20s);
  grpc::Slice slice(std::string("\xff\xff\xff\xff", 4));
  const grpc::ByteBuffer body(&slice, 1);
  grpc::ByteBuffer reply;
  std::promise<grpc::Status> done;
  stub.UnaryCall(&context, "/grasp.v1.GraspForceOptimizer/SolveBatch", {}, &body, &reply,
                 [&done](grpc::Status s) { done.set_value(s); });
  const grpc::Status status = done.get_future().get();
  EXPECT_EQ(status.error_code(), grpc::INVALID_ARGUMENT);
  EXPECT_NE(status.error_message().find("grasp.v1.SolveBatchRequest"), std::string::npos)
      << status.error_message();
}

TEST(GraspdBatch, DeadlineMidBatchEndsTheCallAndFreesTheWorkers) {
  Server server({"--workers=2"});
  ASSERT_TRUE(server.started());
  SolveBatchRequest batch;
  for (int i = 0; i < 50; ++i) *batch.add_requests() = LongFlow();
  SolveBatchResponse response;
  // 2 s of the batch's ~5: graspd's own deadline check needs 250 ms left
  // when the call starts, or a slow start would end it as a client cancel.
  const grpc::Status status = server.Batch(batch, &response, 2s);
  EXPECT_EQ(status.error_code(), grpc::DEADLINE_EXCEEDED);
  // graspd stopped computing the rest: a Solve is answered, and the batch
  // is counted as ended by its deadline.
  SolveResponse ok;
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 30s);
  EXPECT_TRUE(server.stub()->Solve(&context, Feasible("after"), &ok).ok());
  EXPECT_EQ(
      MetricOnceItReads(server.process().metrics_port(),
                        "graspd_requests_total{code=\"DEADLINE_EXCEEDED\",rpc=\"SolveBatch\"}", 1),
      1);
  // The latency histogram tells a deadline from a client's cancel.
  const std::string metrics = HttpGet(server.process().metrics_port(), "/metrics");
  EXPECT_EQ(MetricValue(metrics,
                        "graspd_solve_duration_seconds_count{method=\"batch\",outcome=\"deadline\","
                        "rpc=\"SolveBatch\"}"),
            1)
      << metrics;
}

// Requests the core refuses as invalid are never cache lookups: they count
// no warm-start miss (five of them counted five).
TEST(GraspdBatch, InvalidRequestsCountNoWarmStartMiss) {
  Server server;
  ASSERT_TRUE(server.started());
  SolveBatchRequest batch;
  for (int i = 0; i < 5; ++i) {
    SolveRequest bad = Invalid("bad-" + std::to_string(i));
    bad.mutable_options()->set_cold_start(false);  // (a lookup, were it valid)
    *batch.add_requests() = bad;
  }
  SolveRequest fresh = Feasible("fresh");
  fresh.mutable_options()->set_cold_start(false);
  *batch.add_requests() = fresh;
  SolveBatchResponse response;
  ASSERT_TRUE(server.Batch(batch, &response).ok());
  ASSERT_EQ(response.responses(0).status(), grasp::v1::INVALID_INPUT);
  const std::string metrics = HttpGet(server.process().metrics_port(), "/metrics");
  EXPECT_EQ(MetricValue(metrics, "graspd_warm_starts_total{result=\"miss\"}"), 1) << metrics;
}

// An item past --max-solve-seconds is data, as an infeasible one is: its
// answer CANCELLED with the flag named, and the items after it answered.
TEST(GraspdBatch, AnItemPastTheSolveBudgetIsDataAndTheNextIsAnswered) {
  Server server({"--max-solve-seconds", "0.05"});
  ASSERT_TRUE(server.started());
  SolveBatchRequest batch;
  *batch.add_requests() = LongFlow();
  *batch.add_requests() = Feasible("after");
  SolveBatchResponse response;
  const grpc::Status status = server.Batch(batch, &response);
  ASSERT_TRUE(status.ok()) << status.error_message();
  ASSERT_EQ(response.responses_size(), 2);
  EXPECT_EQ(response.responses(0).status(), grasp::v1::CANCELLED);
  EXPECT_NE(response.responses(0).message().find("--max-solve-seconds"), std::string::npos)
      << response.responses(0).message();
  EXPECT_EQ(response.responses(1).status(), grasp::v1::OPTIMAL);
  EXPECT_EQ(response.responses(1).grasp_id(), "after");
}

TEST(GraspdStream, AnItemPastTheSolveBudgetIsDataAndTheStreamGoesOn) {
  Server server({"--max-solve-seconds", "0.05"});
  ASSERT_TRUE(server.started());
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 30s);
  auto stream = server.stub()->SolveStream(&context);
  SolveResponse answer;
  ASSERT_TRUE(stream->Write(LongFlow()));
  ASSERT_TRUE(stream->Read(&answer));
  EXPECT_EQ(answer.status(), grasp::v1::CANCELLED);
  EXPECT_NE(answer.message().find("--max-solve-seconds"), std::string::npos) << answer.message();
  ASSERT_TRUE(stream->Write(Feasible("next")));
  ASSERT_TRUE(stream->Read(&answer));
  EXPECT_EQ(answer.status(), grasp::v1::OPTIMAL);
  ASSERT_TRUE(stream->WritesDone());
  const grpc::Status status = stream->Finish();
  EXPECT_TRUE(status.ok()) << status.error_message();
}

// --max-message-bytes bounds requests; the answers (forces and margins per
// contact, about twice the request) are sent whatever their size, never
// refused after every item was solved.
TEST(GraspdBatch, AnswersLargerThanTheRequestLimitAreSent) {
  Server server({"--max-message-bytes", "65536"});
  ASSERT_TRUE(server.started());
  SolveBatchRequest batch;
  for (int i = 0;; ++i) {
    const SolveRequest item = Feasible("item-" + std::to_string(i));
    if (batch.ByteSizeLong() + item.ByteSizeLong() + 8 > 65536) break;
    *batch.add_requests() = item;
  }
  SolveBatchResponse response;
  const grpc::Status status = server.Batch(batch, &response);
  ASSERT_TRUE(status.ok()) << status.error_message();
  ASSERT_EQ(response.responses_size(), batch.requests_size());
  EXPECT_GT(response.ByteSizeLong(), 65536u);  // the answers are over the request limit
  for (const SolveResponse& r : response.responses()) EXPECT_EQ(r.status(), grasp::v1::OPTIMAL);
}

// A SolveStream that sends nothing held its --max-streams place for as long
// as its client liked; past --stream-idle-timeout it is ended, the reason
// logged, and its place serves the next stream.
TEST(GraspdStream, AStreamWithoutRequestsIsEndedAfterTheIdleTimeout) {
  Server server({"--stream-idle-timeout=0.5", "--max-streams=1"});
  ASSERT_TRUE(server.started());
  grpc::ClientContext idle_context;
  idle_context.set_deadline(std::chrono::system_clock::now() + 30s);
  auto idle = server.stub()->SolveStream(&idle_context);
  SolveResponse answer;
  EXPECT_FALSE(idle->Read(&answer));  // until graspd ends it
  // Ended by graspd (CANCELLED), not by the client's deadline.
  EXPECT_EQ(idle->Finish().error_code(), grpc::CANCELLED);
  // Its place is free once graspd's handler has returned, which can be a
  // moment after the client saw the cancel.
  EXPECT_EQ(MetricOnceItReads(server.process().metrics_port(),
                              "graspd_admitted_calls{pool=\"stream\"}", 0.0),
            0.0);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 30s);
  auto next = server.stub()->SolveStream(&context);
  ASSERT_TRUE(next->Write(Feasible("after")));
  ASSERT_TRUE(next->Read(&answer)) << next->Finish().error_message();
  EXPECT_EQ(answer.status(), grasp::v1::OPTIMAL);
  ASSERT_TRUE(next->WritesDone());
  EXPECT_TRUE(next->Finish().ok());
  EXPECT_NE(server.process().Log().find("no request for 0.5 s (--stream-idle-timeout)"),
            std::string::npos)
      << server.process().Log();
}

// The idle time is the wait for each next request, not the stream's age.
TEST(GraspdStream, RequestsKeepAStreamFromIdling) {
  Server server({"--stream-idle-timeout=1"});
  ASSERT_TRUE(server.started());
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 60s);
  auto stream = server.stub()->SolveStream(&context);
  for (int i = 0; i < 8; ++i) {  // 8 x 0.25 s: twice the idle timeout in all
    std::this_thread::sleep_for(250ms);
    ASSERT_TRUE(stream->Write(Feasible("tick")));
    SolveResponse answer;
    ASSERT_TRUE(stream->Read(&answer)) << i;
    EXPECT_EQ(answer.status(), grasp::v1::OPTIMAL);
  }
  ASSERT_TRUE(stream->WritesDone());
  EXPECT_TRUE(stream->Finish().ok());
}

// A wrench per control tick along a trajectory, on one stream.
TEST(GraspdStream, WarmStartsAlongATrajectoryInOrder) {
  Server server;
  ASSERT_TRUE(server.started());
  grpc::ClientContext context;
  auto stream = server.stub()->SolveStream(&context);
  const SolveRequest base = LoadRequest("paper_gravity_margin20.json");
  const int ticks = 30;
  std::vector<SolveRequest> requests;
  std::vector<SolveResponse> answers;
  for (int t = 0; t < ticks; ++t) {
    SolveRequest r = base;
    r.mutable_grasp()->set_id("trajectory");
    const double s = 1.0 + 0.01 * t;
    auto* f = r.mutable_wrench()->mutable_force();
    f->set_x(f->x() * s);
    f->set_y(f->y() * s);
    f->set_z(f->z() * s);
    if (t == 10) r.mutable_grasp()->mutable_contacts(0)->set_friction(-1);
    requests.push_back(r);
    ASSERT_TRUE(stream->Write(r));
    SolveResponse answer;
    ASSERT_TRUE(stream->Read(&answer));
    answers.push_back(answer);
  }
  ASSERT_TRUE(stream->WritesDone());
  SolveResponse extra;
  EXPECT_FALSE(stream->Read(&extra));
  const grpc::Status status = stream->Finish();
  ASSERT_TRUE(status.ok()) << status.error_message();
  int warm = 0;
  for (int t = 0; t < ticks; ++t) {
    if (t == 10) {
      EXPECT_EQ(answers[t].status(), grasp::v1::INVALID_INPUT);
      EXPECT_NE(answers[t].message().find("contact 0: friction"), std::string::npos);
      continue;
    }
    EXPECT_EQ(answers[t].status(), grasp::v1::OPTIMAL) << t;
    // The core starts cold when the last answer is no safe start for the
    // new wrench; along a smooth trajectory it mostly is.
    if (answers[t].warm_started()) ++warm;
    // A warm start never makes the answer worse than a cold Solve's.
    SolveRequest cold = requests[t];
    cold.mutable_options()->set_cold_start(true);
    SolveResponse reference;
    grpc::ClientContext solve;
    ASSERT_TRUE(server.stub()->Solve(&solve, cold, &reference).ok());
    EXPECT_LE(answers[t].cost(), reference.cost() + 1e-6 * std::abs(reference.cost())) << t;
    EXPECT_LT(answers[t].equilibrium_residual(), 1e-6) << t;
    // In order: the forces grow with the wrench.
    if (t > 0 && t != 11) EXPECT_GT(SumNormal(answers[t]), SumNormal(answers[t - 1])) << t;
  }
  EXPECT_FALSE(answers[0].warm_started());
  EXPECT_GE(warm, 2 * ticks / 3);
  const std::string metrics = HttpGet(server.process().metrics_port(), "/metrics");
  EXPECT_EQ(
      MetricValue(metrics, "graspd_batch_items_total{rpc=\"SolveStream\",status=\"OPTIMAL\"}"),
      ticks - 1);
  EXPECT_EQ(MetricValue(metrics, "graspd_requests_total{code=\"OK\",rpc=\"SolveStream\"}"), 1);
}

TEST(GraspdStream, UndecodableMessageIsAnInvalidInputAnswer) {
  Server server;
  ASSERT_TRUE(server.started());
  grpc::ClientContext context;
  const grpc::internal::RpcMethod method("/grasp.v1.GraspForceOptimizer/SolveStream",
                                         grpc::internal::RpcMethod::BIDI_STREAMING);
  std::unique_ptr<grpc::ClientReaderWriter<grpc::ByteBuffer, grpc::ByteBuffer>> stream(
      grpc::internal::ClientReaderWriterFactory<grpc::ByteBuffer, grpc::ByteBuffer>::Create(
          server.channel().get(), method, &context));
  const auto send = [&stream](const std::string& bytes) {
    grpc::Slice slice(bytes);
    return stream->Write(grpc::ByteBuffer(&slice, 1));
  };
  const auto receive = [&stream](SolveResponse* r) {
    grpc::ByteBuffer bytes;
    if (!stream->Read(&bytes)) return false;
    std::vector<grpc::Slice> slices;
    bytes.Dump(&slices);
    std::string data;
    for (const auto& s : slices) data.append(reinterpret_cast<const char*>(s.begin()), s.size());
    return r->ParseFromString(data);
  };
  SolveResponse answer;
  ASSERT_TRUE(send(Feasible("a").SerializeAsString()));
  ASSERT_TRUE(receive(&answer));
  EXPECT_EQ(answer.status(), grasp::v1::OPTIMAL);
  ASSERT_TRUE(send(std::string("\xff\xff\xff\xff", 4)));
  ASSERT_TRUE(receive(&answer));
  EXPECT_EQ(answer.status(), grasp::v1::INVALID_INPUT);
  EXPECT_NE(answer.message().find("message 1: request does not parse as grasp.v1.SolveRequest"),
            std::string::npos)
      << answer.message();
  // The stream goes on.
  ASSERT_TRUE(send(Feasible("b").SerializeAsString()));
  ASSERT_TRUE(receive(&answer));
  EXPECT_EQ(answer.status(), grasp::v1::OPTIMAL);
  EXPECT_EQ(answer.grasp_id(), "b");
  stream->WritesDone();
  EXPECT_TRUE(stream->Finish().ok());
}

TEST(GraspdStream, CancelMidStreamStopsTheSolve) {
  Server server({"--workers=1"});
  ASSERT_TRUE(server.started());
  grpc::ClientContext context;
  auto stream = server.stub()->SolveStream(&context);
  ASSERT_TRUE(stream->Write(Feasible("first")));
  SolveResponse answer;
  ASSERT_TRUE(stream->Read(&answer));
  EXPECT_EQ(answer.status(), grasp::v1::OPTIMAL);
  ASSERT_TRUE(stream->Write(LongFlow()));  // long enough to be mid-solve
  std::this_thread::sleep_for(200ms);
  context.TryCancel();
  EXPECT_EQ(stream->Finish().error_code(), grpc::CANCELLED);
  // The only worker is free again.
  SolveResponse ok;
  grpc::ClientContext solve;
  solve.set_deadline(std::chrono::system_clock::now() + 30s);
  EXPECT_TRUE(server.stub()->Solve(&solve, Feasible("after"), &ok).ok());
  EXPECT_EQ(MetricOnceItReads(server.process().metrics_port(),
                              "graspd_requests_total{code=\"CANCELLED\",rpc=\"SolveStream\"}", 1),
            1);
}

TEST(GraspdBatchAndStream, AuthIsRequired) {
  // Per process: test binaries run side by side share TempDir.
  const std::string token_file =
      ::testing::TempDir() + "/graspd_batch_token." + std::to_string(getpid());
  std::ofstream(token_file) << "batch-token\n";
  Server server({"--auth-token-file=" + token_file});
  ASSERT_TRUE(server.started());
  SolveBatchRequest batch;
  *batch.add_requests() = Feasible("a");
  SolveBatchResponse response;
  EXPECT_EQ(server.Batch(batch, &response).error_code(), grpc::UNAUTHENTICATED);
  EXPECT_EQ(server.Batch(batch, &response, 30s, "wrong").error_code(), grpc::UNAUTHENTICATED);
  ASSERT_TRUE(server.Batch(batch, &response, 30s, "batch-token").ok());
  EXPECT_EQ(response.responses(0).status(), grasp::v1::OPTIMAL);

  grpc::ClientContext refused;
  auto stream = server.stub()->SolveStream(&refused);
  stream->Write(Feasible("a"));
  SolveResponse answer;
  EXPECT_FALSE(stream->Read(&answer));
  EXPECT_EQ(stream->Finish().error_code(), grpc::UNAUTHENTICATED);
  grpc::ClientContext allowed;
  allowed.AddMetadata("authorization", "Bearer batch-token");
  auto ok_stream = server.stub()->SolveStream(&allowed);
  ASSERT_TRUE(ok_stream->Write(Feasible("a")));
  ASSERT_TRUE(ok_stream->Read(&answer));
  EXPECT_EQ(answer.status(), grasp::v1::OPTIMAL);
  ok_stream->WritesDone();
  EXPECT_TRUE(ok_stream->Finish().ok());
}

TEST(GraspdBatchAndStream, DrainRefusesNewCallsAndEndsOpenStreams) {
  Server server({"--drain-timeout=30", "--max-solve-seconds=3"});
  ASSERT_TRUE(server.started());
  grpc::ClientContext context;
  auto stream = server.stub()->SolveStream(&context);
  ASSERT_TRUE(stream->Write(Feasible("before")));
  SolveResponse answer;
  ASSERT_TRUE(stream->Read(&answer));
  // A solve in flight holds the drain (for its 3 s budget), so the stream
  // below is still open when its next request arrives.
  auto held = std::async(std::launch::async, [&server] {
    grpc::ClientContext c;
    c.set_deadline(std::chrono::system_clock::now() + 60s);
    SolveResponse r;
    return server.stub()->Solve(&c, SlowFlow(), &r).error_code();
  });
  // Admitted (the inflight gauge would count it on arrival) before SIGTERM.
  EXPECT_EQ(MetricOnceItReads(server.process().metrics_port(),
                              "graspd_admitted_calls{pool=\"unary\"}", 1.0),
            1.0);
  auto exit_code =
      std::async(std::launch::async, [&server] { return server.process().Terminate(60.0); });
  // Wait until graspd refuses new batches as draining.
  SolveBatchRequest batch;
  *batch.add_requests() = Feasible("during");
  grpc::Status refused;
  for (int i = 0; i < 600; ++i) {
    SolveBatchResponse response;
    refused = server.Batch(batch, &response);
    if (refused.error_code() == grpc::UNAVAILABLE) break;
    std::this_thread::sleep_for(50ms);
  }
  EXPECT_EQ(refused.error_code(), grpc::UNAVAILABLE);
  EXPECT_NE(refused.error_message().find("draining"), std::string::npos) << refused.error_message();
  // The open stream's next request starts no solve: the stream ends
  // UNAVAILABLE, saying to send it again elsewhere.
  ASSERT_TRUE(stream->Write(Feasible("last")));
  EXPECT_FALSE(stream->Read(&answer));
  const grpc::Status end = stream->Finish();
  EXPECT_EQ(end.error_code(), grpc::UNAVAILABLE);
  EXPECT_NE(end.error_message().find("this request was not answered: reopen the stream elsewhere"),
            std::string::npos)
      << end.error_message();
  EXPECT_EQ(held.get(), grpc::RESOURCE_EXHAUSTED);  // (its budget, not the drain, ended it)
  EXPECT_EQ(exit_code.get(), 0);
}

// A SolveStream waiting for its next request when the drain begins (a
// controller between ticks) holds no work: graspd's exit does not wait
// --drain-timeout for it (it did, and then logged the stream as cancelled
// by the client); the server's shutdown ends it, UNAVAILABLE at the client,
// and the log says why.
TEST(GraspdBatchAndStream, AnIdleStreamDoesNotHoldTheDrain) {
  // Held to the drain timeout, graspd would outlast Terminate's 60 s.
  Server server({"--drain-timeout=600"});
  ASSERT_TRUE(server.started());
  grpc::ClientContext context;
  auto stream = server.stub()->SolveStream(&context);
  ASSERT_TRUE(stream->Write(Feasible("tick")));
  SolveResponse answer;
  ASSERT_TRUE(stream->Read(&answer));
  const auto start = std::chrono::steady_clock::now();
  EXPECT_EQ(server.process().Terminate(60.0), 0);
  std::cout << "exit with an idle stream: "
            << std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count()
            << " s (--drain-timeout 600)\n";
  EXPECT_FALSE(stream->Read(&answer));
  EXPECT_EQ(stream->Finish().error_code(), grpc::UNAVAILABLE);
  const std::string log = server.process().Log();
  EXPECT_NE(log.find("the stream was idle and is ended (1 requests answered)"), std::string::npos)
      << log;
}

// A stream that ends during an item (here its client cancels a long one)
// still counts the requests it answered in the per-stream histogram, as
// graspd_batch_items_total does (the stream was left out of it).
TEST(GraspdStream, AStreamEndedDuringAnItemCountsTheRequestsItAnswered) {
  Server server({"--max-solve-seconds=0"});
  ASSERT_TRUE(server.started());
  grpc::ClientContext context;
  auto stream = server.stub()->SolveStream(&context);
  SolveResponse answer;
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE(stream->Write(Feasible("s" + std::to_string(i))));
    ASSERT_TRUE(stream->Read(&answer));
  }
  const SolveRequest slow = SlowFlow();
  ASSERT_TRUE(stream->Write(slow));
  std::this_thread::sleep_for(300ms);  // into the slow item
  context.TryCancel();
  stream->Finish();
  const std::string count = "graspd_batch_items_count{rpc=\"SolveStream\"}";
  MetricOnceItReads(server.process().metrics_port(), count, 1);
  const std::string metrics = HttpGet(server.process().metrics_port(), "/metrics");
  EXPECT_EQ(MetricValue(metrics, count), 1) << metrics;
  EXPECT_EQ(MetricValue(metrics, "graspd_batch_items_sum{rpc=\"SolveStream\"}"), 3) << metrics;
}

}  // namespace
}  // namespace graspd::testing
