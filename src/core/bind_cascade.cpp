// Bindings of the strict cascade's compiled parts (cascade.hpp), used by solvers/cascade/core.py.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/vector.h>

#include "cascade.hpp"
#include "numpy_out.hpp"

namespace nb = nanobind;
using namespace nb::literals;

void bind_cascade(nb::module_& m) {
  using ikt::to_numpy;
  nb::class_<ikt::CascadeStep>(m, "CascadeStep",
                               "The strict cascade's evaluation and projection (solvers/cascade/core.py).")
      .def(nb::init<ikt::WeightedStep&, const std::vector<int>&, const std::vector<int>&, const std::vector<int>&, int,
                    double, double, double>(),
           "stack"_a, "projected"_a, "top_rows"_a, "keep_rows"_a, "iterations"_a, "projection_tol"_a, "chord_rate"_a,
           "qp_tolerance"_a, nb::keep_alive<1, 2>())
      .def(
          "evaluate",
          [](ikt::CascadeStep& s, const Eigen::VectorXd& q, double dt, const Eigen::VectorXd& v_prev) {
            const bool relaxed = s.evaluate(q, dt, v_prev);
            return nb::make_tuple(to_numpy(s.r(), false), to_numpy(s.J(), true), to_numpy(s.e(), false),
                                  to_numpy(s.w(), false), to_numpy(s.lower(), false), to_numpy(s.upper(), false),
                                  relaxed);
          },
          "q"_a, "dt"_a, "v_prev"_a, "(r, J, e, w, lower, upper, relaxed) of the stack at q")
      .def(
          "project",
          [](ikt::CascadeStep& s, const Eigen::VectorXd& q_plain, const Eigen::VectorXd& v, double dt) -> nb::object {
            Eigen::VectorXd q_next;
            const int out = s.project(q_plain, v, dt, q_next);
            if (out < 0) return nb::none();
            return nb::make_tuple(to_numpy(q_next, false), out == 1);
          },
          "q_plain"_a, "v"_a, "dt"_a, "(q_next, corrected) of the projection, or None (the reference's other modes)")
      .def("reset", &ikt::CascadeStep::reset);
}
