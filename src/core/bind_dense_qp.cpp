// Python bindings of the core's general dense QP (dense_qp.hpp), for tests and benchmarks: the
// compiled parts call DenseQP directly.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>

#include "dense_qp.hpp"
#include "numpy_out.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace {

using Matrix = Eigen::MatrixXd;
using Vector = Eigen::VectorXd;

// (x or None, status name, iterations, y, z, z_box); x is None unless solved
nb::tuple solve(ikt::DenseQP& qp, const Matrix& H, const Vector& c, const Matrix& A, const Vector& b, const Matrix& G,
                const Vector& g_lower, const Vector& g_upper, const Vector& lower, const Vector& upper) {
  Vector x;
  ikt::QPStatus status;
  {
    nb::gil_scoped_release release;
    status = qp.solve(H, c, A, b, G, g_lower, g_upper, lower, upper, x);
  }
  nb::object x_out = status == ikt::QPStatus::Solved ? nb::object(ikt::to_numpy(x, false)) : nb::none();
  return nb::make_tuple(x_out, ikt::status_name(status), qp.iterations(), ikt::to_numpy(qp.y(), false),
                        ikt::to_numpy(qp.z(), false), ikt::to_numpy(qp.z_box(), false));
}

}  // namespace

void bind_dense_qp(nb::module_& m) {
  nb::class_<ikt::DenseQP>(m, "DenseQP",
                           "minimise ½xᵀHx + cᵀx s.t. A x = b, g_lower ≤ G x ≤ g_upper, lower ≤ x ≤ upper "
                           "(dual active set, warm-started from the previous solve's working set)")
      .def(nb::init<double, int>(), "tolerance"_a = 1e-9, "max_iterations"_a = 0)
      .def("solve", &solve, "H"_a, "c"_a, "A"_a, "b"_a, "G"_a, "g_lower"_a, "g_upper"_a, "lower"_a, "upper"_a,
           "(x or None, status, iterations, y, z, z_box); KKT: H x + c + Aᵀy + Gᵀz + z_box = 0")
      .def("set_proximal", &ikt::DenseQP::set_proximal, "epsilon"_a)
      .def("reset", &ikt::DenseQP::reset)
      .def_prop_ro("proximal_iterations", &ikt::DenseQP::proximal_iterations);
  m.def(
      "solve_dense_qp",
      [](const Matrix& H, const Vector& c, const Matrix& A, const Vector& b, const Matrix& G, const Vector& g_lower,
         const Vector& g_upper, const Vector& lower, const Vector& upper, double proximal, double tolerance) {
        ikt::DenseQP qp(tolerance);
        qp.set_proximal(proximal);
        return solve(qp, H, c, A, b, G, g_lower, g_upper, lower, upper);
      },
      "H"_a, "c"_a, "A"_a, "b"_a, "G"_a, "g_lower"_a, "g_upper"_a, "lower"_a, "upper"_a, "proximal"_a = 0.0,
      "tolerance"_a = 1e-9, "One dense QP, cold-started: (x or None, status, iterations, y, z, z_box); for tests.");
}
