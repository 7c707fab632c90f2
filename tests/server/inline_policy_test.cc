// Which Solve calls run on gRPC's callback thread (GraspService::RunsInline):
// short, bounded work only.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "convert/conversion.h"
#include "grasp_service.h"

namespace graspd {
namespace {

grasp::v1::SolveRequest Paper() {
  std::ifstream in(std::string(TEST_DATA_DIR) + "/paper_wrench_margin20.json");
  std::stringstream s;
  s << in.rdbuf();
  grasp::v1::SolveRequest r;
  std::string error;
  EXPECT_TRUE(grasp::convert::ParseJson(s.str(), &r, &error)) << error;
  return r;
}

TEST(InlinePolicyTest, NewtonAndInitialValuesWithDefaultCapsRunInline) {
  grasp::v1::SolveRequest r = Paper();
  EXPECT_TRUE(GraspService::RunsInline(r));
  r.mutable_options()->set_method(grasp::v1::NEWTON);
  EXPECT_TRUE(GraspService::RunsInline(r));
  r.mutable_options()->set_method(grasp::v1::INITIAL_ONLY);
  EXPECT_TRUE(GraspService::RunsInline(r));
  r.mutable_options()->set_cold_start(true);  // a cold Newton is still short
  r.mutable_options()->set_method(grasp::v1::NEWTON);
  EXPECT_TRUE(GraspService::RunsInline(r));
}

TEST(InlinePolicyTest, LongOrUnboundedWorkGoesToThePool) {
  const auto with = [](auto change) {
    grasp::v1::SolveRequest r = Paper();
    change(r.mutable_options());
    return GraspService::RunsInline(r);
  };
  EXPECT_FALSE(with([](grasp::v1::SolveOptions* o) { o->set_method(grasp::v1::GRADIENT_FLOW); }));
  EXPECT_FALSE(with([](grasp::v1::SolveOptions* o) { o->set_report_quality(true); }));
  EXPECT_FALSE(with([](grasp::v1::SolveOptions* o) { o->set_max_iterations(100); }));
  EXPECT_FALSE(with([](grasp::v1::SolveOptions* o) { o->set_max_initial_iterations(10); }));
}

TEST(InlinePolicyTest, GraspsUpToTheContactBoundRunInline) {
  grasp::v1::SolveRequest r = Paper();
  ASSERT_LT(r.grasp().contacts_size(), GraspService::kInlineMaxContacts);
  while (r.grasp().contacts_size() < GraspService::kInlineMaxContacts) {
    *r.mutable_grasp()->add_contacts() = r.grasp().contacts(0);
  }
  EXPECT_TRUE(GraspService::RunsInline(r));
  *r.mutable_grasp()->add_contacts() = r.grasp().contacts(0);
  EXPECT_FALSE(GraspService::RunsInline(r));
}

}  // namespace
}  // namespace graspd
