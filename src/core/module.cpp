// ik_toolkit._core: the compiled step, bound with nanobind. Python (solvers/compiled.py) feeds it
// the task stack and reads one tuple per step; the pure-Python path stays the reference.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#define IKT_CORE_MODULE  // this file imports NumPy's C API table (numpy_out.hpp)
#include "box_qp.hpp"
#include "numpy_out.hpp"
#include "weighted_step.hpp"

#include <cstring>

namespace nb = nanobind;
using namespace nb::literals;

namespace {

using ConstVector = nb::DRef<const Eigen::VectorXd>;
// A task parameter: a C-contiguous float64 array, taken as it is (never a converted copy: the core
// keeps its address; see WeightedStep::set_weights)
using Array = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;

const double* data(const Array& a, size_t size) {
  if (a.size() != size) throw std::invalid_argument("array of size " + std::to_string(a.size()) + ", expected " + std::to_string(size));
  return a.data();
}


using ikt::to_numpy;

// ik_toolkit.tasks.base.TaskValue (a NamedTuple: a tuple subclass), set by solvers/compiled.py
nb::object task_value_type;

nb::tuple step(ikt::WeightedStep& self, ConstVector q, double dt, ConstVector v_prev, bool same_targets) {
  thread_local ikt::StepOutput out;  // its buffers are reused from step to step
  self.step(q, dt, v_prev, same_targets, out);
  // one TaskValue(residual, jacobian) per task, as Task.compute returns on the Python path
  const std::vector<int>& rows = self.task_rows();
  const int n_tasks = static_cast<int>(rows.size()) - 1;
  nb::list values;
  PyTypeObject* kind = reinterpret_cast<PyTypeObject*>(task_value_type.ptr());
  for (int k = 0; k < n_tasks; ++k) {
    const int a = rows[k], m = rows[k + 1] - rows[k];
    nb::object pair = nb::make_tuple(to_numpy(out.residual.segment(a, m), false),
                                     to_numpy(out.jacobian.middleRows(a, m), true));
    nb::object value = kind ? nb::steal(PyTuple_Type.tp_new(kind, nb::make_tuple(pair).ptr(), nullptr)) : pair;
    if (!value.is_valid()) throw nb::python_error();
    values.append(value);
  }
  return nb::make_tuple(to_numpy(out.q_next, false), to_numpy(out.v, false), static_cast<int>(out.status), values,
                        to_numpy(out.H, true), to_numpy(out.c, false), to_numpy(out.lower, false),
                        to_numpy(out.upper, false), out.damping, out.backend_status);
}

int import_numpy() {
  import_array1(-1);
  return 0;
}

}  // namespace

// The parts of the core bound in their own files (src/core/bind_<part>.cpp): one declaration here
// and one call in NB_MODULE each.
void bind_collision(nb::module_& m);
void bind_dense_qp(nb::module_& m);
void bind_cascade(nb::module_& m);
void bind_lm(nb::module_& m);
void bind_analytic(nb::module_& m);

NB_MODULE(_core, m) {
  if (import_numpy() < 0) throw nb::python_error();
  m.doc() = "ik_toolkit's compiled core (Pinocchio C++ from the pin wheel, ProxQP from the proxsuite wheel)";
  m.attr("pinocchio_version") = ikt::pinocchio_version();
  bind_dense_qp(m);
  bind_lm(m);
  bind_analytic(m);
  m.def(
      "solve_box_qp",
      [](const Eigen::MatrixXd& H, const Eigen::VectorXd& c, const Eigen::VectorXd& lower,
         const Eigen::VectorXd& upper, const std::string& solver, double tolerance) {
        ikt::BoxQP qp(static_cast<int>(c.size()), tolerance, solver);
        Eigen::VectorXd x;
        std::string status;
        const bool ok = qp.solve(H, c, lower, upper, x, status);
        return nb::make_tuple(ok ? to_numpy(x, false) : nb::none(), ok, status);
      },
      "H"_a, "c"_a, "lower"_a, "upper"_a, "solver"_a = "active-set", "tolerance"_a = 1e-9,
      "The step's box QP alone, cold-started: (x or None, solved, status); for tests.");
  m.def("set_task_value_type", [](nb::object kind) { task_value_type = kind; }, "the tuple subclass of step's values");
  nb::class_<ikt::WeightedStep>(m, "WeightedStep",
                                "One weighted differential-IK step (solvers/differential.py) in one call.")
      .def("__init__",
           [](ikt::WeightedStep* self, nb::handle model, const std::vector<int>& q_index,
              const std::vector<int>& v_index, const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
              double damping, const Eigen::VectorXd& damping_unit, bool adapt_damping, double tolerance,
              const std::string& solver) {
             new (self) ikt::WeightedStep(model.ptr(), q_index, v_index, lower, upper, damping, damping_unit,
                                          adapt_damping, tolerance, solver);
           },
           "model"_a, "q_index"_a, "v_index"_a, "lower"_a, "upper"_a, "damping"_a, "damping_unit"_a,
           "adapt_damping"_a, "tolerance"_a, "solver"_a)
      .def("add_task", &ikt::WeightedStep::add_task, "kind"_a, "frame"_a, "dim"_a)
      .def("set_weights", [](ikt::WeightedStep& s, int i, Array w) { s.set_weights(i, data(w, s.task_dim(i))); },
           "task"_a, "weights"_a.noconvert())
      .def("set_rate",
           [](ikt::WeightedStep& s, int i, double gain, std::optional<Array> ff) {
             s.set_rate(i, gain, ff ? data(*ff, s.task_dim(i)) : nullptr);
           },
           "task"_a, "gain"_a, "feedforward"_a.noconvert().none())
      .def("set_target",
           [](ikt::WeightedStep& s, int i, std::optional<Array> p, std::optional<Array> R) {
             s.set_target(i, p ? data(*p, 3) : nullptr, R ? data(*R, 9) : nullptr);
           },
           "task"_a, "p"_a.noconvert().none(), "R"_a.noconvert().none())
      .def("set_offset", [](ikt::WeightedStep& s, int i, Array o) { s.set_offset(i, data(o, 3)); }, "task"_a,
           "offset"_a.noconvert())
      .def("set_posture",
           [](ikt::WeightedStep& s, int i, Array q, const std::vector<int>& index, bool lie, bool all) {
             s.set_posture(i, data(q, s.nq()), index, lie, all);
           },
           "task"_a, "q_target"_a.noconvert(), "index"_a, "lie"_a, "all"_a)
      .def("set_fallback_limits", &ikt::WeightedStep::set_fallback_limits)
      .def("add_joint_limits", &ikt::WeightedStep::add_joint_limits)
      .def("add_velocity_limits", &ikt::WeightedStep::add_velocity_limits)
      .def("add_acceleration_limits", &ikt::WeightedStep::add_acceleration_limits)
      .def("step", &step, "q"_a, "dt"_a, "v_prev"_a, "same_targets"_a,
           "(q_next, v, status, [TaskValue per task], H, c, lower, upper, damping, backend_status)")
      .def("reset", &ikt::WeightedStep::reset)
      .def_prop_ro("damping", &ikt::WeightedStep::damping)
      .def_prop_ro("rows", &ikt::WeightedStep::rows);
  bind_collision(m);
  bind_cascade(m);
}
