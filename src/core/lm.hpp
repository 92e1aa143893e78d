// Global IK's Levenberg–Marquardt descent in C++: the descents of solve_ik / all_solutions / solve_many
// for frame goals (pose, position, a point of a frame) on Pinocchio. It mirrors
// ik_toolkit/global_ik/solver.py (descend, step_within_limits, unfold, restart and solve_ik's loop),
// joints.py (JointSpace.move: the limits and the 2π turns) and problem.py (IKProblem.evaluate for
// frame goals, converged, start_scores) operation for operation; the Python code is the reference.
#pragma once

#include <Python.h>

#include <Eigen/Core>

#include <functional>
#include <memory>
#include <vector>

namespace ikt {

using LMVector = Eigen::VectorXd;
using LMRows = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// solver.LMSettings, field for field.
struct LMOptions {
  double damping = 0.01, increase = 10.0, decrease = 0.5, min_damping = 1e-6, max_damping = 1e6;
  int attempt_iterations = 40, stall_window = 3;
  double stall_ratio = 0.7, seed_damping = 0.3, near_error = 1e-3, near_ratio = 0.95;
  int near_iterations = 200;
  double unfold_step = 0.2, restart_spread = 0.8;
  int restart_candidates = 16;
  double revisit_radius = 0.3;
};

/// joints.JointSpace: the active velocity coordinates (size n) and their bounds.
struct LMJoints {
  std::vector<int> active;      // velocity indices moved (n)
  bool all_of_q = false;        // q ⊕ dq = q + dq
  bool vector_space = false;    // q ⊕ dq = q[active_q] += dq; otherwise pinocchio::integrate
  std::vector<int> active_q;    // (vector_space) q index of each active coordinate
  std::vector<int> bounded;     // step index of each bounded coordinate
  std::vector<int> bounded_q;   // its index in q
  LMVector lower, upper;        // its limits (rad or m)
  std::vector<int> revolute;    // 1: an angle, turned by 2π into its range where that lands inside
};

/// problem.FrameGoal's shape: the frame, a pose (6 rows) or a position (3 rows) with or without an offset.
/// exact: the orientation rows' Jacobian is FrameTask.compute's Jlog3(R_e)ᵀ J_ω (goals of a task list
/// with preferences, which the Python path evaluates through Task.compute) instead of J_ω.
struct LMGoal {
  int frame = 0;
  bool rotation = false;
  bool offset = false;
  bool exact = false;
};

/// The end of a descent (solver.Descent), or of a whole solve (the best descent's).
struct LMOutcome {
  LMVector q, r;
  double G = 0.0;
  bool converged = false;
  long iterations = 0;   // residual evaluations spent (the Budget's count)
  int restarts = 0, rejected = 0;
  bool best_rejected = false;
};

/// The restarts' random candidates (count x nq, from Python's Generator: the same stream as the Python
/// path) and the optional acceptance test of a converged configuration (collision filter).
using LMSampler = std::function<LMRows()>;
using LMAccept = std::function<bool(const LMVector&)>;

/// Seconds on CLOCK_MONOTONIC: Python's time.perf_counter on Linux (deadlines pass between the two).
double monotonic_seconds();

class LMSolver {
 public:
  /// model: the Python pinocchio.Model (copied; the solver keeps its own Data).
  LMSolver(PyObject* model, const LMJoints& joints, const std::vector<LMGoal>& goals, const LMOptions& options);
  ~LMSolver();

  /// Goal `goal`'s target: position p (3), rotation R (3 x 3 row-major, poses), offset (3, offset points).
  void set_target(int goal, const double* p, const double* R, const double* offset);
  /// sqrt_weights: W^½ per row (empty: unweighted); checked: the rows of the success test (empty: all).
  void set_rows(const LMVector& sqrt_weights, const std::vector<int>& checked, double tol);

  /// solve_ik's loop: the descent from q0 (μ = seed_damping), then restarts until one converges
  /// (and `accept` takes it) or the budget (deadline on monotonic_seconds, max_iterations; either
  /// may be infinite) is spent. The best descent's end.
  LMOutcome solve(const LMVector& q0, double deadline, double max_iterations, const LMSampler& sample,
                  const LMAccept& accept);
  /// solver.descend alone from q (within the limits) with μ = damping, on a budget of which
  /// `spent` iterations are already used; `avoid`: rows (nq) where earlier descents ended.
  LMOutcome descend(const LMVector& q, double deadline, double max_iterations, long spent, double damping,
                    const LMRows& avoid);
  /// IKProblem.evaluate: (r, e = W^½ r, J weighted, dim x n).
  void evaluate(const LMVector& q, LMVector& r, LMVector& e, LMRows& J);
  /// IKProblem.start_scores: Σ ‖p − p_t‖² of the frame origins per row of Q (frame goals), or G = ‖e‖²
  /// (goals whose Jacobian is exact: the Python path's task goals).
  LMVector start_scores(const LMRows& Q);
  int dim() const;
  int nq() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace ikt
