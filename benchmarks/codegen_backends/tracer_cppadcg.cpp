// The CppADCodeGen counterpart of pdrbf_pin/kernels/tracer.cpp, for the benchmark of
// benchmarks/codegen_backends/run.py: Pinocchio's own ABA, RNEA and generalized gravity taped
// on CppAD::AD<CppAD::cg::CG<double>> (pinocchio/codegen/cppadcg.hpp) for one arm's kinematic
// tree, replayed on CppADCodeGen's CodeHandler and emitted as C by its LanguageC.
//
//   tracer_cppadcg MODEL.txt OUT.c [--no-optimize]
//
// Same input (Pinocchio's text serialisation of the canonical tree,
// pdrbf_pin.kernels.build.canonical_tree) and the same parameter vector p, (13 nb + n,), as
// the CasADi tracer: for each body j = 1..nb its 10 dynamic parameters
// (InertiaTpl::FromDynamicParameters) and its joint-origin translation [m], then the viscous
// damping b. Everything else in the tree is a constant of the generated code.
//
// Generated functions (plain C, arrays of length n unless said; p (13 nb + n,)):
//   void pdrbf_cg_aba(const double *q, const double *v, const double *u, const double *p,
//                     double *y);          y = ABA(q, v, u - b∘v)
//   void pdrbf_cg_rnea(const double *q, const double *v, const double *u, const double *p,
//                      double *y);         y = RNEA(q, v, u) + b∘v
//   void pdrbf_cg_gravity(const double *q, const double *p, double *y);   y = G(q)
//
// CppAD records one tape per function at a nominal point (below); every branch taken on a
// value while taping is frozen into the tape (CppAD's operator overloading, unlike
// casadi::SX, compares the taping values). For the joints of pdrbf-pin's arms (revolute,
// prismatic, fixed merged away) Pinocchio's ABA, RNEA and gravity take no such branch; the
// benchmark checks the result against numeric Pinocchio at 100 random states all the same.
// By default the tape is optimised (CppAD's ADFun::optimize: common subexpressions, dead
// code) before the replay; --no-optimize keeps it as recorded, as Pinocchio's own
// CodeGenBase does.
#include <pinocchio/codegen/cppadcg.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/serialization.hpp>

#include <chrono>
#include <exception>
#include <fstream>
#include <functional>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

namespace
{
using CGD = CppAD::cg::CG<double>;
using ADCG = CppAD::AD<CGD>;
using ADModel = pinocchio::ModelTpl<ADCG>;
using ADData = pinocchio::DataTpl<ADCG>;
using ADVector = Eigen::Matrix<ADCG, Eigen::Dynamic, 1>;

constexpr int kPerBody = 13;  // 10 dynamic parameters + 3 joint-origin translation

// One named input of a generated function: its C name and length.
struct Input
{
  std::string name;
  int size;
};

// The traced computation: (model with p's inertias and translations, data, the inputs'
// segments of x in order, damping b) -> output.
using Body = std::function<ADVector(
  const ADModel &, ADData &, const std::vector<ADVector> &, const ADVector &)>;

struct Generated
{
  std::string source;
  std::size_t tape_variables = 0;
  std::size_t temporaries = 0;
  double seconds = 0.0;
};

// The nominal point of the tape: q = 0, v = u = 0, each body 1 kg with unit principal
// moments at its joint frame, zero translation and damping (any point with no division by
// zero would do: the tape does not depend on it for these algorithms).
std::vector<double> nominal(const std::vector<Input> & inputs, int bodies)
{
  std::vector<double> x;
  for (const Input & input : inputs)
  {
    if (input.name != "p")
    {
      x.insert(x.end(), input.size, 0.0);
      continue;
    }
    for (int j = 0; j < bodies; ++j)
    {
      const double body[kPerBody] = {1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 1.0,
                                     0.0, 0.0, 0.0};
      x.insert(x.end(), body, body + kPerBody);
    }
    x.insert(x.end(), input.size - bodies * kPerBody, 0.0);
  }
  return x;
}

Generated generate(
  const pinocchio::Model & numeric,
  const std::string & name,
  const std::vector<Input> & inputs,
  const Body & body,
  bool optimize)
{
  const auto start = std::chrono::steady_clock::now();
  const int n = numeric.nv;
  const int bodies = numeric.njoints - 1;
  const std::vector<double> point = nominal(inputs, bodies);
  const Eigen::Index total = static_cast<Eigen::Index>(point.size());

  ADVector x(total);
  for (Eigen::Index i = 0; i < total; ++i)
    x[i] = ADCG(CGD(point[i]));
  CppAD::Independent(x);

  std::vector<ADVector> segments;
  ADVector p;
  Eigen::Index offset = 0;
  for (const Input & input : inputs)
  {
    ADVector segment = x.segment(offset, input.size);
    offset += input.size;
    if (input.name == "p")
      p = segment;
    else
      segments.push_back(segment);
  }
  ADModel model = numeric.cast<ADCG>();
  for (int j = 1; j <= bodies; ++j)
  {
    Eigen::Matrix<ADCG, 10, 1> pi = p.segment<10>((j - 1) * kPerBody);
    model.inertias[j] = pinocchio::InertiaTpl<ADCG>::FromDynamicParameters(pi);
    model.jointPlacements[j].translation() = p.segment<3>((j - 1) * kPerBody + 10);
  }
  ADData data(model);
  const ADVector damping = p.tail(n);
  ADVector y = body(model, data, segments, damping);

  CppAD::ADFun<CGD> fun(x, y);
  if (optimize)
    fun.optimize();

  CppAD::cg::CodeHandler<double> handler;
  std::vector<CGD> independent(static_cast<std::size_t>(total));
  handler.makeVariables(independent);
  std::vector<CGD> dependent = fun.Forward(0, independent);

  CppAD::cg::LanguageC<double> language("double");
  language.setParameterPrecision(17);  // the default, digits10 = 15, rounds the constants
  std::vector<std::string> names;
  for (const Input & input : inputs)
    for (int i = 0; i < input.size; ++i)
      names.push_back(input.name + "[" + std::to_string(i) + "]");
  // Temporaries "w" (the default "v" is an input's name here).
  CppAD::cg::LangCCustomVariableNameGenerator<double> naming({}, names, "y", "x", "w");
  std::ostringstream code;
  handler.generateCode(code, language, dependent, naming);
  if (naming.getMaxTemporaryArrayVariableID() != 0 ||
      naming.getMaxTemporarySparseArrayVariableID() != 0)
    throw std::runtime_error("unexpected temporary arrays (atomic functions or loops)");

  const std::size_t temporaries =
    naming.getMaxTemporaryVariableID() + 1 - naming.getMinTemporaryVariableID();
  std::ostringstream out;
  out << "void " << name << "(";
  for (const Input & input : inputs)
    out << "const double *" << input.name << ", ";
  out << "double *y) {\n";
  if (temporaries > 0)
    out << "  double w[" << temporaries << "];\n";
  out << code.str() << "}\n\n";

  Generated result;
  result.source = out.str();
  result.tape_variables = fun.size_var();
  result.temporaries = temporaries;
  result.seconds =
    std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}
}  // namespace

