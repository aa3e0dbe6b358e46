// pdrbf_pin._native: Pinocchio's ABA / RNEA / generalized gravity on batches of rows, with the
// plant integrators (RK4, semi-implicit Euler) of pdrbf_pin.plant, in C++.
//
// The Python facade (pdrbf_pin/plant.py) is the public interface; it validates every argument
// before calling in here. The checks below repeat the essential ones so that a direct call
// cannot read or write out of bounds.
//
// Models come in as the Python `pinocchio.Model` objects of the installed `pin` wheel, through
// its Boost.Python registry (`pinocchio` is imported when this module is). They are copied, so
// later changes to the Python objects are not seen. Build against that wheel's headers and
// libraries, never with -march=native (Eigen's alignment, hence Model's layout, would change),
// and with PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION: `aba`, `rnea` and
// `computeGeneralizedGravity` called with `Eigen::Ref<const VectorXd>` arguments then resolve
// to the explicit instantiations compiled into libpinocchio_default.
//
// Arithmetic: element-wise, in the order written (no FMA contraction: -ffp-contract=off), the
// same operations as the numpy fallback in plant.py, so both give the same bits.
//
// Threads: rows are split in contiguous chunks, one per thread; the thread of chunk i uses
// the object's slot i (slot_count): one pinocchio::Data per distinct model and the scratch
// vectors, shared by every row it evaluates, one after another. Pinocchio's algorithms
// overwrite what they read, and each row's arithmetic is its own, so results depend neither
// on the thread count nor on which rows shared a Data. The GIL is released while rows are
// computed.

// Pinocchio first: its fwd.hpp configures Boost.MPL before any other Boost header is seen.
#include <pinocchio/fwd.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/regressor.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <boost/python/extract.hpp>
#include <boost/version.hpp>
#include <boost/python/handle.hpp>
#include <boost/python/object.hpp>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <exception>
#include <limits>
#include <memory>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <unordered_map>
#include <utility>
#include <vector>

#ifndef PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION
#error "build with -DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION (use libpinocchio_default's code)"
#endif

namespace py = pybind11;
namespace bp = boost::python;

