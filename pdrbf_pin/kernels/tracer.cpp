// The tracer of pdrbf_pin.kernels: Pinocchio's own algorithms instantiated on casadi::SX for
// one arm's kinematic tree, emitted as C by casadi::CodeGenerator. Built once per Pinocchio
// and CasADi release (pdrbf_pin/kernels/build.py), run once per tree.
//
//   tracer MODEL.txt OUT.c
//
// MODEL.txt is Pinocchio's text serialisation of the arm's model. The inputs of every
// generated function end with the parameter vector p, (13 nb + n,): for each body j = 1..nb,
// its 10 dynamic parameters (m, m c, I at the joint frame: InertiaTpl::toDynamicParameters)
// and its joint-origin translation [m], then the viscous damping b [N·m·s/rad]. What the
// vector does not hold (joint types, axes, parents, placements' rotations, gravity, armature)
// is traced as constants: the build keys its cache on exactly those (kernels/build.py).
//
// Generated functions (column vectors of length n unless said):
//   pdrbf_aba(q, v, tau, p) -> ddq = ABA(q, v, tau - b∘v)       (ArmModel.forward_dynamics)
//   pdrbf_rnea(q, v, a, p) -> tau = RNEA(q, v, a) + b∘v          (ArmModel.inverse_dynamics)
//   pdrbf_gravity(q, p) -> g = computeGeneralizedGravity(q)       (ArmModel.gravity)
#include <pinocchio/autodiff/casadi.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/serialization.hpp>
#include <casadi/casadi.hpp>

#include <exception>
#include <iostream>
#include <string>

namespace
{
using SX = casadi::SX;
using SymModel = pinocchio::ModelTpl<SX>;
using SymData = pinocchio::DataTpl<SX>;
using SymVector = Eigen::Matrix<SX, Eigen::Dynamic, 1>;

constexpr int kPerBody = 13;  // 10 dynamic parameters + 3 joint-origin translation

SymVector to_eigen(const SX & column)
{
  SymVector out(column.size1());
  for (casadi_int i = 0; i < column.size1(); ++i)
    out[i] = column(i);
  return out;
}

SX to_sx(const SymVector & vector)
{
  SX out = SX::zeros(vector.size());
  for (Eigen::Index i = 0; i < vector.size(); ++i)
    out(i) = vector[i];
  return out;
}
}  // namespace

int main(int argc, char ** argv)
{
  if (argc != 3)
  {
    std::cerr << "usage: tracer MODEL.txt OUT.c\n";
    return 2;
  }
  try
  {
    pinocchio::Model numeric;
    numeric.loadFromText(argv[1]);
    const int n = numeric.nv;
    const int bodies = numeric.njoints - 1;
    const int count = bodies * kPerBody + n;
    SymModel model = numeric.cast<SX>();
    SymData data(model);
    const SX q = SX::sym("q", n), v = SX::sym("v", n), u = SX::sym("u", n);
    const SX p = SX::sym("p", count);
    for (int j = 1; j <= bodies; ++j)
    {
      Eigen::Matrix<SX, 10, 1> pi;
      for (int k = 0; k < 10; ++k)
        pi[k] = p((j - 1) * kPerBody + k);
      model.inertias[j] = pinocchio::InertiaTpl<SX>::FromDynamicParameters(pi);
      for (int k = 0; k < 3; ++k)
        model.jointPlacements[j].translation()[k] = p((j - 1) * kPerBody + 10 + k);
    }
    const SX damping = p(casadi::Slice(bodies * kPerBody, count));
    const SX friction = damping * v;

    pinocchio::aba(
      model, data, to_eigen(q), to_eigen(v), to_eigen(u - friction), pinocchio::Convention::LOCAL);
    const casadi::Function aba("pdrbf_aba", {q, v, u, p}, {to_sx(data.ddq)});
    pinocchio::rnea(model, data, to_eigen(q), to_eigen(v), to_eigen(u));
    const casadi::Function rnea("pdrbf_rnea", {q, v, u, p}, {to_sx(data.tau) + friction});
    pinocchio::computeGeneralizedGravity(model, data, to_eigen(q));
    const casadi::Function gravity("pdrbf_gravity", {q, p}, {to_sx(data.g)});

    const std::string out = argv[2];
    const auto slash = out.find_last_of('/');
    const std::string folder = slash == std::string::npos ? "./" : out.substr(0, slash + 1);
    const std::string name = slash == std::string::npos ? out : out.substr(slash + 1);
    casadi::CodeGenerator generator(
      name, casadi::Dict{{"with_header", false}, {"casadi_int", "long long int"}});
    generator.add(aba);
    generator.add(rnea);
    generator.add(gravity);
    generator.generate(folder);
    std::cout << "n=" << n << " parameters=" << count << " aba_nodes=" << aba.n_nodes()
              << " rnea_nodes=" << rnea.n_nodes() << " gravity_nodes=" << gravity.n_nodes()
              << "\n";
    return 0;
  }
  catch (const std::exception & error)
  {
    std::cerr << "tracer: " << error.what() << "\n";
    return 1;
  }
}
