// Properties a robot relies on, over random grasps on spheres, boxes and
// cylinders with every contact model: Coulomb's inequality, answers that do
// not depend on units, the margin floor at every reachable level, a start
// sized to the load, object-frame equilibrium, and warnings for likely
// mistakes.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "grasp/core/solver.h"
#include "support/grasps.h"

namespace grasp {
namespace {

using testing::Case;
using testing::RandomCases;

// The first warning that contains `what`, or nullptr.
const std::string* WarningWith(const SolveSummary& s, const char* what) {
  for (const std::string& w : s.warnings) {
    if (w.find(what) != std::string::npos) return &w;
  }
  return nullptr;
}

// The largest reachable smallest margin: what a refusal reports.
double LargestMargin(const Case& c, SolverOptions o) {
  o.margin_floor = 0.999;
  const SolveSummary s = Solve(c.grasp, c.wrench, o);
  return s.status == Status::kMarginUnreachable ? s.min_margin : 1.0;
}

TEST(RobotAnswers, EveryDefaultAnswerKeepsCoulombsInequalityWithClearance) {
  int answers = 0, lowered = 0;
  for (const Case& c : RandomCases(240, 7)) {
    const SolveSummary s = Solve(c.grasp, c.wrench, SolverOptions());
    if (s.status != Status::kOptimal) {
      EXPECT_TRUE(s.status == Status::kMarginUnreachable || s.status == Status::kInfeasibleWrench)
          << StatusName(s.status) << ": " << s.message << " k " << c.grasp.contacts.size() << " "
          << ContactModelName(c.grasp.contacts[0].model);
      continue;
    }
    ++answers;
    EXPECT_EQ(s.friction_convention, FrictionConvention::kCoulomb);
    for (int i = 0; i < s.forces.rows(); ++i) {
      const Contact& contact = c.grasp.contacts[i];
      const double f3 = s.forces(i, 2);
      const double ft2 = s.forces(i, 0) * s.forces(i, 0) + s.forces(i, 1) * s.forces(i, 1);
      ASSERT_GT(f3, 0.0);
      if (contact.model == ContactModel::kFrictionless) continue;
      EXPECT_LE(std::sqrt(ft2), contact.friction * f3 * (1.0 + 1e-9));
      if (contact.model == ContactModel::kSoftFinger) {
        const double mu = contact.friction, gamma = contact.torsional_friction;
        EXPECT_LE(ft2 / (mu * mu) + s.forces(i, 3) * s.forces(i, 3) / (gamma * gamma),
                  f3 * f3 * (1.0 + 1e-9));
      }
    }
    // Off the cones' edges: the default floor, or half the best with a warning.
    if (WarningWith(s, "default margin floor") == nullptr) {
      EXPECT_GE(s.min_margin, kDefaultMarginFloor - 1e-9);
    } else {
      ++lowered;
      EXPECT_GT(s.min_margin, 0.0);
      EXPECT_NEAR(*s.margin_floor, 0.5 * LargestMargin(c, SolverOptions()), 1e-3);
    }
  }
  EXPECT_GE(answers, 100);
  RecordProperty("lowered_default_floors", lowered);
}

// The same grasp in N and mN, in m and mm.
TEST(RobotAnswers, AnswersDoNotDependOnUnits) {
  int compared = 0;
  for (const FrictionConvention convention :
       {FrictionConvention::kCoulomb, FrictionConvention::kPaper}) {
    for (const Case& c : RandomCases(60, 11)) {
      SolverOptions o;
      o.friction_convention = convention;
      const SolveSummary base = Solve(c.grasp, c.wrench, o);
      if (base.status != Status::kOptimal) continue;
      ++compared;
      const double s = 1000.0;
      // Forces in mN.
      Wrench milli = c.wrench;
      milli.force *= s;
      milli.torque *= s;
      const SolveSummary f = Solve(c.grasp, milli, o);
      ASSERT_EQ(f.status, Status::kOptimal)
          << f.message << " base iterations " << base.iterations << " "
          << InitializerName(base.initial.initializer) << " k " << c.grasp.contacts.size() << " "
          << ContactModelName(c.grasp.contacts[0].model) << " min margin " << base.min_margin;
      EXPECT_LT((f.forces - s * base.forces).norm(), 1e-6 * s * base.forces.norm());
      EXPECT_LT((f.margins - base.margins).cwiseAbs().maxCoeff(), 1e-6);
      // Lengths in mm: positions, torques and the torsional coefficient.
      Case mm = c;
      mm.wrench.torque *= s;
      for (Contact& contact : mm.grasp.contacts) {
        contact.position *= s;
        contact.torsional_friction *= convention == FrictionConvention::kPaper ? s * s : s;
      }
      const SolveSummary l = Solve(mm.grasp, mm.wrench, o);
      ASSERT_EQ(l.status, Status::kOptimal) << l.message;
      ForceMatrix expected = base.forces;
      expected.col(3) *= s;  // torsional moments carry a length
      const double size = std::max(base.forces.leftCols(3).norm(), 1e-300);
      EXPECT_LT((l.forces.leftCols(3) - expected.leftCols(3)).norm(), 1e-6 * size);
      EXPECT_LT((l.forces.col(3) - expected.col(3)).norm(), 1e-6 * s * base.forces.norm());
      EXPECT_LT((l.margins - base.margins).cwiseAbs().maxCoeff(), 1e-6);
    }
  }
  EXPECT_GE(compared, 40);
}

// Floors from 0 to just below the largest reachable margin are all solved,
// to the certificate, in the paper's convention.
// Newton's certificate at every reachable floor, in both conventions. Near
// the largest margin the optimum can lie at forces hundreds of times the
// load, where psi is nearly linear: the path following and the null-space
// step (newton.cc) are what make these converge.
TEST(RobotAnswers, EveryReachableFloorIsSolvedToTheCertificate) {
  int solved = 0;
  for (const FrictionConvention convention :
       {FrictionConvention::kPaper, FrictionConvention::kCoulomb}) {
    SolverOptions base;
    base.friction_convention = convention;
    for (const Case& c : RandomCases(300, convention == FrictionConvention::kPaper ? 23 : 29)) {
      const double best = LargestMargin(c, base);
      if (!(best > 1e-3) || best >= 1.0) continue;
      for (double fraction : {0.0, 0.25, 0.5, 0.75, 0.9, 0.97}) {
        SolverOptions o = base;
        o.margin_floor = fraction * best;
        const SolveSummary s = Solve(c.grasp, c.wrench, o);
        ASSERT_EQ(s.status, Status::kOptimal)
            << "floor " << fraction << " x " << best << ": " << s.message << " k "
            << c.grasp.contacts.size() << " " << ContactModelName(c.grasp.contacts[0].model)
            << " iterations " << s.iterations << " init " << InitializerName(s.initial.initializer);
        EXPECT_GE(s.min_margin, *o.margin_floor - 1e-9);
        ++solved;
      }
      // Just above the reported best is refused with the same best, or (where
      // the search fell short of the best by less than 2e-3) solved.
      SolverOptions o = base;
      o.margin_floor = std::min(0.999, best + 1e-3);
      const SolveSummary s = Solve(c.grasp, c.wrench, o);
      if (s.status == Status::kMarginUnreachable) {
        EXPECT_NEAR(s.min_margin, best, 2e-3);
      } else {
        ASSERT_EQ(s.status, Status::kOptimal) << s.message;
        EXPECT_GE(s.min_margin, *o.margin_floor - 1e-9);
        EXPECT_LT(*o.margin_floor, best + 2e-3);
      }
    }
  }
  EXPECT_GE(solved, 1200);
}

// The quality against an independent bisection: whether the initial values
// alone (phase-I feasibility) reach a margin.
TEST(RobotAnswers, QualityIsTheLargestMarginToOneInTenThousand) {
  int compared = 0, beyond_the_start = 0;
  for (const Case& c : RandomCases(60, 71)) {
    SolverOptions o;
    o.report_quality = true;
    const SolveSummary s = Solve(c.grasp, c.wrench, o);
    if (s.status == Status::kInfeasibleWrench) continue;
    ASSERT_TRUE(s.max_margin.has_value()) << StatusName(s.status);
    EXPECT_NEAR(*s.max_margin, MaxMargin(c.grasp, c.wrench, o), 1e-12);
    if (*s.max_margin <= 0.0) {
      EXPECT_NE(s.status, Status::kOptimal);
      continue;
    }
    double lo = 0.0, hi = 1.0;
    SolverOptions start;
    start.method = Method::kInitialOnly;
    while (hi - lo > 2e-5) {
      start.initial_margin = 0.5 * (lo + hi);
      (Solve(c.grasp, c.wrench, start).status == Status::kOptimal ? lo : hi) =
          *start.initial_margin;
    }
    // Near 1 (frictionless contacts) both searches run out of digits: the
    // cones tightened by 1 / (1 - rho) become needles.
    const double resolution = *s.max_margin < 0.99 ? 1e-4 : 2e-3;
    // No start beats the quality. The start's search can fall short of it
    // where the largest margin needs forces thousands of times the load
    // (the quality's own force is checked in dual_certificate_test.cc).
    EXPECT_GE(*s.max_margin, lo - resolution) << "k " << c.grasp.contacts.size();
    if (*s.max_margin > hi + resolution) ++beyond_the_start;
    ++compared;
  }
  EXPECT_GE(compared, 20);
  EXPECT_LE(beyond_the_start, compared / 5);
}

// With report_quality, the answer and the quality agree where the quality
// has its proof: a refusal states the quality as its largest reachable
// margin, and a default floor out of reach is lowered to half of the
// quality. (Without a proof, and without report_quality, both come from the
// start's own search, a lower bound that can sit a little below.)
TEST(RobotAnswers, RefusalsAndLoweredFloorsStateTheQuality) {
  int refused = 0, refused_exact = 0, lowered = 0, lowered_exact = 0;
  for (const Case& c : RandomCases(600, 83)) {
    SolverOptions o;
    o.report_quality = true;
    const SolveSummary s = Solve(c.grasp, c.wrench, o);
    if (!s.max_margin || *s.max_margin < 1e-3) continue;
    if (s.margin_floor && WarningWith(s, "default margin floor") != nullptr) {
      ++lowered;
      if (*s.margin_floor == 0.5 * *s.max_margin) ++lowered_exact;
      EXPECT_NEAR(*s.margin_floor, 0.5 * *s.max_margin, 1e-3)
          << *WarningWith(s, "default margin floor");
      EXPECT_GE(s.min_margin, *s.margin_floor - 1e-9);
    }
    o.margin_floor = 0.3;
    const SolveSummary floored = Solve(c.grasp, c.wrench, o);
    if (floored.status == Status::kMarginUnreachable) {
      ++refused;
      if (floored.min_margin == *floored.max_margin) ++refused_exact;
      EXPECT_NEAR(floored.min_margin, *floored.max_margin, 1e-3) << floored.message;
      // Stated as the largest reachable margin only where it is the quality.
      if (floored.message.find("largest reachable") != std::string::npos) {
        EXPECT_NE(floored.message.find("(the grasp's quality)"), std::string::npos);
        EXPECT_EQ(floored.min_margin, *floored.max_margin);
      }
    }
  }
  EXPECT_GE(refused, 20);
  EXPECT_GE(refused_exact, refused * 3 / 4);
  EXPECT_GE(lowered, 5);
  EXPECT_GE(lowered_exact, lowered / 2);
}

SolveSummary SolveWithQuality(const Grasp& grasp, const Wrench& wrench) {
  SolverOptions o;
  o.report_quality = true;
  return Solve(grasp, wrench, o);
}

// A solve at `floor` (with or without report_quality) reaches it.
void ExpectTheFloorReached(const Grasp& grasp, const Wrench& wrench, double floor,
                           bool with_quality) {
  SolverOptions o;
  o.margin_floor = floor;
  o.report_quality = with_quality;
  const SolveSummary s = Solve(grasp, wrench, o);
  EXPECT_EQ(s.status, Status::kOptimal) << "floor " << floor << ": " << s.message;
  EXPECT_GE(s.min_margin, floor - 1e-9);
}

// A quality the primal search ended (no proof) sits more than 1e-4 low
// here: a floor 2e-4 above it is reachable, and must not be refused on the
// quality's word (it was, until refusals took the quality only with its
// proof).
TEST(RobotAnswers, AQualityWithoutItsProofRefusesNothing) {
  const Case c = RandomCases(400, 5)[221];
  const SolveSummary s = SolveWithQuality(c.grasp, c.wrench);
  ASSERT_TRUE(s.max_margin.has_value());
  ExpectTheFloorReached(c.grasp, c.wrench, *s.max_margin + 2e-4, /*with_quality=*/true);
  // So that quality cannot say it is certain to 1e-4.
  EXPECT_FALSE(s.max_margin_certified);
}

// A quality that says it is certified to 1e-4 is: a floor 2e-4 above it
// cannot be reached by a solve that searches on its own (without the
// quality, whose proof would refuse it at once). Most are certified.
TEST(RobotAnswers, ACertifiedQualityHasNoForceAboveIt) {
  int certified = 0, checked = 0, with_quality = 0;
  for (const Case& c : RandomCases(400, 5)) {
    const SolveSummary s = SolveWithQuality(c.grasp, c.wrench);
    if (!s.max_margin) continue;
    ++with_quality;
    if (!s.max_margin_certified) continue;
    ++certified;
    if (*s.max_margin <= -1.0 || *s.max_margin + 2e-4 >= 1.0) continue;
    SolverOptions floor;
    floor.margin_floor = *s.max_margin + 2e-4;
    const SolveSummary above = Solve(c.grasp, c.wrench, floor);
    ++checked;
    EXPECT_NE(above.status, Status::kOptimal)
        << "quality " << *s.max_margin << " reached " << above.min_margin;
  }
  EXPECT_GE(checked, 150);  // 175 when written
  EXPECT_GE(certified, with_quality * 95 / 100) << certified << " of " << with_quality;
}

// Soft fingers (mu 0.5, gamma 1 mm) at the given points and inward normals.
Grasp SoftFingers(const std::vector<Eigen::Vector3d>& positions,
                  const std::vector<Eigen::Vector3d>& normals) {
  Grasp grasp;
  for (size_t i = 0; i < positions.size(); ++i) {
    Contact c;
    c.position = positions[i];
    c.normal = normals[i];
    c.friction = 0.5;
    c.torsional_friction = 1.0;
    grasp.contacts.push_back(c);
  }
  return grasp;
}

Wrench FiveNewtonsDown() {
  Wrench load;
  load.force = Eigen::Vector3d(0.0, 0.0, -5.0);
  return load;
}

// Three soft fingers around a cylinder, normals horizontal, the load
// vertical: no force inside the cones holds it (the quality is about -0.83).
// Where the probes at the path's best were undecided, the primal search
// ended the quality; it read 0 (a failed search's placeholder taken for a
// margin), and the refusal then stated 0 as the largest margin. Since the
// first probe starts from the path's dual point it decides here; the
// random case below still ends in the primal search.
TEST(RobotAnswers, ANegativeQualityStaysNegativeWhereTheProbesAreUndecided) {
  {
    const Case c = RandomCases(400, 7)[148];
    const SolveSummary s = SolveWithQuality(c.grasp, c.wrench);
    ASSERT_TRUE(s.max_margin.has_value());
    EXPECT_LT(*s.max_margin, -0.5);
    EXPECT_GT(*s.max_margin, -0.53);
    EXPECT_FALSE(s.max_margin_certified);  // the primal search's, without a proof
    EXPECT_EQ(s.status, Status::kMarginUnreachable);
    EXPECT_EQ(s.message, "no force balancing the wrench lies inside every friction cone");
  }
  const Grasp grasp = SoftFingers({{-20.478481014199524, -14.339868038133046, -19.004121771958708},
                                   {12.77975613971809, -21.486689670801727, -10.582179543326752},
                                   {-24.994537661774178, 0.522577337962977, -38.395690210984064}},
                                  {{0.8191392405679809, 0.5735947215253219, 0.0},
                                   {-0.5111902455887236, 0.8594675868320691, 0.0},
                                   {0.9997815064709671, -0.02090309351851908, 0.0}});
  const SolveSummary s = SolveWithQuality(grasp, FiveNewtonsDown());
  ASSERT_TRUE(s.max_margin.has_value());
  EXPECT_LT(*s.max_margin, -0.8);
  EXPECT_GT(*s.max_margin, -0.84);
  EXPECT_TRUE(s.max_margin_certified);
  EXPECT_EQ(s.status, Status::kMarginUnreachable);
  EXPECT_EQ(s.message, "no force balancing the wrench lies inside every friction cone");
}

// Four soft fingers on a box, three on one face and one on the opposite
// face: they squeeze the object. A floor 2e-4 below the grasp's certified
// quality is reachable (the quality's witness reaches it), but the start's
// own search stopped short of it and its cold probe at the floor was
// undecided: the solve refused it, stating a largest margin below the
// quality of the same grasp. From the path's dual point the probe finds the
// force (rank_candidates.py's candidate 70; 12 such floors of 400).
TEST(RobotAnswers, AFloorJustBelowASqueezingGraspsQualityIsReachable) {
  const Grasp grasp =
      SoftFingers({{-23.983948522352037, 30.0, 15.369462735363236},
                   {34.5055852574461, 30.0, -2.3459509429592202},
                   {-6.412287316654869, 30.0, 6.416557969919051},
                   {-7.356665948818694, -30.0, 4.206039553341125}},
                  {{0.0, -1.0, 0.0}, {0.0, -1.0, 0.0}, {0.0, -1.0, 0.0}, {0.0, 1.0, 0.0}});
  const SolveSummary ranked = SolveWithQuality(grasp, FiveNewtonsDown());
  ASSERT_TRUE(ranked.max_margin.has_value());
  ASSERT_TRUE(ranked.max_margin_certified);
  EXPECT_NEAR(*ranked.max_margin, 0.9198, 1e-4);
  for (const bool with_quality : {false, true}) {
    ExpectTheFloorReached(grasp, FiveNewtonsDown(), *ranked.max_margin - 2e-4, with_quality);
  }
}

// Floors 5e-5 below a certified quality near 1 (random grasps of 8 and 9
// contacts). In the first the start's force lost its margin to the
// projection onto the equilibrium ("max-margin start lost its margin"): a
// probe's force at the floor is the start now. In the second the start's
// own search stays short of the floor; with report_quality the quality's
// witness is the start (without it the floor is still refused, unproved).
TEST(RobotAnswers, AFloorJustBelowAQualityNearOneIsReachable) {
  struct Floor {
    Case c;
    bool with_quality_only;
  };
  for (const Floor& f :
       {Floor{RandomCases(1500, 23)[1136], false}, Floor{RandomCases(1500, 5)[1048], true}}) {
    const SolveSummary ranked = SolveWithQuality(f.c.grasp, f.c.wrench);
    ASSERT_TRUE(ranked.max_margin.has_value());
    ASSERT_TRUE(ranked.max_margin_certified);
    EXPECT_GT(*ranked.max_margin, 0.999);
    for (const bool with_quality : {false, true}) {
      if (f.with_quality_only && !with_quality) continue;
      ExpectTheFloorReached(f.c.grasp, f.c.wrench, *ranked.max_margin - 5e-5, with_quality);
    }
  }
}

// Grasps (from a planner's random boxes and cylinders) whose starts at floor
// 0 lie within ~1e-6 of a cone's edge or a contact's apex, in mm and in m.
// There the 4x4 blocks are indefinite to working precision and a Newton
// system lost its digits with d^T H d <= 0, which was read as a decrement of
// 0: in mm the start came back OPTIMAL after 0 steps at cost 317.9 (the
// optimum, found in m, is 40.12), another at 15 300 N for a 5 N load, a
// third ITERATION_LIMIT at cost 8e8. The answer cannot depend on the unit.
TEST(RobotAnswers, NearTheConesEdgeTheCertificateHoldsInAnyUnit) {
  struct Row {
    double px, py, pz, nx, ny, nz;
    ContactModel model;
  };
  struct Candidate {
    std::vector<Row> rows;
    double friction, torsional_mm;
  };
  const ContactModel soft = ContactModel::kSoftFinger, hard = ContactModel::kHardFinger,
                     bare = ContactModel::kFrictionless;
  const std::vector<Candidate> candidates = {
      {{{1.0186111345170303, 25.733741564337134, 47.69978557122361, 0, -1, 0, soft},
        {41.85843665771755, 4.95974567344178, 19.77517582246275, -1, 0, 0, soft},
        {24.371998854603063, -25.733741564337134, 39.53435651909788, 0, 1, 0, soft},
        {23.10318605025863, -25.733741564337134, 21.283633369536297, 0, 1, 0, soft},
        {-29.132612560844258, -16.738562035311453, 51.55581073701686, 0, 0, -1, soft}},
       0.8101766403995452,
       3.203105814798235},
      {{{-22.055656084017073, -19.492085850939745, 10.098134111440206, 0.7493115371931657,
         0.662217653214723, 0, hard},
        {-28.45954247154379, -7.5131763207873545, -20.596419387707428, 0.966875047195724,
         0.2552501579044892, 0, bare},
        {17.542417605763323, 9.337784207229664, 22.414169024108585, 0, 0, -1, bare},
        {11.998524722185813, 26.878035281767534, 3.1830108852023997, -0.4076338953320203,
         -0.9131454469997884, 0, hard},
        {-19.445323982186967, -22.09689460862384, -21.22182009944518, 0.6606289810109267,
         0.7507125611367276, 0, bare},
        {-22.87583562468245, -18.522675848520215, -18.68531156252986, 0.7771760446033856,
         0.6292832396422429, 0, soft},
        {-6.312817816414262, -6.572479560788038, -22.414169024108585, 0, 0, 1, bare},
        {25.366500493837865, 14.930975480957962, -13.457875474009226, -0.8617930659529472,
         -0.5072600038199533, 0, bare}},
       0.4657126052196966,
       3.039932211259145},
      {{{19.1672000872523, -16.518597088217952, 16.722902608408404, -0.75750477046813,
         0.6528296276349792, 0, bare},
        {-2.6815302890578026, -25.160584338534605, 11.065863553809088, 0.10597645857868541,
         0.994368639000205, 0, soft},
        {24.047419796840522, -7.871925435506222, -34.22547021967353, -0.950375387674465,
         0.31110548452672826, 0, soft},
        {2.256612281154847, 19.62709664865757, -37.97766370875186, 0, 0, 1, soft},
        {-15.239930079494274, 20.198765806845056, 37.33973621886123, 0.6022955718240528,
         -0.7982731638738316, 0, bare},
        {9.246596550168016, -2.4240769434059763, 37.97766370875186, 0, 0, -1, soft},
        {14.497057023539817, -18.01982365688701, 37.97766370875186, 0, 0, -1, bare}},
       0.7141609489529528,
       2.0199966428098426}};
  Wrench w;
  w.force = Eigen::Vector3d(0, 0, -5);
  SolverOptions o;
  o.margin_floor = 0.0;
  for (size_t ci = 0; ci < candidates.size(); ++ci) {
    SolveSummary answers[2];
    for (const int unit : {0, 1}) {  // mm, then m
      const double length = unit == 0 ? 1.0 : 1e-3;
      Grasp g;
      for (const Row& r : candidates[ci].rows) {
        Contact c;
        c.position = length * Eigen::Vector3d(r.px, r.py, r.pz);
        c.normal = Eigen::Vector3d(r.nx, r.ny, r.nz);
        c.model = r.model;
        c.friction = candidates[ci].friction;
        if (r.model == soft) c.torsional_friction = length * candidates[ci].torsional_mm;
        g.contacts.push_back(c);
      }
      answers[unit] = Solve(g, w, o);
      ASSERT_EQ(answers[unit].status, Status::kOptimal)
          << "candidate " << ci << (unit == 0 ? " in mm: " : " in m: ") << answers[unit].message;
    }
    EXPECT_NEAR(answers[0].cost, answers[1].cost, 1e-6 * answers[1].cost) << "candidate " << ci;
    const double largest = answers[1].forces.col(2).maxCoeff();
    EXPECT_LE((answers[0].forces.col(2) - answers[1].forces.col(2)).cwiseAbs().maxCoeff(),
              1e-5 * largest)
        << "candidate " << ci;
  }
}

// The same grasp about another origin, its load's torque moved with it
// (tau + d x f): the default barrier weight scales with the load, whose
// torque is measured about the contacts' centroid, so nothing changes. About
// the origin, a sphere grasp moved 200 mm had its load scale go from 10 to
// 5.6 and a contact's force change by 44 %.
TEST(RobotAnswers, MovingTheOriginChangesNoAnswer) {
  const Eigen::Vector3d d(2.0, -0.5, 0.3);  // objects here are ~1 across
  int compared = 0;
  for (Case c : RandomCases(200, 31)) {
    c.wrench.torque += Eigen::Vector3d(0.3, -0.2, 0.5);
    Case moved = c;
    for (Contact& contact : moved.grasp.contacts) contact.position += d;
    moved.wrench.torque = c.wrench.torque + d.cross(c.wrench.force);
    SolverOptions o;
    o.margin_floor = 0.02;  // (the default floor is found to 1e-4 only)
    const SolveSummary a = Solve(c.grasp, c.wrench, o);
    const SolveSummary b = Solve(moved.grasp, moved.wrench, o);
    ASSERT_EQ(a.status, b.status) << a.message << " | " << b.message;
    if (a.status != Status::kOptimal) continue;
    ++compared;
    EXPECT_NEAR(a.cost, b.cost, 1e-7 * std::abs(a.cost)) << "case " << compared;
    EXPECT_LE((a.forces - b.forces).cwiseAbs().maxCoeff(), 1e-6 * a.forces.cwiseAbs().maxCoeff())
        << "case " << compared;
  }
  EXPECT_GT(compared, 100);
}

// Two frictionless contacts and a soft finger: six force slots, G of rank
// six, so one force balances the load and there is nothing to optimise.
// It came back ITERATION_LIMIT ("Newton system is singular" after 0 steps;
// on a like grasp "Newton converges slowly" at a decrement of 6e-42).
TEST(RobotAnswers, OneBalancingForceIsTheOptimum) {
  const Eigen::Vector3d p[3] = {{-0.0085596625504728, 0.038008948937496345, -0.03757414250947654},
                                {0.007367932371491703, -0.05269950870916233, 0.00991158726015521},
                                {-0.05068398213137679, 0.015895566585161097, -0.01040332282862607}};
  const Eigen::Vector3d n[3] = {{0.15813948102664507, -0.702214067891253, 0.6941810335901165},
                                {-0.13612230559284808, 0.9736216712381682, -0.18311624508896956},
                                {0.9363848847262035, -0.29367006416193453, 0.19220104336714794}};
  Grasp g;
  for (int i = 0; i < 3; ++i) {
    Contact c;
    c.position = p[i];
    c.normal = n[i];
    c.model = i < 2 ? ContactModel::kFrictionless : ContactModel::kSoftFinger;
    c.friction = i < 2 ? 0.75 : 0.3188741902348424;
    c.torsional_friction = 0.005888849941371012;
    g.contacts.push_back(c);
  }
  Wrench w;
  w.force = Eigen::Vector3d(-2.365025691756681, -0.35644044598120944, -1.184983483896597);
  w.torque = Eigen::Vector3d(-0.008104365967829898, -0.026351060217582222, -0.03459758970434294);
  SolverOptions o;
  o.report_quality = true;
  const SolveSummary s = Solve(g, w, o);
  ASSERT_EQ(s.status, Status::kOptimal) << s.message;
  EXPECT_EQ(s.iterations, 0);
  EXPECT_LT(s.equilibrium_residual, 1e-12 * w.force.norm());
  // The one force's own margin is the grasp's quality.
  ASSERT_TRUE(s.max_margin.has_value());
  EXPECT_NEAR(*s.max_margin, s.min_margin, 1e-4);
}

// max_normal_force limits far below the load: the margins are not what
// fails, the limits are. Before, the search's margin above the default
// floor (0.30) was read as the floor "not reached", and the floor was
// "lowered" to 0.15, above the default 0.1, with a warning saying so.
TEST(RobotAnswers, LimitsTooSmallForTheLoadAreNotReadAsAFloorNotReached) {
  Grasp g = testing::PaperGrasp();
  for (Contact& c : g.contacts) c.max_normal_force = 1e-3;
  SolverOptions o;
  o.report_quality = true;
  const SolveSummary s = Solve(g, testing::PaperGravity(), o);
  EXPECT_EQ(s.status, Status::kMarginUnreachable);
  EXPECT_NE(s.message.find("above 0.1 "), std::string::npos) << s.message;
  EXPECT_NE(s.message.find("max_normal_force"), std::string::npos) << s.message;
  for (const std::string& w : s.warnings) EXPECT_EQ(w.find("lowered"), std::string::npos) << w;
  for (const std::string& w : s.warnings) EXPECT_EQ(w.find("half of it"), std::string::npos) << w;
  // No force within the limits balances the load: its margin is none found.
  ASSERT_TRUE(s.max_margin.has_value());
  EXPECT_EQ(*s.max_margin, -1.0);
  EXPECT_EQ(s.min_margin, -1.0);
}

// A start above a contact's max_normal_force but inside its cone is unsafe
// for the limit, and the message says so (it named the friction cone).
TEST(RobotAnswers, AForceAboveItsLimitIsNamedAsSuch) {
  Grasp g = testing::PaperGrasp();
  g.contacts[0].max_normal_force = 1.0;  // the paper's start presses it with 5.498
  SolverOptions o = testing::PaperOptions();
  o.method = Method::kInitialOnly;
  const SolveSummary s = Solve(g, testing::PaperGravity(), o);
  EXPECT_EQ(s.status, Status::kConeViolated);
  EXPECT_NE(s.message.find("contact 0 ends above its max_normal_force (f3 = 5.498 > 1)"),
            std::string::npos)
      << s.message;
}

// A box held by four frictionless contacts and one hard finger: only the
// finger's friction could balance contact 0's push along x, and nothing
// balances the torque about z that pair would make, so every equilibrium
// leaves contact 0 unpressed. Both starts press it with ~1e-31 of the load
// and Newton cannot lift it: the answer is no certificate, and its message
// names the contact instead of a bare "line search stalled".
TEST(RobotAnswers, AContactTheEquilibriumLeavesUnpressedIsNamed) {
  const ContactModel bare = ContactModel::kFrictionless;
  const struct {
    double px, py, pz, nz;
    ContactModel model;
  } rows[] = {
      {24.4418075119844, -41.58620931799579, 17.616454200726153, -1, bare},
      {7.602909941965208, -18.469481138825607, -17.616454200726153, 1, bare},
      {44.4928311664622, -7.232519485519823, -17.616454200726153, 1, bare},
      {45.832837287804956, 29.64813744924387, -17.616454200726153, 1, ContactModel::kHardFinger}};
  Grasp g;
  Contact pushing;
  pushing.position = Eigen::Vector3d(54.979582163912106, -32.56536011460513, 7.68594313439765);
  pushing.normal = Eigen::Vector3d(-1, 0, 0);
  pushing.model = bare;
  g.contacts.push_back(pushing);
  for (const auto& r : rows) {
    Contact c;
    c.position = Eigen::Vector3d(r.px, r.py, r.pz);
    c.normal = Eigen::Vector3d(0, 0, r.nz);
    c.model = r.model;
    c.friction = 0.2913247507011277;
    g.contacts.push_back(c);
  }
  Wrench w;
  w.force = Eigen::Vector3d(0, 0, -5);
  SolverOptions o;
  o.margin_floor = 0.0;
  const SolveSummary s = Solve(g, w, o);
  EXPECT_EQ(s.status, Status::kIterationLimit) << s.message;
  EXPECT_NE(s.message.find("contact 0 is pressed by only"), std::string::npos) << s.message;
  EXPECT_NE(s.message.find("pins its force at 0"), std::string::npos) << s.message;
  EXPECT_LT(s.forces(0, 2), 1e-9 * s.forces.col(2).maxCoeff());
}

// A planner that asks for the quality it was told, less its resolution:
// floors 1e-4 below certified qualities (the tightened cones a sliver that
// thin) reach the certificate. Before Newton's far steps were taken back
// onto G d = 0 (newton.cc), 48 of these 447 ended at ITERATION_LIMIT ("line
// search stalled", "steps stay tiny"): the iterates drifted off the
// equilibrium, and its projection left the cones. Those left keep the floor.
TEST(RobotAnswers, AFloorWithinTheQualitysResolutionIsSolved) {
  int floors = 0, optimal = 0;
  for (const unsigned seed : {5u, 23u}) {
    for (const Case& c : RandomCases(400, seed)) {
      const SolveSummary ranked = SolveWithQuality(c.grasp, c.wrench);
      if (!ranked.max_margin_certified || !(*ranked.max_margin > 1e-3) ||
          *ranked.max_margin >= 1.0) {
        continue;
      }
      SolverOptions o;
      o.margin_floor = *ranked.max_margin - 1e-4;
      const SolveSummary s = Solve(c.grasp, c.wrench, o);
      ++floors;
      if (s.status == Status::kOptimal) ++optimal;
      ASSERT_TRUE(s.ok()) << "floor " << *o.margin_floor << ": " << s.message;
      EXPECT_GE(s.min_margin, *o.margin_floor - 1e-9);
    }
  }
  EXPECT_GE(floors, 400);                 // 447 when written
  EXPECT_GE(optimal, floors * 99 / 100);  // 445 when written, 447 since the global damping
}

// Where the floor needs forces far above the load (here ~1 100 times, 1e-3
// below the quality) some Hessian blocks' curvature falls to ~1e-20 of the
// largest, and every system Newton tried was singular (ITERATION_LIMIT after
// 33 steps) until the last fallback damped all blocks by a share of the
// largest curvature (newton.cc).
TEST(RobotAnswers, AFloorNeedingForcesFarAboveTheLoadIsSolved) {
  const Case c = RandomCases(1500, 2)[94];
  const SolveSummary ranked = SolveWithQuality(c.grasp, c.wrench);
  ASSERT_TRUE(ranked.max_margin_certified);
  ExpectTheFloorReached(c.grasp, c.wrench, *ranked.max_margin - 1e-3, /*with_quality=*/false);
}

// A refusal states the largest reachable margin only with a proof behind
// it. Here the searches end 1e-4 short without one (the quality is not
// certified): the refusal says it found no force, not that none exists.
// (3 of 567 refusals 2e-4 above RandomCases(1500, 23)'s qualities are such;
// should a later search prove this one, pick another.)
TEST(RobotAnswers, ARefusalWithoutAProofSaysSo) {
  const Case c = RandomCases(1500, 23)[50];
  const SolveSummary ranked = SolveWithQuality(c.grasp, c.wrench);
  ASSERT_TRUE(ranked.max_margin.has_value());
  ASSERT_FALSE(ranked.max_margin_certified);
  SolverOptions o;
  o.margin_floor = *ranked.max_margin + 0.05;
  const SolveSummary s = Solve(c.grasp, c.wrench, o);
  EXPECT_EQ(s.status, Status::kMarginUnreachable);
  EXPECT_EQ(s.message.find("largest reachable"), std::string::npos) << s.message;
  EXPECT_NE(s.message.find("was found (nor proved not to exist)"), std::string::npos) << s.message;
  EXPECT_NEAR(s.min_margin, *ranked.max_margin, 1e-3);
}

// An answer that squeezes the object hundreds of times harder than the load
// is warned about (it is the optimum at its floor, but no hand may apply
// it); ordinary answers are not.
TEST(RobotAnswers, AnAnswerThatSqueezesHardIsWarned) {
  const auto squeeze_warning = [](const SolveSummary& s) {
    return WarningWith(s, "times the load");
  };
  // The default floor 0.1 needs 750 times the load on this grasp.
  const Case hard = RandomCases(1500, 23)[1042];
  const SolveSummary s = Solve(hard.grasp, hard.wrench, SolverOptions());
  ASSERT_EQ(s.status, Status::kOptimal) << s.message;
  ASSERT_NE(squeeze_warning(s), nullptr);
  EXPECT_GT(s.forces.col(2).maxCoeff(), 100.0 * hard.wrench.force.norm());
  EXPECT_NE(squeeze_warning(s)->find("the optimum at this margin floor"), std::string::npos);
  EXPECT_NE(squeeze_warning(s)->find("max_normal_force"), std::string::npos);
  const SolveSummary paper = Solve(testing::PaperGrasp(), testing::PaperGravity(), SolverOptions());
  EXPECT_TRUE(paper.warnings.empty());
  // An answer short of the optimum says so: here the initial values and one
  // Newton step squeeze 400 and 270 times the load, the optimum 2.4 times.
  const Case start = RandomCases(1500, 23)[85];
  SolverOptions o;
  o.margin_floor = 0.1;
  EXPECT_EQ(squeeze_warning(Solve(start.grasp, start.wrench, o)), nullptr);
  o.max_iterations = 1;
  const SolveSummary stopped = Solve(start.grasp, start.wrench, o);
  ASSERT_EQ(stopped.status, Status::kIterationLimit);
  ASSERT_NE(squeeze_warning(stopped), nullptr);
  EXPECT_NE(squeeze_warning(stopped)->find("stopped before its optimum"), std::string::npos);
  o.max_iterations = 0;
  o.method = Method::kInitialOnly;
  const SolveSummary initial = Solve(start.grasp, start.wrench, o);
  ASSERT_NE(squeeze_warning(initial), nullptr);
  EXPECT_NE(squeeze_warning(initial)->find("the initial values squeeze"), std::string::npos);
  // Floors 1e-4 below the quality mostly need such forces; every warning
  // names a force over 100 times the load (the load scale is at least
  // |force|).
  int warned = 0, answers = 0;
  for (const Case& c : RandomCases(200, 23)) {
    const SolveSummary ranked = SolveWithQuality(c.grasp, c.wrench);
    if (!ranked.max_margin_certified || !(*ranked.max_margin > 1e-3) || *ranked.max_margin >= 1.0) {
      continue;
    }
    SolverOptions o;
    o.margin_floor = *ranked.max_margin - 1e-4;
    const SolveSummary near = Solve(c.grasp, c.wrench, o);
    if (!near.ok()) continue;
    ++answers;
    if (squeeze_warning(near) == nullptr) continue;
    ++warned;
    EXPECT_GT(near.forces.col(2).maxCoeff(), 100.0 * c.wrench.force.norm());
  }
  EXPECT_GE(warned, answers / 3) << warned << " of " << answers;
}

TEST(RobotAnswers, TheMaxMarginStartIsSizedToTheLoad) {
  int started = 0;
  for (const Case& c : RandomCases(300, 31)) {
    SolverOptions o;
    o.method = Method::kInitialOnly;
    o.initial_margin = 0.05;
    const SolveSummary s = Solve(c.grasp, c.wrench, o);
    if (s.status != Status::kOptimal || s.initial.initializer != Initializer::kMaxMargin) {
      continue;
    }
    ++started;
    EXPECT_LE(s.initial.forces.col(2).sum(), 100.0 * c.wrench.force.norm())
        << "k " << c.grasp.contacts.size();
    EXPECT_GT(s.initial.margins.minCoeff(), 0.05);
  }
  EXPECT_GE(started, 20);
}

TEST(RobotAnswers, ObjectFrameForcesBalanceTheWrench) {
  int checked = 0;
  for (const Case& c : RandomCases(120, 41)) {
    const SolveSummary s = Solve(c.grasp, c.wrench, SolverOptions());
    if (!s.ok()) continue;
    ++checked;
    Eigen::Vector3d force = c.wrench.force, torque = c.wrench.torque;
    double size = c.wrench.force.norm() + c.wrench.torque.norm();
    for (int i = 0; i < s.forces.rows(); ++i) {
      const Eigen::Vector3d f = s.object_forces.row(i).transpose();
      const Eigen::Vector3d m = s.object_moments.row(i).transpose();
      const Eigen::Vector3d r = c.grasp.contacts[i].position;
      force += f;
      torque += r.cross(f) + m;
      size += f.norm() * (1.0 + r.norm()) + m.norm();
      // The frame is right-handed and orthonormal, its normal the input's.
      const FrameAxes& a = s.frames[i];
      EXPECT_NEAR(a.tangent.cross(a.bitangent).dot(a.normal), 1.0, 1e-12);
      EXPECT_NEAR(a.normal.dot(c.grasp.contacts[i].normal.normalized()), 1.0, 1e-12);
    }
    EXPECT_LT(force.norm(), 1e-9 * size);
    EXPECT_LT(torque.norm(), 1e-9 * size);
  }
  EXPECT_GE(checked, 60);
}

TEST(RobotAnswers, OutwardNormalsAreWarned) {
  int flipped = 0;
  for (const Case& c : RandomCases(60, 53)) {
    const SolveSummary inward = Solve(c.grasp, c.wrench, SolverOptions());
    for (const std::string& w : inward.warnings) {
      EXPECT_EQ(w.find("point away"), std::string::npos) << w;
    }
    Grasp out = c.grasp;
    for (Contact& contact : out.contacts) contact.normal = -contact.normal;
    const SolveSummary s = Solve(out, c.wrench, SolverOptions());
    bool warned = false;
    for (const std::string& w : s.warnings) warned |= w.find("point away") != std::string::npos;
    EXPECT_TRUE(warned) << StatusName(s.status);
    ++flipped;
  }
  EXPECT_EQ(flipped, 60);
}

// One normal turned round among inward ones: on the paper's sphere (contact
// 1 flipped) the solve was OPTIMAL at 98 times the load with no warning, the
// flipped finger pulling the surface.
TEST(RobotAnswers, OneNormalTurnedRoundIsWarnedByIndex) {
  Grasp sphere = testing::PaperGrasp();
  for (Contact& c : sphere.contacts) c.tangent.reset(), c.bitangent.reset();
  sphere.contacts[1].normal = -sphere.contacts[1].normal;
  const SolveSummary s = Solve(sphere, testing::PaperGravity(), SolverOptions());
  bool named = false;
  for (const std::string& w : s.warnings) {
    named |= w.find("the normal of contact 1 points away") != std::string::npos;
  }
  EXPECT_TRUE(named) << StatusName(s.status);
  // And on random grasps, whichever contact is flipped.
  int flips = 0, warned = 0;
  for (const Case& c : RandomCases(60, 53)) {
    const int i = flips % static_cast<int>(c.grasp.contacts.size());
    Grasp one = c.grasp;
    one.contacts[i].normal = -one.contacts[i].normal;
    ++flips;
    const SolveSummary r = Solve(one, c.wrench, SolverOptions());
    for (const std::string& w : r.warnings) {
      if (w.find("contact " + std::to_string(i) + " points away") != std::string::npos) ++warned;
    }
  }
  EXPECT_GE(warned, flips * 9 / 10);  // 60 of 60 when written
  // Inward normals on thin convex objects are never warned: measured from
  // the lines' nearest point (far along a pinch's two lines, outside the
  // object) this rule warned 6-13 % of grasps on 3:1 and 10:1 ellipsoids.
  std::mt19937 rng(7);
  std::normal_distribution<double> normal;
  int grasps = 0;
  for (const Eigen::Vector3d axes :
       {Eigen::Vector3d(30, 10, 10), Eigen::Vector3d(100, 10, 10), Eigen::Vector3d(100, 30, 3)}) {
    for (int trial = 0; trial < 100; ++trial) {
      Grasp g;
      const int k = 2 + trial % 5;
      for (int i = 0; i < k; ++i) {
        Eigen::Vector3d u(normal(rng), normal(rng), normal(rng));
        const Eigen::Vector3d p = axes.cwiseProduct(u.normalized());
        Contact c;
        c.position = p;
        c.normal = -p.cwiseQuotient(axes.cwiseProduct(axes)).normalized();  // inward
        c.friction = 0.5;
        c.torsional_friction = 1.0;
        g.contacts.push_back(c);
      }
      SolverOptions o;
      o.method = Method::kInitialOnly;
      const SolveSummary r = Solve(g, testing::PaperGravity(), o);
      ++grasps;
      for (const std::string& w : r.warnings) {
        EXPECT_EQ(w.find("into the object"), std::string::npos)
            << "axes " << axes.transpose() << ": " << w;
      }
    }
  }
  EXPECT_EQ(grasps, 300);
}

TEST(RobotAnswers, AnExplicitFloorIsNeverLowered) {
  // Find a grasp whose largest margin is below the default floor.
  for (const Case& c : RandomCases(300, 61)) {
    const double best = LargestMargin(c, SolverOptions());
    if (!(best > 0.01 && best < kDefaultMarginFloor)) continue;
    SolverOptions o;
    o.margin_floor = kDefaultMarginFloor;
    const SolveSummary asked = Solve(c.grasp, c.wrench, o);
    EXPECT_EQ(asked.status, Status::kMarginUnreachable);
    EXPECT_NE(asked.message.find("largest smallest margin found is"), std::string::npos)
        << asked.message;
    SolverOptions rho_d;
    rho_d.initial_margin = kDefaultMarginFloor;
    EXPECT_EQ(Solve(c.grasp, c.wrench, rho_d).status, Status::kMarginUnreachable);
    const SolveSummary lowered = Solve(c.grasp, c.wrench, SolverOptions());
    ASSERT_EQ(lowered.status, Status::kOptimal) << lowered.message;
    ASSERT_NE(WarningWith(lowered, "default margin floor"), nullptr);
    EXPECT_GE(lowered.min_margin, 0.5 * best - 1e-9);
    return;
  }
  FAIL() << "no grasp with a largest margin below the default floor";
}

TEST(RobotAnswers, AnExplicitZeroFloorIsThePlainOptimum) {
  SolverOptions o = testing::PaperOptions();
  o.margin_floor = 0.0;
  o.initial_margin = 0.2;
  const SolveSummary s = Solve(testing::PaperGrasp(), testing::PaperGravity(), o);
  ASSERT_EQ(s.status, Status::kOptimal);
  EXPECT_NEAR(s.cost, 43.477, 1e-3);
  EXPECT_LT(s.min_margin, 0.01);  // the paper's cost sits on a cone's edge
  o.margin_floor.reset();         // rho_d is then the floor
  EXPECT_GE(Solve(testing::PaperGrasp(), testing::PaperGravity(), o).min_margin, 0.2 - 1e-9);
}

TEST(RobotAnswers, TheLiteralFlowLeavingAConeIsNotAnAnswer) {
  SolverOptions o = testing::PaperOptions();
  o.method = Method::kGradientFlow;
  o.initial_margin = 0.0;
  const SolveSummary s = Solve(testing::PaperGrasp(), testing::PaperGravity(), o);
  EXPECT_EQ(s.status, Status::kConeViolated) << s.message;
  EXPECT_FALSE(s.ok());
  EXPECT_EQ(s.forces.rows(), 4);  // the paper's experiment is still returned
  EXPECT_FALSE(s.violations.empty());
  EXPECT_NE(s.message.find("outside its friction cone"), std::string::npos) << s.message;
}

TEST(RobotAnswers, TheInitialPhaseIsCapped) {
  SolverOptions o = testing::PaperOptions();
  o.epsilon = 1.0001;
  o.delta0 = 1e-300;
  const SolveSummary s = Solve(testing::PaperGrasp(), testing::PaperGravity(), o);
  EXPECT_EQ(s.status, Status::kInitialLimit);
  EXPECT_NE(s.message.find("max_initial_iterations"), std::string::npos) << s.message;
}

TEST(RobotAnswers, AnExceptionInsideIsAnInternalErrorNotTheCallersFault) {
  SolveHooks hooks;
  hooks.on_iteration = [](const IterationEvent&) -> bool { throw std::runtime_error("boom"); };
  const SolveSummary s =
      Solve(testing::PaperGrasp(), testing::PaperGravity(), SolverOptions(), nullptr, hooks);
  EXPECT_EQ(s.status, Status::kInternalError);
  EXPECT_NE(s.message.find("boom"), std::string::npos);
}

}  // namespace
}  // namespace grasp