namespace
{

using Model = pinocchio::Model;
using Data = pinocchio::Data;
using Vector = Eigen::VectorXd;
using ConstRef = Eigen::Ref<const Vector>;
using ConstMap = Eigen::Map<const Vector>;

#define PDRBF_STR2(x) #x
#define PDRBF_STR(x) PDRBF_STR2(x)
constexpr const char * kEigenVersion =
  PDRBF_STR(EIGEN_WORLD_VERSION) "." PDRBF_STR(EIGEN_MAJOR_VERSION) "." PDRBF_STR(
    EIGEN_MINOR_VERSION);

// ------------------------------------------------------------------------------ arguments

std::string shape_text(std::initializer_list<py::ssize_t> shape)
{
  std::ostringstream text;
  text << "(";
  std::size_t i = 0;
  for (auto extent : shape)
  {
    text << (i++ ? ", " : "") << extent;
  }
  text << (shape.size() == 1 ? ",)" : ")");
  return text.str();
}

std::string shape_of(const py::array & array)
{
  std::ostringstream text;
  text << "(";
  for (py::ssize_t i = 0; i < array.ndim(); ++i)
  {
    text << (i ? ", " : "") << array.shape(i);
  }
  text << (array.ndim() == 1 ? ",)" : ")");
  return text.str();
}

/// A checked view of a C-contiguous numpy array: its data pointer and byte range.
struct View
{
  const char * name;
  char * data;
  std::size_t bytes;
  bool writable;
};

template<typename T>
View checked(
  const py::array & array,
  const char * name,
  std::initializer_list<py::ssize_t> shape,
  bool writable,
  const char * dtype_name)
{
  bool same_shape = static_cast<std::size_t>(array.ndim()) == shape.size();
  py::ssize_t axis = 0;
  for (auto extent : shape)
  {
    same_shape = same_shape && array.shape(axis++) == extent;
  }
  const bool same_dtype = array.dtype().equal(py::dtype::of<T>());
  const bool contiguous = (array.flags() & py::array::c_style) != 0;
  // A contiguous view at an odd byte offset is read as T*: undefined behaviour.
  const bool aligned = reinterpret_cast<std::uintptr_t>(array.data()) % alignof(T) == 0;
  if (same_shape && same_dtype && contiguous && aligned && (array.writeable() || !writable))
  {
    return View{
      name, static_cast<char *>(const_cast<void *>(array.data())),
      static_cast<std::size_t>(array.nbytes()), writable};
  }
  // The messages follow pdrbf_pin.plant's.
  const std::string expected =
    std::string(name) + ": expected a C-contiguous " + dtype_name + " array of shape "
    + shape_text(shape) + ", got ";
  if (!same_dtype)
  {
    throw py::type_error(
      expected + "dtype " + py::str(array.dtype()).cast<std::string>() + " and shape "
      + shape_of(array));
  }
  if (!same_shape)
  {
    throw py::value_error(expected + "shape " + shape_of(array));
  }
  if (!contiguous)
  {
    throw py::value_error(expected + "a strided view");
  }
  if (!aligned)
  {
    throw py::value_error(expected + "an unaligned array");
  }
  throw py::value_error(std::string(name) + ": expected a writable array, got a read-only one");
}

/// The ndarray passed as `name`; anything else (a list, a scalar) is refused: pybind11 would
/// convert it into a temporary array, freed while the threads still write into it.
py::array ndarray(const py::handle & object, const char * name)
{
  if (!py::isinstance<py::array>(object))
  {
    throw py::type_error(
      std::string(name) + ": expected a numpy.ndarray, got "
      + py::str(py::type::of(object)).cast<std::string>());
  }
  return py::reinterpret_borrow<py::array>(object);
}

View checked_f64(
  const py::array & array,
  const char * name,
  std::initializer_list<py::ssize_t> shape,
  bool writable = false)
{
  return checked<double>(array, name, shape, writable, "float64");
}

/// An array written to must not share memory with any other argument.
void check_no_overlap(std::initializer_list<View> views)
{
  const View * begin = views.begin();
  const std::size_t count = views.size();
  for (std::size_t i = 0; i < count; ++i)
  {
    for (std::size_t j = i + 1; j < count; ++j)
    {
      const View & a = begin[i];
      const View & b = begin[j];
      if ((a.writable || b.writable) && a.bytes && b.bytes && a.data < b.data + b.bytes
          && b.data < a.data + a.bytes)
      {
        throw py::value_error(
          std::string(a.name) + " and " + b.name + " share memory; pass separate arrays");
      }
    }
  }
}

const Model & extract_model(const py::handle & object)
{
  bp::object boxed{bp::handle<>(bp::borrowed(object.ptr()))};
  bp::extract<const Model &> model(boxed);
  if (!model.check())
  {
    throw py::type_error(
      "expected a pinocchio.Model (of Pinocchio " PINOCCHIO_VERSION
      ", the one this extension was built against), got "
      + py::str(py::type::of(object)).cast<std::string>());
  }
  return model();
}

// ------------------------------------------------------------------------------- threads

/// Run body(thread_index, begin, end) on up to `threads` contiguous chunks of [0, rows), the
/// first on the calling thread; rethrow the first error after all chunks are done. A chunk
/// holds at least `min_rows` rows: starting a thread costs tens of µs here, more than a few
/// rows of work (a batch of 64 ran slower on two threads than on one). Which thread takes a
/// row never changes its arithmetic, so results do not depend on the chunking.
/// Least rows per thread: a plant step (4 ABA per sub-step) and a single evaluation.
constexpr std::size_t kStepRowsPerThread = 128;
constexpr std::size_t kEvaluationRowsPerThread = 512;

template<typename Body>
void parallel_rows(std::size_t rows, std::size_t threads, std::size_t min_rows, Body && body)
{
  const std::size_t count =
    std::max<std::size_t>(1, std::min(threads, rows / std::max<std::size_t>(1, min_rows)));
  if (count == 1)
  {
    body(std::size_t(0), std::size_t(0), rows);
    return;
  }
  std::vector<std::exception_ptr> errors(count);
  auto run = [&](std::size_t index, std::size_t begin, std::size_t end) {
    try
    {
      body(index, begin, end);
    }
    catch (...)
    {
      errors[index] = std::current_exception();
    }
  };
  const std::size_t base = rows / count, extra = rows % count;
  std::vector<std::pair<std::size_t, std::size_t>> chunks;
  std::size_t begin = 0;
  for (std::size_t index = 0; index < count; ++index)
  {
    const std::size_t end = begin + base + (index < extra ? 1 : 0);
    chunks.emplace_back(begin, end);
    begin = end;
  }
  std::vector<std::thread> workers;
  workers.reserve(count - 1);
  std::size_t index = 1;
  try
  {
    for (; index < count; ++index)
    {
      workers.emplace_back(run, index, chunks[index].first, chunks[index].second);
    }
  }
  catch (...) // no more threads: the calling thread takes the remaining chunks
  {
    for (; index < count; ++index)
    {
      run(index, chunks[index].first, chunks[index].second);
    }
  }
  run(0, chunks[0].first, chunks[0].second);
  for (auto & worker : workers)
  {
    worker.join();
  }
  for (auto & error : errors)
  {
    if (error)
    {
      std::rethrow_exception(error);
    }
  }
}

std::size_t checked_threads(int threads)
{
  if (threads < 1)
  {
    throw py::value_error("threads: expected a whole number >= 1, got " + std::to_string(threads));
  }
  return static_cast<std::size_t>(threads);
}

/// The slots of an object of `batch` rows and `threads` threads: a slot is the Data and
/// scratch that one thread uses at a time. A call on rows [begin, end) from the thread of
/// chunk `index` (parallel_rows, or the compiled loop's chunks of whole runs: at most
/// min(threads, batch) of them) uses slot `index`, so that no two threads share one.
std::size_t slot_count(std::size_t threads, std::size_t batch)
{
  return std::max<std::size_t>(1, std::min(threads, batch));
}

/// Slot `slot` of `slots`, or an exception for a slot out of range (the compiled loop's
/// call then makes its run's state NaN; it never reads out of bounds).
template <class Slots>
auto & slot_at(Slots & slots, std::int64_t slot)
{
  if (slot < 0 || static_cast<std::size_t>(slot) >= slots.size())
  {
    throw std::out_of_range(
      "slot " + std::to_string(slot) + " of " + std::to_string(slots.size()));
  }
  return slots[static_cast<std::size_t>(slot)];
}

// ----------------------------------------------------------------------------- dynamics

/// The integrators' codes (Integrator.code in pdrbf_pin/integrators.py, the registry).
constexpr int kSemiImplicitEuler = 0;
constexpr int kRk4 = 1;

/// ABA(model, data, q, v, tau) in Pinocchio's default (LOCAL) convention, as pin.aba computes
/// it; the Ref arguments select libpinocchio_default's explicit instantiation.
inline const Vector & aba(
  const Model & model, Data & data, const double * q, const double * v, const double * tau)
{
  const Eigen::Index n = model.nv;
  const ConstMap q_map(q, model.nq), v_map(v, n), tau_map(tau, n);
  return pinocchio::aba(
    model, data, ConstRef(q_map), ConstRef(v_map), ConstRef(tau_map),
    pinocchio::Convention::LOCAL);
}

/// A generated ABA (pdrbf_pin.kernels: the kernel library's `pdrbf_aba_one`): out (n,) =
/// ABA(q, v, tau - b∘v) with the arm's parameter vector p (count,), whose last n entries are
/// the damping b; nonzero on failure.
using GeneratedAba = int (*)(
  const double * q, const double * v, const double * tau, const double * p, double * out);
/// The same library's `pdrbf_kernel_sizes`: its n and count.
using GeneratedSizes = int (*)(long long * n, long long * count);
/// The same library's `pdrbf_rnea_one`: out (n,) = RNEA(q, v, a) + b∘v.
using GeneratedRnea = GeneratedAba;
/// The same library's `pdrbf_gravity_one`: out (n,) = G(q).
using GeneratedGravity = int (*)(const double * q, const double * p, double * out);

/// The (n, count) of the kernel library whose `pdrbf_kernel_sizes` is at `address`, checked
/// against the models' n.
std::size_t generated_count(std::uintptr_t address, py::ssize_t models_n)
{
  long long n = 0, count = 0;
  if (reinterpret_cast<GeneratedSizes>(address)(&n, &count) != 0 || n != models_n || count < n)
  {
    throw py::value_error(
      "kernel: the kernel is for " + std::to_string(n) + " joints, the models have "
      + std::to_string(models_n));
  }
  return static_cast<std::size_t>(count);
}

/// `rows` × `count` finite float64 values of `parameters` (checked: shape, dtype, finite).
std::vector<double> kernel_parameter_rows(
  const py::object & parameters, py::ssize_t rows, std::size_t count)
{
  const View view = checked_f64(
    ndarray(parameters, "kernel_parameters"), "kernel_parameters",
    {rows, static_cast<py::ssize_t>(count)});
  const auto * values = reinterpret_cast<const double *>(view.data);
  const std::size_t size = static_cast<std::size_t>(rows) * count;
  for (std::size_t i = 0; i < size; ++i)
  {
    if (!std::isfinite(values[i]))
    {
      throw py::value_error("kernel_parameters: expected finite values");
    }
  }
  return std::vector<double>(values, values + size);
}

/// One slot's workspace (a slot: what one thread uses at a time, see slot_count): the
/// scratch vectors of a plant step and the Data of each model copy the slot has evaluated.
struct Scratch
{
  Scratch(Eigen::Index n, std::size_t copies)
  : u(n)
  , tau_eff(n)
  , q_stage(n)
  , v2(n)
  , v3(n)
  , v4(n)
  , a1(n)
  , a2(n)
  , a3(n)
  , applied(n)
  , law_tau(n)
  , spring_q(n)
  , jacobian(6, n)
  , generated(n)
  , datas(copies)
  {
  }
  Vector u, tau_eff, q_stage, v2, v3, v4, a1, a2, a3, applied, law_tau;
  // A spring's stage configuration and frame Jacobian: the types of libpinocchio_default's
  // instantiation of computeFrameJacobian.
  Vector spring_q;
  Data::Matrix6x jacobian;
  // The generated kernel's output (Pinocchio's numeric ABA writes into its Data instead).
  Vector generated;
  // Copy c's Data, made on the slot's first numeric evaluation of a row of copy c (the
  // generated kernels need none): Pinocchio's algorithms overwrite what they read, so one
  // Data serves every row of its model, one evaluation after another.
  std::vector<std::unique_ptr<Data>> datas;
};

/// A continuous-time law at one integrator stage (a numba cfunc of
/// pdrbf_pin.engine.compiled): τ (n,) [N·m] and ż (p,) at the stage's state (q, v, z).
/// `stage` = kStageNodes·sub-step + node, the node the index of the stage's time in
/// integrators.STAGE_NODES (t, t + h/2, t + h); `context` is the law's, passed through.
using StageLaw = void (*)(
  void * context, std::int64_t stage, const double * q, const double * v, const double * z,
  double * tau, double * z_rate);

/// The distinct stage times of a step, as fractions of h (integrators.STAGE_NODES).
constexpr int kStageNodes = 3;

/// What drives the joints over a plant step. The torque a discrete law holds (zero-order
/// hold, already through the actuators) ...
struct HeldTorque
{
  static constexpr bool kVaries = false;
  const double * tau;
};

/// ... or a continuous-time law, evaluated at every stage, whose state z (p,) is integrated
/// with the plant's; `work` holds 5p doubles (the stage z and its four slopes).
struct LawAtStages
{
  static constexpr bool kVaries = true;
  StageLaw law;
  void * context;
  double * z;
  std::size_t p;
  double * work;
};

/// Running max of |v|, forced to +inf by a non-finite q or v (as _kernels._speed).
inline double row_speed(const double * q, const double * v, Eigen::Index n)
{
  double speed = 0.0;
  for (Eigen::Index i = 0; i < n; ++i)
  {
    if (!(std::isfinite(q[i]) && std::isfinite(v[i])))
    {
      speed = std::numeric_limits<double>::infinity();
    }
    else
    {
      speed = std::max(speed, std::abs(v[i]));
    }
  }
  return speed;
}

// -------------------------------------------------------------------------------- plants

class PlantBatch
{
public:
  PlantBatch(
    const py::sequence & models,
    const py::object & damping,
    int threads,
    int min_rows,
    const py::object & friction,
    const py::object & effort_limit,
    double friction_velocity,
    const py::object & spring_frames,
    const py::object & spring_anchor,
    const py::object & spring_stiffness,
    const py::object & spring_damping,
    const py::object & spring_steps,
    const py::object & kernel,
    const py::object & kernel_parameters)
  : threads_(checked_threads(threads))
  , step_rows_(min_rows > 0 ? std::size_t(min_rows) : kStepRowsPerThread)
  , evaluation_rows_(min_rows > 0 ? std::size_t(min_rows) : kEvaluationRowsPerThread)
  {
    const std::size_t batch = py::len(models);
    if (batch == 0)
    {
      throw py::value_error("models: expected at least one pinocchio.Model");
    }
    // Each distinct pinocchio.Model's copy and its index among the copies.
    std::unordered_map<const Model *, std::pair<std::shared_ptr<const Model>, std::size_t>> copies;
    // Every item stays alive until all are read, so that no two items share an address
    // (a sequence may make a new pinocchio.Model on each access, freed after it).
    std::vector<py::object> items;
    items.reserve(batch);
    for (std::size_t b = 0; b < batch; ++b)
    {
      // extract_model's reference points into the item, alive until the loop ends.
      items.push_back(models[b]);
      const Model & model = extract_model(items.back());
      if (b == 0)
      {
        n_ = model.nv;
      }
      if (model.nv != n_)
      {
        throw py::value_error(
          "models: every model must have the same nv; model 0 has " + std::to_string(n_)
          + ", model " + std::to_string(b) + " has " + std::to_string(model.nv));
      }
      if (model.nq != model.nv)
      {
        throw py::value_error(
          "models: model " + std::to_string(b) + " has nq = " + std::to_string(model.nq)
          + " != nv = " + std::to_string(model.nv) + "; the plant integrates q += h v");
      }
      // One copy per distinct model: rows of the same pinocchio.Model (a batch of one arm)
      // share it, read-only, and its Data in each slot (data_of).
      auto [copy, added] = copies.try_emplace(&model);
      if (added)
      {
        copy->second = {std::make_shared<const Model>(model), copies.size() - 1};
      }
      models_.push_back(copy->second.first);
      copy_of_.push_back(copy->second.second);
    }
    batch_ = static_cast<py::ssize_t>(batch);
    const View view = checked_f64(ndarray(damping, "damping"), "damping", {batch_, n_});
    const auto * values = reinterpret_cast<const double *>(view.data);
    damping_.assign(values, values + batch * static_cast<std::size_t>(n_));
    const std::size_t size = batch * static_cast<std::size_t>(n_);
    friction_.assign(size, 0.0);
    limit_.assign(size, std::numeric_limits<double>::infinity());
    if (!friction.is_none())
    {
      const View f = checked_f64(ndarray(friction, "friction"), "friction", {batch_, n_});
      const auto * data = reinterpret_cast<const double *>(f.data);
      friction_.assign(data, data + size);
      has_friction_ = std::any_of(friction_.begin(), friction_.end(), [](double x) { return x != 0.0; });
    }
    if (!effort_limit.is_none())
    {
      const View l = checked_f64(ndarray(effort_limit, "effort_limit"), "effort_limit", {batch_, n_});
      const auto * data = reinterpret_cast<const double *>(l.data);
      limit_.assign(data, data + size);
      saturates_ = std::any_of(
        limit_.begin(), limit_.end(), [](double x) { return x != std::numeric_limits<double>::infinity(); });
    }
    if (!(std::isfinite(friction_velocity) && friction_velocity > 0.0))
    {
      throw py::value_error("friction_velocity: expected a finite value > 0");
    }
    friction_velocity_ = friction_velocity;
    read_springs(spring_frames, spring_anchor, spring_stiffness, spring_damping, spring_steps);
    read_kernel(kernel, kernel_parameters);
    // Scratch and Data per slot, not per row: a batch of one arm does not grow with its
    // rows (benchmarks/batch_memory.py).
    const std::size_t slots = slot_count(threads_, batch);
    scratch_.reserve(slots);
    for (std::size_t slot = 0; slot < slots; ++slot)
    {
      scratch_.emplace_back(n_, copies.size());
    }
  }

