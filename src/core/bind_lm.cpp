// Bindings of global IK's descent (lm.hpp): ik_toolkit._core.LMSolver, used by global_ik/compiled.py.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/vector.h>

#include "lm.hpp"
#include "numpy_out.hpp"

#include <string>

namespace nb = nanobind;
using namespace nb::literals;

namespace {

using Array = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;
using Matrix2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

const double* values(const std::optional<Array>& a, size_t size, const char* name) {
  if (!a) return nullptr;
  if (a->size() != size) throw std::invalid_argument(std::string(name) + " must have " + std::to_string(size) + " values");
  return a->data();
}

ikt::LMRows rows_of(const Matrix2& a) {
  return Eigen::Map<const ikt::LMRows>(a.data(), static_cast<long>(a.shape(0)), static_cast<long>(a.shape(1)));
}

/// solver.LMSettings's fields in their order of declaration.
ikt::LMOptions options_of(const std::vector<double>& f) {
  if (f.size() != 18) throw std::invalid_argument("settings: the 18 fields of LMSettings in order");
  ikt::LMOptions o;
  o.damping = f[0];
  o.increase = f[1];
  o.decrease = f[2];
  o.min_damping = f[3];
  o.max_damping = f[4];
  o.attempt_iterations = static_cast<int>(f[5]);
  o.stall_window = static_cast<int>(f[6]);
  o.stall_ratio = f[7];
  // f[8] refine_iterations and f[9] length_scale are the Python side's (refine; the weights)
  o.seed_damping = f[10];
  o.near_error = f[11];
  o.near_ratio = f[12];
  o.near_iterations = static_cast<int>(f[13]);
  o.unfold_step = f[14];
  o.restart_spread = f[15];
  o.restart_candidates = static_cast<int>(f[16]);
  o.revisit_radius = f[17];
  return o;
}

nb::tuple outcome(const ikt::LMOutcome& o) {
  return nb::make_tuple(ikt::to_numpy(o.q, false), ikt::to_numpy(o.r, false), o.G, o.converged, o.iterations, o.restarts,
                        o.rejected, o.best_rejected);
}

}  // namespace

void bind_lm(nb::module_& m) {
  nb::class_<ikt::LMSolver>(m, "LMSolver", "Global IK's Levenberg-Marquardt descent for frame goals (global_ik/solver.py).")
      .def("__init__",
           [](ikt::LMSolver* self, nb::handle model, const std::vector<int>& active, bool all_of_q, bool vector_space,
              const std::vector<int>& active_q, const std::vector<int>& bounded, const std::vector<int>& bounded_q,
              const Eigen::VectorXd& lower, const Eigen::VectorXd& upper, const std::vector<int>& revolute,
              const std::vector<int>& frames, const std::vector<bool>& rotation, const std::vector<bool>& offset,
              const std::vector<bool>& exact, const std::vector<double>& settings) {
             ikt::LMJoints joints{active, all_of_q, vector_space, active_q, bounded, bounded_q, lower, upper, revolute};
             if (rotation.size() != frames.size() || offset.size() != frames.size() || exact.size() != frames.size())
               throw std::invalid_argument("frames, rotation, offset and exact differ in size");
             std::vector<ikt::LMGoal> goals;
             for (size_t k = 0; k < frames.size(); ++k) goals.push_back({frames[k], rotation[k], offset[k], exact[k]});
             new (self) ikt::LMSolver(model.ptr(), joints, goals, options_of(settings));
           },
           "model"_a, "active"_a, "all_of_q"_a, "vector_space"_a, "active_q"_a, "bounded"_a, "bounded_q"_a, "lower"_a,
           "upper"_a, "revolute"_a, "frames"_a, "rotation"_a, "offset"_a, "exact"_a, "settings"_a)
      .def("set_target",
           [](ikt::LMSolver& s, int goal, Array p, std::optional<Array> R, std::optional<Array> offset) {
             s.set_target(goal, values(p, 3, "p"), values(R, 9, "R"), values(offset, 3, "offset"));
           },
           "goal"_a, "p"_a, "R"_a.none(), "offset"_a.none())
      .def("set_rows", &ikt::LMSolver::set_rows, "sqrt_weights"_a, "checked"_a, "tol"_a)
      .def(
          "solve",
          [](ikt::LMSolver& s, const Eigen::VectorXd& q0, double deadline, double max_iterations, nb::callable sample,
             nb::object accept) {
            ikt::LMSampler sampler = [&sample]() { return rows_of(nb::cast<Matrix2>(sample())); };
            ikt::LMAccept filter;
            if (!accept.is_none())
              filter = [&accept](const Eigen::VectorXd& q) {  // its truth, as `not accept(q)` on the Python path
                const int truth = PyObject_IsTrue(accept(ikt::to_numpy(q, false)).ptr());
                if (truth < 0) throw nb::python_error();
                return truth == 1;
              };
            return outcome(s.solve(q0, deadline, max_iterations, sampler, filter));
          },
          "q0"_a, "deadline"_a, "max_iterations"_a, "sample"_a, "accept"_a.none(),
          "solve_ik's descents: (q, r, G, converged, iterations, restarts, rejected, best_rejected)")
      .def(
          "descend",
          [](ikt::LMSolver& s, const Eigen::VectorXd& q, double deadline, double max_iterations, long spent,
             double damping, std::optional<Matrix2> avoid) {
            return outcome(s.descend(q, deadline, max_iterations, spent, damping, avoid ? rows_of(*avoid) : ikt::LMRows()));
          },
          "q"_a, "deadline"_a, "max_iterations"_a, "spent"_a, "damping"_a, "avoid"_a.none(),
          "one descent: (q, r, G, converged, iterations, 0, 0, False)")
      .def(
          "evaluate",
          [](ikt::LMSolver& s, const Eigen::VectorXd& q) {
            Eigen::VectorXd r, e;
            ikt::LMRows J;
            s.evaluate(q, r, e, J);
            return nb::make_tuple(ikt::to_numpy(r, false), ikt::to_numpy(e, false), ikt::to_numpy(J, true));
          },
          "q"_a, "IKProblem.evaluate: (r, e, J)")
      .def(
          "start_scores", [](ikt::LMSolver& s, Matrix2 Q) { return ikt::to_numpy(s.start_scores(rows_of(Q)), false); },
          "Q"_a, "IKProblem.start_scores")
      .def_prop_ro("dim", &ikt::LMSolver::dim);
  m.def("monotonic_seconds", &ikt::monotonic_seconds, "CLOCK_MONOTONIC in s (time.perf_counter's clock on Linux)");
}
