// ik_toolkit._core.BranchSelect: the closed-form IK's branch selection (analytic.hpp), for
// ik_toolkit/global_ik/analytic.py (AnalyticIK.candidates).
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/vector.h>

#include "analytic.hpp"
#include "numpy_out.hpp"

#include <stdexcept>
#include <string>

namespace nb = nanobind;
using namespace nb::literals;

namespace {

// EAIK's Q ((rows, n), Fortran order as pybind11 hands out Eigen matrices), its is_LS flags and a
// 4 x 4 target, taken with their strides as they come (no converted copies).
using Matrix = nb::ndarray<const double, nb::ndim<2>, nb::device::cpu>;
using Flags = nb::ndarray<const bool, nb::ndim<1>, nb::device::cpu>;

nb::tuple select_branches(ikt::BranchSelect& self, Matrix Q, Flags least_squares, nb::DRef<const Eigen::VectorXd> ref_angles,
                 nb::DRef<const Eigen::VectorXd> reference, Matrix target, double tol, bool nearest_only,
                 bool check_flagged, bool keep_residual) {
  const int n = self.n();
  const int rows = static_cast<int>(Q.shape(0));
  if (rows && static_cast<int>(Q.shape(1)) != n)
    throw std::invalid_argument("Q has " + std::to_string(Q.shape(1)) + " columns, expected " + std::to_string(n));
  if (static_cast<int>(least_squares.shape(0)) != rows) throw std::invalid_argument("is_LS and Q differ in rows");
  if (target.shape(0) != 4 || target.shape(1) != 4) throw std::invalid_argument("target must be 4 x 4");
  thread_local ikt::AnalyticRows A;
  thread_local std::vector<char> flags;
  A.resize(rows, n);
  flags.resize(rows);
  for (int i = 0; i < rows; ++i) {
    for (int k = 0; k < n; ++k) A(i, k) = Q.data()[i * Q.stride(0) + k * Q.stride(1)];
    flags[i] = least_squares.data()[i * least_squares.stride(0)];
  }
  double T[16];
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) T[4 * i + j] = target.data()[i * target.stride(0) + j * target.stride(1)];
  thread_local ikt::BranchSet out;
  self.select(A.data(), rows, reinterpret_cast<const bool*>(flags.data()), ref_angles, reference, T, tol,
              nearest_only, check_flagged, keep_residual, out);
  nb::object nearest = out.nearest.size() ? ikt::to_numpy(out.nearest, false) : nb::none();
  return nb::make_tuple(ikt::to_numpy(out.angles, true), ikt::to_numpy(out.q, true),
                        ikt::to_numpy(out.residuals, true), ikt::to_numpy(out.errors, false),
                        ikt::to_numpy(out.distances, false), out.exact, out.outside, out.residual, nearest);
}

}  // namespace

void bind_analytic(nb::module_& m) {
  nb::class_<ikt::BranchSelect>(m, "BranchSelect",
                                "The closed-form IK's branch selection (global_ik/analytic.py, AnalyticIK.candidates).")
      .def("__init__",
           [](ikt::BranchSelect* self, nb::handle model, int frame, const std::vector<int>& q_index,
              const std::vector<int>& v_index, const std::vector<bool>& continuous, const Eigen::VectorXd& lower,
              const Eigen::VectorXd& upper, double polish_error, double polish_window, int polish_steps,
              double same_branch) {
             new (self) ikt::BranchSelect(model.ptr(), frame, q_index, v_index, continuous, lower, upper,
                                          polish_error, polish_window, polish_steps, same_branch);
           },
           "model"_a, "frame"_a, "q_index"_a, "v_index"_a, "continuous"_a, "lower"_a, "upper"_a, "polish_error"_a,
           "polish_window"_a, "polish_steps"_a, "same_branch"_a)
      .def("select", &select_branches, "Q"_a, "is_LS"_a, "ref_angles"_a, "reference"_a, "target"_a, "tol"_a,
           "nearest_only"_a, "check_flagged"_a, "keep_residual"_a,
           "(angles, q, residuals, errors, distances, exact, outside, residual, nearest or None) of the kept "
           "branches, nearest the reference first");
}
