// ik_toolkit._core: the compiled step, bound with nanobind. Python (solvers/compiled.py) feeds it
// the task stack and reads one tuple per step; the pure-Python path stays the reference.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "weighted_step.hpp"

// Results leave as NumPy arrays made with NumPy's C API: nanobind's own export (through the
// buffer protocol) costs about 1 µs per array, more than the step's kinematics.
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <cstring>

namespace nb = nanobind;
using namespace nb::literals;

namespace {

using ConstVector = nb::DRef<const Eigen::VectorXd>;


template <typename Dense>
nb::object to_numpy(const Dense& a, bool matrix) {
  // a: a vector, or a row-major matrix (C order, as NumPy's default)
  npy_intp shape[2] = {static_cast<npy_intp>(a.rows()), static_cast<npy_intp>(a.cols())};
  PyObject* array = PyArray_SimpleNew(matrix ? 2 : 1, shape, NPY_DOUBLE);
  if (!array) throw nb::python_error();
  if (a.size()) std::memcpy(PyArray_DATA(reinterpret_cast<PyArrayObject*>(array)), a.data(), sizeof(double) * a.size());
  return nb::steal(array);
}

nb::tuple step(ikt::WeightedStep& self, ConstVector q, double dt, ConstVector v_prev, bool same_targets) {
  thread_local ikt::StepOutput out;  // its buffers are reused from step to step
  self.step(q, dt, v_prev, same_targets, out);
  return nb::make_tuple(to_numpy(out.q_next, false), to_numpy(out.v, false), static_cast<int>(out.status),
                        to_numpy(out.residual, false), to_numpy(out.jacobian, true), to_numpy(out.H, true),
                        to_numpy(out.c, false), to_numpy(out.lower, false), to_numpy(out.upper, false), out.damping,
                        out.backend_status);
}

int import_numpy() {
  import_array1(-1);
  return 0;
}

}  // namespace

NB_MODULE(_core, m) {
  if (import_numpy() < 0) throw nb::python_error();
  m.doc() = "ik_toolkit's compiled core (Pinocchio C++ from the pin wheel, ProxQP from the proxsuite wheel)";
  m.attr("pinocchio_version") = ikt::pinocchio_version();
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
      .def("set_weights", &ikt::WeightedStep::set_weights)
      .def("set_rate", &ikt::WeightedStep::set_rate)
      .def("set_target", &ikt::WeightedStep::set_target)
      .def("set_offset", &ikt::WeightedStep::set_offset)
      .def("set_posture", &ikt::WeightedStep::set_posture)
      .def("add_joint_limits", &ikt::WeightedStep::add_joint_limits)
      .def("add_velocity_limits", &ikt::WeightedStep::add_velocity_limits)
      .def("add_acceleration_limits", &ikt::WeightedStep::add_acceleration_limits)
      .def("step", &step, "q"_a, "dt"_a, "v_prev"_a, "same_targets"_a,
           "(q_next, v, status, residual, jacobian, H, c, lower, upper, damping, backend_status)")
      .def("reset", &ikt::WeightedStep::reset)
      .def_prop_ro("damping", &ikt::WeightedStep::damping)
      .def_prop_ro("rows", &ikt::WeightedStep::rows);
}
