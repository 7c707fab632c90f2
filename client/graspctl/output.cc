#include "output.h"

#include <cstdio>
#include <string>

namespace graspctl {
namespace {
std::string Fixed(double v, int width = 10, int precision = 4) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%*.*f", width, precision, v);
  return buf;
}

void PrintForces(const google::protobuf::RepeatedPtrField<grasp::v1::ContactForce>& forces,
                 std::ostream& out) {
  out << "  contact   tangent bitangent    normal   torsion    margin\n";
  for (int i = 0; i < forces.size(); ++i) {
    const auto& f = forces[i];
    char idx[16];
    std::snprintf(idx, sizeof idx, "%9d", i);
    out << idx << Fixed(f.tangent()) << Fixed(f.bitangent()) << Fixed(f.normal())
        << Fixed(f.torsion()) << Fixed(f.margin()) << "\n";
  }
}
}  // namespace

void PrintTable(const grasp::v1::SolveResponse& r, std::ostream& out) {
  out << "status: " << grasp::v1::SolveStatus_Name(r.status());
  if (!r.message().empty()) out << " (" << r.message() << ")";
  out << "\n";
  if (r.forces_size() == 0) return;
  out << "friction convention:  " << grasp::v1::FrictionConvention_Name(r.friction_convention())
      << (r.friction_convention() == grasp::v1::PAPER ? " (eq. 1: |f_t|^2 <= mu f3^2)"
                                                      : " (|f_t| <= mu f3)")
      << "\n";
  out << "margin floor:         "
      << (r.has_margin_floor() ? Fixed(r.margin_floor(), 0, 4) : std::string("none")) << "\n";
  out << "initial values: " << r.initial().iterations() << " iterations, "
      << grasp::v1::Initializer_Name(r.initial().initializer())
      << (r.warm_started() ? " (warm start)" : "") << "\n";
  PrintForces(r.initial().forces(), out);
  out << "optimised forces: " << r.iterations() << " iterations\n";
  PrintForces(r.forces(), out);
  out << "cost psi:             " << Fixed(r.cost(), 0, 6) << "\n";
  out << "min margin:           " << Fixed(r.min_margin(), 0, 6) << "\n";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.3e", r.equilibrium_residual());
  out << "equilibrium residual: " << buf << "\n";
  std::snprintf(buf, sizeof buf, "%.1f us", 1e6 * r.timings().total_seconds());
  out << "solve time:           " << buf << "\n";
  for (const auto& v : r.violations()) {
    out << "detector failed at contact " << v.contact() << ": iterations " << v.first_iteration()
        << ".." << v.last_iteration() << " (" << v.count() << " times)\n";
  }
}

void PrintIterationLine(const grasp::v1::Iteration& it, std::ostream& out) {
  out << (it.phase() == grasp::v1::INITIAL ? "initial " : "optimize") << " " << it.index()
      << "  f3=[";
  for (int i = 0; i < it.forces_size(); ++i) {
    out << (i ? " " : "") << Fixed(it.forces(i).normal(), 0, 4);
  }
  out << "]  rho=[";
  for (int i = 0; i < it.forces_size(); ++i) {
    out << (i ? " " : "") << Fixed(it.forces(i).margin(), 0, 4);
  }
  out << "]  cost=" << Fixed(it.cost(), 0, 4) << "\n";
}

}  // namespace graspctl