  py::ssize_t batch() const
  {
    return batch_;
  }
  py::ssize_t n() const
  {
    return n_;
  }
  int threads() const
  {
    return static_cast<int>(threads_);
  }
  /// The slots a caller may name (slot_count).
  py::ssize_t slots() const
  {
    return static_cast<py::ssize_t>(scratch_.size());
  }
  /// Whether the generated ABA (read_kernel) is in use.
  bool generated() const
  {
    return kernel_ != nullptr;
  }

  /// Returns the number of alive rows whose speed exceeds max_speed (non-finite: +inf).
  int step(
    const py::object & q,
    const py::object & v,
    const py::object & tau,
    const py::object & disturbance,
    double h,
    int substeps,
    int integrator,
    const py::object & alive,
    const py::object & speed,
    double max_speed,
    const py::object & applied,
    std::int64_t first_step)
  {
    if (integrator != kSemiImplicitEuler && integrator != kRk4)
    {
      throw py::value_error(
        "integrator: expected the code of pdrbf_pin.integrators (0 or 1), got "
        + std::to_string(integrator));
    }
    const bool rk4 = integrator == kRk4;
    if (!(std::isfinite(h) && h > 0.0))
    {
      throw py::value_error("h: expected a finite step > 0");
    }
    if (substeps < 1)
    {
      throw py::value_error("substeps: expected a whole number >= 1");
    }
    const View qv = checked_f64(ndarray(q, "q"), "q", {batch_, n_}, true);
    const View vv = checked_f64(ndarray(v, "v"), "v", {batch_, n_}, true);
    const View tv = checked_f64(ndarray(tau, "tau"), "tau", {batch_, n_});
    const View av = checked<bool>(ndarray(alive, "alive"), "alive", {batch_}, false, "bool");
    const View sv = checked_f64(ndarray(speed, "speed"), "speed", {batch_}, true);
    View dv{"disturbance", nullptr, 0, false};
    if (!disturbance.is_none())
    {
      dv = checked_f64(
        ndarray(disturbance, "disturbance"), "disturbance", {py::ssize_t(substeps), n_});
    }
    View pv{"applied", nullptr, 0, true};
    if (!applied.is_none())
    {
      pv = checked_f64(ndarray(applied, "applied"), "applied", {batch_, n_}, true);
    }
    check_no_overlap({qv, vv, tv, av, sv, dv, pv});

    double * q_data = reinterpret_cast<double *>(qv.data);
    double * v_data = reinterpret_cast<double *>(vv.data);
    const double * tau_data = reinterpret_cast<const double *>(tv.data);
    const double * dist_data = reinterpret_cast<const double *>(dv.data);
    double * applied_data = reinterpret_cast<double *>(pv.data);
    const auto * alive_data = reinterpret_cast<const std::uint8_t *>(av.data);
    double * speed_data = reinterpret_cast<double *>(sv.data);

    // GIL first, then the object's lock (Data and scratch are the object's): a second Python
    // thread calling in waits on the lock without holding the GIL.
    py::gil_scoped_release release;
    std::lock_guard<std::mutex> lock(mutex_);
    parallel_rows(
      static_cast<std::size_t>(batch_), threads_, step_rows_,
      [&](std::size_t slot, std::size_t begin, std::size_t end) {
        for (std::size_t b = begin; b < end; ++b)
        {
          if (!alive_data[b])
          {
            continue;
          }
          const std::size_t offset = b * static_cast<std::size_t>(n_);
          speed_data[b] = step_one(
            b, static_cast<std::int64_t>(slot), q_data + offset, v_data + offset,
            tau_data + offset, dist_data, h, substeps, rk4,
            applied_data ? applied_data + offset : nullptr, first_step);
        }
      });
    int fast = 0;
    for (py::ssize_t b = 0; b < batch_; ++b)
    {
      fast += (alive_data[b] && speed_data[b] > max_speed) ? 1 : 0;
    }
    return fast;
  }