int main(int argc, char ** argv)
{
  if (argc != 3 && !(argc == 4 && std::string(argv[3]) == "--no-optimize"))
  {
    std::cerr << "usage: tracer_cppadcg MODEL.txt OUT.c [--no-optimize]\n";
    return 2;
  }
  const bool optimize = argc == 3;
  try
  {
    pinocchio::Model numeric;
    numeric.loadFromText(argv[1]);
    const int n = numeric.nv;
    const int count = (numeric.njoints - 1) * kPerBody + n;

    const Generated aba = generate(
      numeric, "pdrbf_cg_aba", {{"q", n}, {"v", n}, {"u", n}, {"p", count}},
      [](const ADModel & model, ADData & data, const std::vector<ADVector> & in,
         const ADVector & b) -> ADVector {
        const ADVector friction = b.cwiseProduct(in[1]);
        pinocchio::aba(model, data, in[0], in[1], in[2] - friction, pinocchio::Convention::LOCAL);
        return data.ddq;
      },
      optimize);
    const Generated rnea = generate(
      numeric, "pdrbf_cg_rnea", {{"q", n}, {"v", n}, {"u", n}, {"p", count}},
      [](const ADModel & model, ADData & data, const std::vector<ADVector> & in,
         const ADVector & b) -> ADVector {
        pinocchio::rnea(model, data, in[0], in[1], in[2]);
        return data.tau + b.cwiseProduct(in[1]);
      },
      optimize);
    const Generated gravity = generate(
      numeric, "pdrbf_cg_gravity", {{"q", n}, {"p", count}},
      [](const ADModel & model, ADData & data, const std::vector<ADVector> & in,
         const ADVector &) -> ADVector {
        pinocchio::computeGeneralizedGravity(model, data, in[0]);
        return data.g;
      },
      optimize);

    std::ofstream file(argv[2]);
    file << "/* Generated by benchmarks/codegen_backends/tracer_cppadcg.cpp (CppADCodeGen "
            "LanguageC" << (optimize ? ", optimised tape" : "") << "). */\n"
         << "#include <math.h>\n\n"
         << aba.source << rnea.source << gravity.source;
    file.close();
    if (!file)
      throw std::runtime_error(std::string("cannot write ") + argv[2]);
    std::cout << "n=" << n << " parameters=" << count << " optimize=" << optimize
              << " aba_tape=" << aba.tape_variables << " aba_temporaries=" << aba.temporaries
              << " aba_s=" << aba.seconds << " rnea_tape=" << rnea.tape_variables
              << " rnea_s=" << rnea.seconds << " gravity_tape=" << gravity.tape_variables
              << " gravity_s=" << gravity.seconds << "\n";
    return 0;
  }
  catch (const std::exception & error)
  {
    std::cerr << "tracer_cppadcg: " << error.what() << "\n";
    return 1;
  }
}
