#include "convert/conversion.h"

#include <google/protobuf/util/json_util.h>

#include <sstream>

#include "convert/status_table.h"

namespace grasp::convert {
namespace {

Eigen::Vector3d FromVec(const v1::Vec3& v) { return {v.x(), v.y(), v.z()}; }

double OrDefault(double value, double fallback) { return value == 0.0 ? fallback : value; }

ContactModel ModelFromProto(int model) {
  switch (model) {
    case v1::CONTACT_MODEL_UNSPECIFIED:
    case v1::SOFT_FINGER:
      return ContactModel::kSoftFinger;
    case v1::HARD_FINGER:
      return ContactModel::kHardFinger;
    case v1::FRICTIONLESS:
      return ContactModel::kFrictionless;
    default:
      return static_cast<ContactModel>(-1);  // rejected by validation
  }
}

}  // namespace

bool FromProto(const v1::SolveRequest& request, CoreRequest* out, std::string* error) {
  out->grasp.contacts.clear();
  out->grasp.contacts.reserve(request.grasp().contacts_size());
  for (const v1::Contact& c : request.grasp().contacts()) {
    Contact contact;
    contact.position = FromVec(c.position());
    contact.normal = FromVec(c.normal());
    if (c.has_tangent()) contact.tangent = FromVec(c.tangent());
    if (c.has_bitangent()) contact.bitangent = FromVec(c.bitangent());
    contact.model = ModelFromProto(c.model());
    contact.friction = c.friction();
    contact.torsional_friction = c.torsional_friction();
    contact.max_normal_force = c.max_normal_force();
    out->grasp.contacts.push_back(contact);
  }
  out->wrench.force = FromVec(request.wrench().force());
  out->wrench.torque = FromVec(request.wrench().torque());

  const v1::SolveOptions& o = request.options();
  SolverOptions& s = out->options;
  s = SolverOptions();
  switch (o.method()) {
    case v1::METHOD_UNSPECIFIED:
    case v1::NEWTON:
      s.method = Method::kNewton;
      break;
    case v1::GRADIENT_FLOW:
      s.method = Method::kGradientFlow;
      break;
    case v1::INITIAL_ONLY:
      s.method = Method::kInitialOnly;
      break;
    default:
      *error = "options.method is not a known method";
      return false;
  }
  switch (o.friction_convention()) {
    case v1::FRICTION_CONVENTION_UNSPECIFIED:
    case v1::COULOMB:
      s.friction_convention = FrictionConvention::kCoulomb;
      break;
    case v1::PAPER:
      s.friction_convention = FrictionConvention::kPaper;
      break;
    default:
      *error = "options.friction_convention is not a known convention";
      return false;
  }
  if (o.has_initial_margin()) s.initial_margin = o.initial_margin();
  s.epsilon = OrDefault(o.epsilon(), s.epsilon);
  // Zero: the default, a multiple of the load (resolved by the core).
  if (o.delta0() != 0.0) s.delta0 = o.delta0();
  if (o.step() != 0.0) s.step = o.step();
  if (o.barrier_weight() != 0.0) s.barrier_weight = o.barrier_weight();
  s.max_iterations = o.max_iterations();
  s.max_initial_iterations = o.max_initial_iterations();
  s.report_quality = o.report_quality();
  s.force_weight = OrDefault(o.force_weight(), s.force_weight);
  if (o.has_margin_floor()) s.margin_floor = o.margin_floor();
  s.tolerance = OrDefault(o.tolerance(), s.tolerance);
  if (o.trace_every() < 0) {
    *error = "options.trace_every must be >= 0 (0: every iteration)";
    return false;
  }
  for (int i = 0; i < o.contact_weights_size(); ++i) {
    const v1::ContactWeights& w = o.contact_weights(i);
    if (w.force_size() != 4 || w.barrier_size() != 4) {
      std::ostringstream msg;
      msg << "options.contact_weights[" << i << "]: force and barrier need 4 entries each";
      *error = msg.str();
      return false;
    }
    ContactWeights cw;
    for (int j = 0; j < 4; ++j) {
      cw.force[j] = w.force(j);
      cw.barrier[j] = w.barrier(j);
    }
    s.contact_weights.push_back(cw);
  }
  return true;
}

v1::SolveStatus ToProto(Status status) { return RowOf(status).proto; }

v1::ContactForce ToProto(const Eigen::Vector4d& f, double margin) {
  v1::ContactForce c;
  c.set_tangent(f[0]);
  c.set_bitangent(f[1]);
  c.set_normal(f[2]);
  c.set_torsion(f[3]);
  c.set_margin(margin);
  return c;
}

namespace {
void AddForces(const ForceMatrix& forces, const Eigen::VectorXd& margins,
               google::protobuf::RepeatedPtrField<v1::ContactForce>* out) {
  out->Clear();
  for (Eigen::Index i = 0; i < forces.rows(); ++i) {
    *out->Add() =
        ToProto(Eigen::Vector4d(forces.row(i).transpose()), i < margins.size() ? margins[i] : 0.0);
  }
}

v1::Initializer ToProto(Initializer i) {
  switch (i) {
    case Initializer::kPaperIteration:
      return v1::PAPER_ITERATION;
    case Initializer::kMaxMargin:
      return v1::MAX_MARGIN;
    case Initializer::kWarmStart:
      return v1::WARM_START;
    case Initializer::kNone:
      break;
  }
  return v1::INITIALIZER_UNSPECIFIED;
}

void SetVec(const Eigen::Vector3d& v, v1::Vec3* out) {
  out->set_x(v.x());
  out->set_y(v.y());
  out->set_z(v.z());
}
}  // namespace

void ToProto(const SolveSummary& s, v1::SolveResponse* r) {
  r->set_status(ToProto(s.status));
  r->set_message(s.message);
  AddForces(s.forces, s.margins, r->mutable_forces());
  for (int i = 0; i < r->forces_size() && i < s.object_forces.rows(); ++i) {
    SetVec(s.object_forces.row(i).transpose(), r->mutable_forces(i)->mutable_force());
    SetVec(s.object_moments.row(i).transpose(), r->mutable_forces(i)->mutable_moment());
  }
  r->clear_frames();
  for (const FrameAxes& f : s.frames) {
    v1::ContactFrame* pf = r->add_frames();
    SetVec(f.tangent, pf->mutable_tangent());
    SetVec(f.bitangent, pf->mutable_bitangent());
    SetVec(f.normal, pf->mutable_normal());
  }
  r->clear_warnings();
  for (const std::string& w : s.warnings) r->add_warnings(w);
  r->set_friction_convention(s.friction_convention == FrictionConvention::kPaper ? v1::PAPER
                                                                                 : v1::COULOMB);
  if (s.margin_floor) {
    r->set_margin_floor(*s.margin_floor);
  } else {
    r->clear_margin_floor();
  }
  if (s.max_margin) {
    r->mutable_quality()->set_max_margin(*s.max_margin);
    r->mutable_quality()->set_certified(s.max_margin_certified);
  } else {
    r->clear_quality();
  }
  AddForces(s.initial.forces, s.initial.margins, r->mutable_initial()->mutable_forces());
  r->mutable_initial()->set_iterations(s.initial.iterations);
  r->mutable_initial()->set_initializer(ToProto(s.initial.initializer));
  r->set_cost(s.cost);
  r->set_iterations(s.iterations);
  r->set_min_margin(s.min_margin);
  r->set_equilibrium_residual(s.equilibrium_residual);
  r->set_warm_started(s.warm_started);
  r->clear_violations();
  for (const ContactViolation& v : s.violations) {
    v1::Violation* pv = r->add_violations();
    pv->set_contact(v.contact);
    pv->set_first_iteration(v.first_iteration);
    pv->set_last_iteration(v.last_iteration);
    pv->set_count(v.count);
  }
  r->mutable_timings()->set_setup_seconds(s.setup_seconds);
  r->mutable_timings()->set_optimize_seconds(s.optimize_seconds);
  r->mutable_timings()->set_total_seconds(s.total_seconds);
  r->set_newton_decrement(std::isfinite(s.newton_decrement) ? s.newton_decrement : -1.0);
}

void ToProto(const IterationEvent& e, v1::Iteration* it) {
  it->set_phase(e.phase == Phase::kInitial ? v1::INITIAL : v1::OPTIMIZE);
  it->set_index(e.index);
  AddForces(e.forces, e.margins, it->mutable_forces());
  it->set_cost(std::isfinite(e.cost) ? e.cost : 0.0);
  it->set_step(e.step);
}

ForceMatrix ForcesOf(const v1::SolveResponse& response) {
  ForceMatrix f(response.forces_size(), 4);
  for (int i = 0; i < response.forces_size(); ++i) {
    const v1::ContactForce& c = response.forces(i);
    f.row(i) << c.tangent(), c.bitangent(), c.normal(), c.torsion();
  }
  return f;
}

bool ParseJson(const std::string& json, google::protobuf::Message* message, std::string* error) {
  google::protobuf::util::JsonParseOptions options;
  options.ignore_unknown_fields = false;
  const auto status = google::protobuf::util::JsonStringToMessage(json, message, options);
  if (!status.ok()) {
    *error = std::string(status.message());
    return false;
  }
  return true;
}

std::string ToJson(const google::protobuf::Message& message, bool pretty) {
  google::protobuf::util::JsonPrintOptions options;
  options.add_whitespace = pretty;
  options.always_print_primitive_fields = true;
  options.preserve_proto_field_names = false;
  std::string out;
  (void)google::protobuf::util::MessageToJsonString(message, &out, options);
  return out;
}

}  // namespace grasp::convert