  /// The actuators of every row: out (B, n) = tau (B, n) clipped to the effort limits
  /// (out may be tau).
  void actuate_rows(const py::object & tau, const py::object & out) const
  {
    const View tv = checked_f64(ndarray(tau, "tau"), "tau", {batch_, n_});
    const View ov = checked_f64(ndarray(out, "out"), "out", {batch_, n_}, true);
    const double * tau_data = reinterpret_cast<const double *>(tv.data);
    double * out_data = reinterpret_cast<double *>(ov.data);
    for (py::ssize_t b = 0; b < batch_; ++b)
    {
      const std::size_t offset = static_cast<std::size_t>(b) * static_cast<std::size_t>(n_);
      actuate(offset, tau_data + offset, out_data + offset);
    }
  }

  void accelerations(
    const py::object & q,
    const py::object & v,
    const py::object & tau,
    const py::object & alive,
    const py::object & out,
    std::int64_t step)
  {
    const View qv = checked_f64(ndarray(q, "q"), "q", {batch_, n_});
    const View vv = checked_f64(ndarray(v, "v"), "v", {batch_, n_});
    const View tv = checked_f64(ndarray(tau, "tau"), "tau", {batch_, n_});
    const View av = checked<bool>(ndarray(alive, "alive"), "alive", {batch_}, false, "bool");
    const View ov = checked_f64(ndarray(out, "out"), "out", {batch_, n_}, true);
    check_no_overlap({qv, vv, tv, av, ov});

    const double * q_data = reinterpret_cast<const double *>(qv.data);
    const double * v_data = reinterpret_cast<const double *>(vv.data);
    const double * tau_data = reinterpret_cast<const double *>(tv.data);
    const auto * alive_data = reinterpret_cast<const std::uint8_t *>(av.data);
    double * out_data = reinterpret_cast<double *>(ov.data);

    py::gil_scoped_release release;
    std::lock_guard<std::mutex> lock(mutex_);
    parallel_rows(
      static_cast<std::size_t>(batch_), threads_, evaluation_rows_,
      [&](std::size_t slot, std::size_t begin, std::size_t end) {
        Scratch & s = scratch_[slot];
        for (std::size_t b = begin; b < end; ++b)
        {
          if (!alive_data[b])
          {
            continue;
          }
          double * tau_eff = s.tau_eff.data();
          const std::size_t offset = b * static_cast<std::size_t>(n_);
          const double * v_row = v_data + offset;
          const double * q_row = q_data + offset;
          effective_torque(offset, tau_data + offset, v_row, tau_eff);
          if (springs_)
          {
            add_springs(b, q_row, v_row, step, tau_eff, s);
          }
          const double * a = acceleration(b, q_row, v_row, tau_eff, s);
          std::copy(a, a + n_, out_data + offset);
        }
      });
  }

  /// Row b: the actuators (the torque clipped to the row's effort limits, written to
  /// `applied` when given), then `substeps` plant steps of q, v (n,) in place with that
  /// torque held plus disturbance (substeps, n) (or none), and the springs (read_springs)
  /// whose window holds the run's sub-step first_step + s. Returns max |v| after the last
  /// sub-step, +inf for a non-finite state. Uses slot `slot`'s Data and scratch (see
  /// slot_count): never two calls on one slot at once; calls on different slots are
  /// independent (any threads, any rows).
  double step_one(
    std::size_t b,
    std::int64_t slot,
    double * q_row,
    double * v_row,
    const double * tau,
    const double * disturbance,
    double h,
    int substeps,
    bool rk4,
    double * applied,
    std::int64_t first_step)
  {
    Scratch & scratch = slot_at(scratch_, slot);
    const std::size_t offset = b * static_cast<std::size_t>(n_);
    const double * torque = tau;
    if (saturates_ || applied)
    {
      double * clipped = applied ? applied : scratch.applied.data();
      actuate(offset, tau, clipped);
      torque = clipped;
    }
    step_row(
      b, q_row, v_row, disturbance, h, substeps, first_step, rk4,
      scratch, HeldTorque{torque});
    return row_speed(q_row, v_row, n_);
  }

  /// Row b under a continuous-time law: `substeps` plant steps of q, v (n,) and the law's
  /// state z (p,) together, the law evaluated (then the actuators applied) at every stage.
  /// Returns as step_one, +inf also for a non-finite z; slot: as for step_one.
  double step_law_one(
    std::size_t b,
    std::int64_t slot,
    double * q_row,
    double * v_row,
    const LawAtStages & law,
    const double * disturbance,
    double h,
    int substeps,
    std::int64_t first_step,
    bool rk4)
  {
    step_row(
      b, q_row, v_row, disturbance, h, substeps, first_step, rk4,
      slot_at(scratch_, slot), law);
    const double speed = row_speed(q_row, v_row, n_);
    for (std::size_t j = 0; j < law.p; ++j)
    {
      if (!std::isfinite(law.z[j]))
      {
        return std::numeric_limits<double>::infinity();
      }
    }
    return speed;
  }

  /// The address of this object, for the compiled loop's calls of pdrbf_plant_step_row.
  std::uintptr_t address() const
  {
    return reinterpret_cast<std::uintptr_t>(this);
  }

  /// Row b's actuators: out (n,) = tau (n,) clipped to the row's effort limits.
  void actuate_one(std::size_t b, const double * tau, double * out) const
  {
    actuate(b * static_cast<std::size_t>(n_), tau, out);
  }

private:
  /// The generated ABA (none when `kernel` is None, the default: Pinocchio's numeric one):
  /// kernel = (address of `pdrbf_aba_one`, address of `pdrbf_kernel_sizes`) of a kernel
  /// library that pdrbf_pin.kernels loaded and keeps loaded; parameters (B, count) float64,
  /// each row's parameter vector with zero damping (the damping is in te already, as for
  /// the numeric ABA; te - 0·v = te).
  void read_kernel(const py::object & kernel, const py::object & parameters)
  {
    if (kernel.is_none())
    {
      if (!parameters.is_none())
      {
        throw py::value_error("kernel_parameters: given without a kernel");
      }
      return;
    }
    const py::tuple addresses = py::cast<py::tuple>(kernel);
    const std::uintptr_t aba_address = addresses.size() == 2 ? addresses[0].cast<std::uintptr_t>() : 0;
    const std::uintptr_t sizes_address = addresses.size() == 2 ? addresses[1].cast<std::uintptr_t>() : 0;
    if (aba_address == 0 || sizes_address == 0)
    {
      throw py::value_error("kernel: expected the addresses of pdrbf_aba_one and pdrbf_kernel_sizes");
    }
    kernel_count_ = generated_count(sizes_address, n_);
    kernel_parameters_ = kernel_parameter_rows(parameters, batch_, kernel_count_);
    kernel_ = reinterpret_cast<GeneratedAba>(aba_address);
  }

  /// q̈ (n,) = ABA(q, v, te) of row b: the generated kernel's (into the slot's scratch s) or
  /// Pinocchio's numeric one (into the slot's Data of the row's model); valid until the
  /// slot's next evaluation.
  const double * acceleration(
    std::size_t b,
    const double * q,
    const double * v,
    const double * te,
    Scratch & s) const
  {
    if (kernel_ == nullptr)
    {
      return aba(*models_[b], data_of(b, s), q, v, te).data();
    }
    double * out = s.generated.data();
    if (kernel_(q, v, te, kernel_parameters_.data() + b * kernel_count_, out) != 0)
    {
      throw std::runtime_error("the generated ABA kernel failed");
    }
    return out;
  }

  /// The spring-dampers on plant frames (none when every argument is None): frames (B, S)
  /// int64, a frame id of each row's model per spring; anchor, stiffness, damping (B, S, 3)
  /// float64: the world point p₀ [m], K [N/m] and D [N·s/m] per world axis; steps (S, 2)
  /// int64: spring s acts on the plant sub-steps j with steps[s][0] <= j < steps[s][1]
  /// (counted from the run's start).
  void read_springs(
    const py::object & frames,
    const py::object & anchor,
    const py::object & stiffness,
    const py::object & damping,
    const py::object & steps)
  {
    const int given = int(!frames.is_none()) + int(!anchor.is_none()) + int(!stiffness.is_none())
                      + int(!damping.is_none()) + int(!steps.is_none());
    if (given == 0)
    {
      return;
    }
    if (given != 5)
    {
      throw py::value_error(
        "spring_frames: give the springs' frames, anchor, stiffness, damping and steps together");
    }
    const py::array frame_array = ndarray(frames, "spring_frames");
    if (frame_array.ndim() != 2 || frame_array.shape(0) != batch_)
    {
      throw py::value_error(
        "spring_frames: expected an int64 array of shape (" + std::to_string(batch_)
        + ", S), got shape " + shape_of(frame_array));
    }
    const py::ssize_t count = frame_array.shape(1);
    const View fv = checked<std::int64_t>(frame_array, "spring_frames", {batch_, count}, false, "int64");
    const View av = checked_f64(ndarray(anchor, "spring_anchor"), "spring_anchor", {batch_, count, 3});
    const View kv =
      checked_f64(ndarray(stiffness, "spring_stiffness"), "spring_stiffness", {batch_, count, 3});
    const View dv =
      checked_f64(ndarray(damping, "spring_damping"), "spring_damping", {batch_, count, 3});
    const View sv =
      checked<std::int64_t>(ndarray(steps, "spring_steps"), "spring_steps", {count, 2}, false, "int64");
    const std::size_t springs = static_cast<std::size_t>(count);
    const std::size_t size = static_cast<std::size_t>(batch_) * springs;
    const auto * ids = reinterpret_cast<const std::int64_t *>(fv.data);
    for (std::size_t b = 0; b < static_cast<std::size_t>(batch_); ++b)
    {
      for (std::size_t k = 0; k < springs; ++k)
      {
        const std::int64_t id = ids[b * springs + k];
        if (id < 0 || id >= static_cast<std::int64_t>(models_[b]->nframes))
        {
          throw py::value_error(
            "spring_frames: frame id " + std::to_string(id) + " of row " + std::to_string(b)
            + " is not a frame of its model (it has " + std::to_string(models_[b]->nframes)
            + ")");
        }
      }
    }
    const auto * anchors = reinterpret_cast<const double *>(av.data);
    const auto * gains = reinterpret_cast<const double *>(kv.data);
    const auto * dampings = reinterpret_cast<const double *>(dv.data);
    for (std::size_t i = 0; i < 3 * size; ++i)
    {
      if (!std::isfinite(anchors[i]))
      {
        throw py::value_error("spring_anchor: expected finite values");
      }
      if (!(std::isfinite(gains[i]) && gains[i] >= 0.0))
      {
        throw py::value_error("spring_stiffness: expected finite values >= 0");
      }
      if (!(std::isfinite(dampings[i]) && dampings[i] >= 0.0))
      {
        throw py::value_error("spring_damping: expected finite values >= 0");
      }
    }
    const auto * windows = reinterpret_cast<const std::int64_t *>(sv.data);
    springs_ = springs;
    spring_frames_.assign(ids, ids + size);
    spring_anchor_.assign(anchors, anchors + 3 * size);
    spring_stiffness_.assign(gains, gains + 3 * size);
    spring_damping_.assign(dampings, dampings + 3 * size);
    spring_steps_.assign(windows, windows + 2 * springs);
  }

  /// te += Σ J_sᵀ F_s over the springs acting on plant sub-step `step`, at the state (q, v)
  /// of row b: F = K ⊙ (p₀ - p(q)) - D ⊙ (J q̇) [N] at the frame's origin in world axes, J
  /// (3, n) the translation rows of the frame's Jacobian in LOCAL_WORLD_ALIGNED
  /// (computeFrameJacobian, which places the frame too: p = oMf.translation). The sums run
  /// in the numpy fallback's order (plant._SpringTorque).
  void add_springs(
    std::size_t b,
    const double * q,
    const double * v,
    std::int64_t step,
    double * te,
    Scratch & s) const
  {
    const Eigen::Index n = n_;
    for (std::size_t k = 0; k < springs_; ++k)
    {
      if (step < spring_steps_[2 * k] || step >= spring_steps_[2 * k + 1])
      {
        continue;
      }
      const std::size_t at = b * springs_ + k;
      const auto frame = static_cast<pinocchio::FrameIndex>(spring_frames_[at]);
      std::copy(q, q + n, s.spring_q.data());
      // computeFrameJacobian writes only the columns of the frame's supporting joints.
      s.jacobian.setZero();
      Data & data = data_of(b, s);
      pinocchio::computeFrameJacobian(
        *models_[b], data, s.spring_q, frame, pinocchio::LOCAL_WORLD_ALIGNED, s.jacobian);
      const auto & position = data.oMf[frame].translation();
      const double * anchor = spring_anchor_.data() + 3 * at;
      const double * gain = spring_stiffness_.data() + 3 * at;
      const double * damping = spring_damping_.data() + 3 * at;
      double force[3];
      for (Eigen::Index i = 0; i < 3; ++i)
      {
        double rate = s.jacobian(i, 0) * v[0];
        for (Eigen::Index j = 1; j < n; ++j)
        {
          rate = rate + s.jacobian(i, j) * v[j];
        }
        force[i] = gain[i] * (anchor[i] - position[i]) - damping[i] * rate;
      }
      for (Eigen::Index j = 0; j < n; ++j)
      {
        te[j] = te[j]
                + (s.jacobian(0, j) * force[0] + s.jacobian(1, j) * force[1]
                   + s.jacobian(2, j) * force[2]);
      }
    }
  }

  /// te = u - b ⊙ v - f ⊙ tanh(v / v_s): the joints' viscous damping and (regularised)
  /// Coulomb friction; the friction term only where f ≠ 0, so a frictionless joint's
  /// arithmetic is exactly u - b v.
  void effective_torque(std::size_t offset, const double * u, const double * v, double * te) const
  {
    const double * damping = damping_.data() + offset;
    for (Eigen::Index i = 0; i < n_; ++i)
    {
      te[i] = u[i] - damping[i] * v[i];
    }
    if (has_friction_)
    {
      const double * friction = friction_.data() + offset;
      for (Eigen::Index i = 0; i < n_; ++i)
      {
        if (friction[i] != 0.0)
        {
          te[i] -= friction[i] * std::tanh(v[i] / friction_velocity_);
        }
      }
    }
  }

  /// The actuators of row offset / n: out = min(max(τ, -τ̄), τ̄) per joint, the one copy of
  /// the saturation (the numpy fallback's aside); out may be tau.
  void actuate(std::size_t offset, const double * tau, double * out) const
  {
    const double * limit = limit_.data() + offset;
    for (Eigen::Index i = 0; i < n_; ++i)
    {
      out[i] = std::min(std::max(tau[i], -limit[i]), limit[i]);
    }
  }

  /// `substeps` plant steps of one row, in place (the arithmetic of integrators.rk4 and
  /// integrators.semi_implicit_euler, in the same order), driven by a held torque or by a
  /// continuous-time law at every stage (then z advances with q, v by the same rule).
  template <class Drive>
  void step_row(
    std::size_t b,
    double * q,
    double * v,
    const double * disturbance,
    double h,
    int substeps,
    std::int64_t first_step,
    bool rk4,
    Scratch & s,
    const Drive & drive) const
  {
    const Eigen::Index n = n_;
    const std::size_t offset = b * static_cast<std::size_t>(n);
    const double half = 0.5 * h;
    const double sixth = h / 6.0;
    double * u = s.u.data();
    double * te = s.tau_eff.data();
    double * qs = s.q_stage.data();
    double * v2 = s.v2.data();
    double * v3 = s.v3.data();
    double * v4 = s.v4.data();
    double * a1 = s.a1.data();
    double * a2 = s.a2.data();
    double * a3 = s.a3.data();
    // The law's state and its slopes (none for a held torque: p = 0).
    std::size_t p = 0;
    double * z = nullptr;
    double * zs = nullptr;
    double * k1 = nullptr;
    double * k2 = nullptr;
    double * k3 = nullptr;
    double * k4 = nullptr;
    if constexpr (Drive::kVaries)
    {
      p = drive.p;
      z = drive.z;
      zs = drive.work;
      k1 = zs + p;
      k2 = k1 + p;
      k3 = k2 + p;
      k4 = k3 + p;
    }
    for (int sub = 0; sub < substeps; ++sub)
    {
      const double * d =
        disturbance ? disturbance + static_cast<std::size_t>(sub) * static_cast<std::size_t>(n) : nullptr;
      // u = the actuated torque + the disturbance at a stage (node: its time), then the
      // effective joint torque te at the stage's velocity vs; a law's ż into z_rate.
      auto input = [&](int node, const double * q_at, const double * vs, const double * z_at, double * z_rate) {
        const double * torque = nullptr;
        if constexpr (Drive::kVaries)
        {
          double * law_tau = s.law_tau.data();
          drive.law(drive.context, std::int64_t(kStageNodes * sub + node), q_at, vs, z_at, law_tau, z_rate);
          if (saturates_)
          {
            actuate(offset, law_tau, law_tau);
          }
          torque = law_tau;
        }
        else
        {
          torque = drive.tau;
        }
        if (Drive::kVaries || node == 0)
        {
          if (d)
          {
            for (Eigen::Index i = 0; i < n; ++i)
            {
              u[i] = torque[i] + d[i];
            }
          }
          else
          {
            std::copy(torque, torque + n, u);
          }
        }
        effective_torque(offset, u, vs, te);
        if (springs_)
        {
          add_springs(b, q_at, vs, first_step + sub, te, s);
        }
      };
      input(0, q, v, z, k1);
      if (!rk4)
      {
        const double * a = acceleration(b, q, v, te, s);
        for (Eigen::Index i = 0; i < n; ++i)
        {
          v[i] += h * a[i];
          q[i] += h * v[i];
        }
        for (std::size_t j = 0; j < p; ++j)
        {
          z[j] += h * k1[j];
        }
        continue;
      }
      {
        const double * a = acceleration(b, q, v, te, s);
        std::copy(a, a + n, a1);
      }
      // Stage of RK4: qs = q + c·dq, vs = v + c·dv, zs = z + c·dz, the input there, then
      // out = ABA(qs, vs, te) and the law's slope z_rate.
      auto stage = [&](
                     double c, int node, const double * dq, const double * dv, const double * dz,
                     double * vs, double * out, double * z_rate) {
        for (Eigen::Index i = 0; i < n; ++i)
        {
          qs[i] = q[i] + c * dq[i];
          vs[i] = v[i] + c * dv[i];
        }
        for (std::size_t j = 0; j < p; ++j)
        {
          zs[j] = z[j] + c * dz[j];
        }
        input(node, qs, vs, zs, z_rate);
        const double * a = acceleration(b, qs, vs, te, s);
        if (out)
        {
          std::copy(a, a + n, out);
        }
        return a;
      };
      stage(half, 1, v, a1, k1, v2, a2, k2);
      stage(half, 1, v2, a2, k2, v3, a3, k3);
      const double * a4 = stage(h, 2, v3, a3, k3, v4, nullptr, k4);
      for (Eigen::Index i = 0; i < n; ++i)
      {
        q[i] += sixth * (v[i] + 2.0 * (v2[i] + v3[i]) + v4[i]);
        v[i] += sixth * (a1[i] + 2.0 * (a2[i] + a3[i]) + a4[i]);
      }
      for (std::size_t j = 0; j < p; ++j)
      {
        z[j] += sixth * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]);
      }
    }
  }

  std::size_t threads_;
  std::size_t step_rows_ = kStepRowsPerThread;
  std::size_t evaluation_rows_ = kEvaluationRowsPerThread;
  py::ssize_t batch_ = 0;
  py::ssize_t n_ = 0;
  /// Row b's model (rows of one source model share one copy) and the index of that copy.
  std::vector<std::shared_ptr<const Model>> models_;
  std::vector<std::size_t> copy_of_;

  /// The Data of row b's model in the slot whose scratch is s, made on the slot's first use
  /// of that model. Safe under the slots' rule: never two calls on one slot at once.
  Data & data_of(std::size_t b, Scratch & s) const
  {
    std::unique_ptr<Data> & data = s.datas[copy_of_[b]];
    if (!data)
    {
      data = std::make_unique<Data>(*models_[b]);
    }
    return *data;
  }
  std::vector<double> damping_;
  std::vector<double> friction_;  // Coulomb friction [N·m]
  std::vector<double> limit_;  // effort limits [N·m] (+inf: none)
  double friction_velocity_ = 1e-2;  // v_s of tanh(v / v_s) [rad/s]
  bool has_friction_ = false;
  bool saturates_ = false;
  // The spring-dampers (read_springs): S per row, row-major (B, S[, 3]); windows (S, 2).
  std::size_t springs_ = 0;
  std::vector<std::int64_t> spring_frames_;
  std::vector<double> spring_anchor_;  // p₀ [m], world
  std::vector<double> spring_stiffness_;  // K [N/m] per world axis
  std::vector<double> spring_damping_;  // D [N·s/m] per world axis
  std::vector<std::int64_t> spring_steps_;  // [first, stop) plant sub-steps
  // The generated ABA (read_kernel; nullptr: Pinocchio's numeric one) and its parameter
  // rows, (B, count) row-major.
  GeneratedAba kernel_ = nullptr;
  std::vector<double> kernel_parameters_;
  std::size_t kernel_count_ = 0;
  /// Per slot (slot_count): mutable, as a cache that the const evaluations fill.
  mutable std::vector<Scratch> scratch_;
  std::mutex mutex_;
};

// ------------------------------------------------------------------------- one model, B rows

class ModelBatch
{
public:
  /// `kernel`: None (Pinocchio's numeric RNEA and generalized gravity) or the addresses of
  /// a kernel library's (`pdrbf_gravity_one`, `pdrbf_rnea_one`, `pdrbf_kernel_sizes`), which
  /// pdrbf_pin.kernels loaded and keeps loaded; `kernel_parameters` then (1, count) float64:
  /// the model's parameter vector with zero damping (this batch's RNEA has none).
  ModelBatch(
    const py::handle & model,
    py::ssize_t batch,
    int threads,
    int min_rows,
    const py::object & kernel,
    const py::object & kernel_parameters)
  : threads_(checked_threads(threads))
  , evaluation_rows_(min_rows > 0 ? std::size_t(min_rows) : kEvaluationRowsPerThread)
  , model_(std::make_unique<Model>(extract_model(model)))
  {
    if (batch < 1)
    {
      throw py::value_error("batch: expected a whole number >= 1, got " + std::to_string(batch));
    }
    batch_ = batch;
    read_kernel(kernel, kernel_parameters);
    // One Data per slot (slot_count), made on the slot's first numeric evaluation (data_of):
    // the generated kernels' G and RNEA need none.
    datas_.resize(slot_count(threads_, static_cast<std::size_t>(batch)));
  }

  /// Whether the generated RNEA and gravity (the constructor's `kernel`) are in use.
  bool generated() const
  {
    return gravity_kernel_ != nullptr;
  }

  py::ssize_t batch() const
  {
    return batch_;
  }
  py::ssize_t n() const
  {
    return model_->nv;
  }
  py::ssize_t nq() const
  {
    return model_->nq;
  }
  int threads() const
  {
    return static_cast<int>(threads_);
  }
  /// The slots a caller may name (slot_count).
  py::ssize_t slots() const
  {
    return static_cast<py::ssize_t>(datas_.size());
  }

  void gravity(const py::object & q, const py::object & out)
  {
    const View qv = checked_f64(ndarray(q, "q"), "q", {batch_, nq()});
    const View ov = checked_f64(ndarray(out, "out"), "out", {batch_, n()}, true);
    check_no_overlap({qv, ov});
    const double * q_data = reinterpret_cast<const double *>(qv.data);
    double * out_data = reinterpret_cast<double *>(ov.data);
    const std::size_t nq_ = static_cast<std::size_t>(nq()), nv = static_cast<std::size_t>(n());

    py::gil_scoped_release release;
    std::lock_guard<std::mutex> lock(mutex_);
    parallel_rows(
      static_cast<std::size_t>(batch_), threads_, evaluation_rows_,
      [&](std::size_t slot, std::size_t begin, std::size_t end) {
        for (std::size_t b = begin; b < end; ++b)
        {
          gravity_one(static_cast<std::int64_t>(slot), q_data + b * nq_, out_data + b * nv);
        }
      });
  }

  void inverse_dynamics(
    const py::object & q, const py::object & v, const py::object & a, const py::object & out)
  {
    state_rows(q, v, a, out, 1, &ModelBatch::inverse_dynamics_one);
  }

  /// out (nv,) = G(q) (nq,) with slot `slot`'s Data: never two calls on one slot at once
  /// (see slot_count). Every row has the same model, so the row does not matter here.
  void gravity_one(std::int64_t slot, const double * q, double * out)
  {
    if (gravity_kernel_ != nullptr)
    {
      if (gravity_kernel_(q, kernel_parameters_.data(), out) != 0)
      {
        throw std::runtime_error("the generated gravity kernel failed");
      }
      return;
    }
    const ConstMap q_row(q, model_->nq);
    const Vector & g =
      pinocchio::computeGeneralizedGravity(*model_, data_of(slot), ConstRef(q_row));
    std::copy(g.data(), g.data() + model_->nv, out);
  }

  /// out (nv,) = RNEA(q, v, a), no damping; slot: as for gravity_one.
  void inverse_dynamics_one(
    std::int64_t slot, const double * q, const double * v, const double * a, double * out)
  {
    if (rnea_kernel_ != nullptr)
    {
      if (rnea_kernel_(q, v, a, kernel_parameters_.data(), out) != 0)
      {
        throw std::runtime_error("the generated RNEA kernel failed");
      }
      return;
    }
    const ConstMap q_row(q, model_->nq), v_row(v, model_->nv), a_row(a, model_->nv);
    const Vector & tau =
      pinocchio::rnea(*model_, data_of(slot), ConstRef(q_row), ConstRef(v_row), ConstRef(a_row));
    std::copy(tau.data(), tau.data() + model_->nv, out);
  }

  /// out (nv, 10·nv), row-major = Pinocchio's joint-torque regressor Y(q, v, a); slot: as
  /// for gravity_one.
  void regressor_one(
    std::int64_t slot, const double * q, const double * v, const double * a, double * out)
  {
    const ConstMap q_row(q, model_->nq), v_row(v, model_->nv), a_row(a, model_->nv);
    const auto & y = pinocchio::computeJointTorqueRegressor(
      *model_, data_of(slot), ConstRef(q_row), ConstRef(v_row), ConstRef(a_row));
    const Eigen::Index rows = y.rows(), columns = y.cols();
    for (Eigen::Index i = 0; i < rows; ++i)
    {
      for (Eigen::Index j = 0; j < columns; ++j)
      {
        out[i * columns + j] = y(i, j);
      }
    }
  }

  void regressor(
    const py::object & q, const py::object & v, const py::object & a, const py::object & out)
  {
    state_rows(q, v, a, out, 10 * n(), &ModelBatch::regressor_one);
  }

  std::uintptr_t address() const
  {
    return reinterpret_cast<std::uintptr_t>(this);
  }

private:
  using RowFunction =
    void (ModelBatch::*)(std::int64_t, const double *, const double *, const double *, double *);

  /// out[b] = one(b, q[b], v[b], a[b]) for every row: q (B, nq), v, a (B, nv), out (B, nv)
  /// or, with `width` > 1, (B, nv, width), all checked first.
  void state_rows(
    const py::object & q,
    const py::object & v,
    const py::object & a,
    const py::object & out,
    py::ssize_t width,
    RowFunction one)
  {
    const View qv = checked_f64(ndarray(q, "q"), "q", {batch_, nq()});
    const View vv = checked_f64(ndarray(v, "v"), "v", {batch_, n()});
    const View av = checked_f64(ndarray(a, "a"), "a", {batch_, n()});
    const View ov = width == 1
                      ? checked_f64(ndarray(out, "out"), "out", {batch_, n()}, true)
                      : checked_f64(ndarray(out, "out"), "out", {batch_, n(), width}, true);
    check_no_overlap({qv, vv, av, ov});
    const double * q_data = reinterpret_cast<const double *>(qv.data);
    const double * v_data = reinterpret_cast<const double *>(vv.data);
    const double * a_data = reinterpret_cast<const double *>(av.data);
    double * out_data = reinterpret_cast<double *>(ov.data);
    const std::size_t nq_ = static_cast<std::size_t>(nq()), nv = static_cast<std::size_t>(n());
    const std::size_t block = nv * static_cast<std::size_t>(width);

    py::gil_scoped_release release;
    std::lock_guard<std::mutex> lock(mutex_);
    parallel_rows(
      static_cast<std::size_t>(batch_), threads_, evaluation_rows_,
      [&](std::size_t slot, std::size_t begin, std::size_t end) {
        for (std::size_t b = begin; b < end; ++b)
        {
          (this->*one)(
            static_cast<std::int64_t>(slot), q_data + b * nq_, v_data + b * nv, a_data + b * nv,
            out_data + b * block);
        }
      });
  }

  void read_kernel(const py::object & kernel, const py::object & parameters)
  {
    if (kernel.is_none())
    {
      if (!parameters.is_none())
      {
        throw py::value_error("kernel_parameters: given without a kernel");
      }
      return;
    }
    if (model_->nq != model_->nv)
    {
      throw py::value_error("kernel: a generated kernel needs nq == nv");
    }
    const py::tuple addresses = py::cast<py::tuple>(kernel);
    std::uintptr_t found[3] = {0, 0, 0};
    for (std::size_t i = 0; i < 3 && addresses.size() == 3; ++i)
    {
      found[i] = addresses[i].cast<std::uintptr_t>();
    }
    if (found[0] == 0 || found[1] == 0 || found[2] == 0)
    {
      throw py::value_error(
        "kernel: expected the addresses of pdrbf_gravity_one, pdrbf_rnea_one and "
        "pdrbf_kernel_sizes");
    }
    kernel_parameters_ = kernel_parameter_rows(parameters, 1, generated_count(found[2], model_->nv));
    gravity_kernel_ = reinterpret_cast<GeneratedGravity>(found[0]);
    rnea_kernel_ = reinterpret_cast<GeneratedRnea>(found[1]);
  }

  std::size_t threads_;
  std::size_t step_rows_ = kStepRowsPerThread;
  std::size_t evaluation_rows_ = kEvaluationRowsPerThread;
  std::unique_ptr<Model> model_;
  py::ssize_t batch_ = 0;
  std::vector<std::unique_ptr<Data>> datas_;  // per slot

  /// Slot `slot`'s Data, made on its first use (never two calls on one slot at once).
  Data & data_of(std::int64_t slot)
  {
    std::unique_ptr<Data> & data = slot_at(datas_, slot);
    if (!data)
    {
      data = std::make_unique<Data>(*model_);
    }
    return *data;
  }
  std::mutex mutex_;
  // The generated gravity and RNEA (read_kernel; nullptr: Pinocchio's numeric ones) and the
  // model's parameter vector, shared by every row.
  GeneratedGravity gravity_kernel_ = nullptr;
  GeneratedRnea rnea_kernel_ = nullptr;
  std::vector<double> kernel_parameters_;
};

// ---------------------------------------------------------------- the compiled loop's entry

// C entry points for the compiled closed loop (pdrbf_pin/engine/compiled.py), which numba
// calls through their addresses (ENTRY_POINTS) with the objects' addresses (`.address`) and
// the calling thread's slot (slot_count: the index of the chunk of runs it owns).
// The Python objects own what the addresses point to and outlive the loop's call. A C++
// exception must not cross into numba's frames: it becomes a NaN state (a diverged run).
extern "C" {

double pdrbf_plant_step_row(
  void * plant,
  std::int64_t row,
  std::int64_t slot,
  double * q,
  double * v,
  const double * tau,
  const double * disturbance,
  double h,
  std::int64_t substeps,
  std::int64_t first_step,
  std::int64_t integrator,
  double * applied) noexcept
{
  auto * batch = static_cast<PlantBatch *>(plant);
  try
  {
    if (integrator != kSemiImplicitEuler && integrator != kRk4)
    {
      throw std::invalid_argument("unknown integrator code");
    }
    return batch->step_one(
      static_cast<std::size_t>(row), slot, q, v, tau, disturbance, h, static_cast<int>(substeps),
      integrator == kRk4, applied, first_step);
  }
  catch (...)
  {
    // The run's state becomes NaN: it is marked "the state is not finite" and stops there.
    std::fill(q, q + batch->n(), std::numeric_limits<double>::quiet_NaN());
    std::fill(v, v + batch->n(), std::numeric_limits<double>::quiet_NaN());
    return std::numeric_limits<double>::infinity();
  }
}

double pdrbf_plant_step_law_row(
  void * plant,
  std::int64_t row,
  std::int64_t slot,
  double * q,
  double * v,
  double * z,
  std::int64_t z_size,
  double * work,
  const double * disturbance,
  double h,
  std::int64_t substeps,
  std::int64_t first_step,
  std::int64_t integrator,
  StageLaw law,
  void * context) noexcept
{
  auto * batch = static_cast<PlantBatch *>(plant);
  try
  {
    if (integrator != kSemiImplicitEuler && integrator != kRk4)
    {
      throw std::invalid_argument("unknown integrator code");
    }
    const LawAtStages drive{law, context, z, static_cast<std::size_t>(z_size), work};
    return batch->step_law_one(
      static_cast<std::size_t>(row), slot, q, v, drive, disturbance, h, static_cast<int>(substeps),
      first_step, integrator == kRk4);
  }
  catch (...)
  {
    std::fill(q, q + batch->n(), std::numeric_limits<double>::quiet_NaN());
    std::fill(v, v + batch->n(), std::numeric_limits<double>::quiet_NaN());
    return std::numeric_limits<double>::infinity();
  }
}

void pdrbf_actuators_row(void * plant, std::int64_t row, const double * tau, double * out) noexcept
{
  static_cast<PlantBatch *>(plant)->actuate_one(static_cast<std::size_t>(row), tau, out);
}

// The nominal model's entry points take a slot, not a row: every row has the same model.
void pdrbf_gravity_slot(void * model, std::int64_t slot, const double * q, double * out) noexcept
{
  try
  {
    static_cast<ModelBatch *>(model)->gravity_one(slot, q, out);
  }
  catch (...)
  {
    std::fill(out, out + static_cast<ModelBatch *>(model)->n(), std::numeric_limits<double>::quiet_NaN());
  }
}

void pdrbf_inverse_dynamics_slot(
  void * model, std::int64_t slot, const double * q, const double * v, const double * a,
  double * out) noexcept
{
  try
  {
    static_cast<ModelBatch *>(model)->inverse_dynamics_one(slot, q, v, a, out);
  }
  catch (...)
  {
    std::fill(out, out + static_cast<ModelBatch *>(model)->n(), std::numeric_limits<double>::quiet_NaN());
  }
}

void pdrbf_regressor_slot(
  void * model, std::int64_t slot, const double * q, const double * v, const double * a,
  double * out) noexcept
{
  auto * batch = static_cast<ModelBatch *>(model);
  try
  {
    batch->regressor_one(slot, q, v, a, out);
  }
  catch (...)
  {
    std::fill(out, out + 10 * batch->n() * batch->n(), std::numeric_limits<double>::quiet_NaN());
  }
}

} // extern "C"

} // namespace

PYBIND11_MODULE(_native, m)
{
  // The Boost.Python converters for pinocchio.Model are registered by the pinocchio module;
  // the build must match the installed one (same Model layout).
  const std::string installed =
    py::module_::import("pinocchio").attr("__version__").cast<std::string>();
  if (installed != PINOCCHIO_VERSION)
  {
    throw py::import_error(
      "pdrbf_pin._native was built against Pinocchio " PINOCCHIO_VERSION
      ", but Pinocchio " + installed + " is installed; reinstall pdrbf-pin");
  }

  m.doc() = "Pinocchio's ABA/RNEA on batches of rows (see pdrbf_pin.plant, the public API).";
  m.attr("PINOCCHIO_VERSION") = PINOCCHIO_VERSION;
  m.attr("EIGEN_VERSION") = kEigenVersion;
  // What the layout of the pinocchio.Model objects read here depends on, recorded at build
  // time (pdrbf_pin.plant compares each with the installed libraries before any use): Eigen's
  // vectorisation (its alignment), Boost's version (the Python converters) and the build's
  // collision support.
  m.attr("EIGEN_SIMD") = Eigen::SimdInstructionSetsInUse();
  m.attr("BOOST_VERSION") = BOOST_VERSION;
#ifdef PINOCCHIO_WITH_COLLISION
  m.attr("WITH_COLLISION") = true;
#else
  m.attr("WITH_COLLISION") = false;
#endif
  py::dict entry_points;
  entry_points["plant_step_row"] = reinterpret_cast<std::uintptr_t>(&pdrbf_plant_step_row);
  entry_points["plant_step_law_row"] = reinterpret_cast<std::uintptr_t>(&pdrbf_plant_step_law_row);
  entry_points["actuators_row"] = reinterpret_cast<std::uintptr_t>(&pdrbf_actuators_row);
  entry_points["gravity_slot"] = reinterpret_cast<std::uintptr_t>(&pdrbf_gravity_slot);
  entry_points["inverse_dynamics_slot"] =
    reinterpret_cast<std::uintptr_t>(&pdrbf_inverse_dynamics_slot);
  entry_points["regressor_slot"] = reinterpret_cast<std::uintptr_t>(&pdrbf_regressor_slot);
  m.attr("ENTRY_POINTS") = entry_points;
  // The stage rows per plant step a continuous-time law's callback is given (its `stage`).
  m.attr("STAGE_NODES") = kStageNodes;

  py::class_<PlantBatch>(m, "PlantBatch")
    .def(
      py::init<
        const py::sequence &, const py::object &, int, int, const py::object &,
        const py::object &, double, const py::object &, const py::object &, const py::object &,
        const py::object &, const py::object &, const py::object &, const py::object &>(),
      py::arg("models"), py::arg("damping"), py::arg("threads") = 1, py::arg("min_rows") = 0,
      py::arg("friction") = py::none(), py::arg("effort_limit") = py::none(),
      py::arg("friction_velocity") = 1e-2, py::arg("spring_frames") = py::none(),
      py::arg("spring_anchor") = py::none(), py::arg("spring_stiffness") = py::none(),
      py::arg("spring_damping") = py::none(), py::arg("spring_steps") = py::none(),
      py::arg("kernel") = py::none(), py::arg("kernel_parameters") = py::none())
    .def_property_readonly("batch", &PlantBatch::batch)
    .def_property_readonly("generated", &PlantBatch::generated)
    .def_property_readonly("n", &PlantBatch::n)
    .def_property_readonly("threads", &PlantBatch::threads)
    .def_property_readonly("slots", &PlantBatch::slots)
    .def_property_readonly("address", &PlantBatch::address)
    .def(
      "step", &PlantBatch::step, py::arg("q"), py::arg("v"), py::arg("tau"),
      py::arg("disturbance"), py::arg("h"), py::arg("substeps"), py::arg("integrator"),
      py::arg("alive"), py::arg("speed"),
      py::arg("max_speed") = std::numeric_limits<double>::infinity(),
      py::arg("applied") = py::none(), py::arg("first_step") = 0)
    .def("actuate", &PlantBatch::actuate_rows, py::arg("tau"), py::arg("out"))
    .def(
      "accelerations", &PlantBatch::accelerations, py::arg("q"), py::arg("v"), py::arg("tau"),
      py::arg("alive"), py::arg("out"), py::arg("step") = 0);

  py::class_<ModelBatch>(m, "ModelBatch")
    .def(
      py::init<
        const py::handle &, py::ssize_t, int, int, const py::object &, const py::object &>(),
      py::arg("model"), py::arg("batch"), py::arg("threads") = 1, py::arg("min_rows") = 0,
      py::arg("kernel") = py::none(), py::arg("kernel_parameters") = py::none())
    .def_property_readonly("batch", &ModelBatch::batch)
    .def_property_readonly("generated", &ModelBatch::generated)
    .def_property_readonly("n", &ModelBatch::n)
    .def_property_readonly("nq", &ModelBatch::nq)
    .def_property_readonly("threads", &ModelBatch::threads)
    .def_property_readonly("slots", &ModelBatch::slots)
    .def_property_readonly("address", &ModelBatch::address)
    .def("gravity", &ModelBatch::gravity, py::arg("q"), py::arg("out"))
    .def(
      "inverse_dynamics", &ModelBatch::inverse_dynamics, py::arg("q"), py::arg("v"),
      py::arg("a"), py::arg("out"))
    .def(
      "regressor", &ModelBatch::regressor, py::arg("q"), py::arg("v"), py::arg("a"),
      py::arg("out"));
}
