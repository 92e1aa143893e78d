// The strict cascade's common path in C++ (ik_toolkit/solvers/cascade/ is the reference): the
// stack's evaluation (the weighted step's task and bound code) and the Newton-chord projection
// after integration, the Python code's operations on the same rows, with the least-norm
// correction or the core's dense QP in place of DAQP (the corrections are unique).
#pragma once

#include "dense_qp.hpp"
#include "weighted_step.hpp"

#include <vector>

namespace ikt {

class CascadeStep {
 public:
  /// stack: the WeightedStep that holds the cascade's tasks and bounds (its lifetime covers this
  /// one's); projected: the tasks the projection corrects (the top level's), in order; top_rows
  /// their rows of the stack; keep_rows: rows of the stack (the next level's) that the projection
  /// leaves unchanged at first order; iterations: at most this many corrections; projection_tol,
  /// chord_rate: the reference's constants (projection.py); qp_tolerance: the QPs' primal tolerance.
  CascadeStep(WeightedStep& stack, const std::vector<int>& projected, const std::vector<int>& top_rows,
              const std::vector<int>& keep_rows, int iterations, double projection_tol, double chord_rate,
              double qp_tolerance);

  /// The stack at q (see WeightedStep::evaluate), kept for project(); returns whether relaxed.
  bool evaluate(const Vector& q, double dt, const Vector& v_prev);
  const Vector& r() const { return r_; }
  const RowMatrix& J() const { return J_; }
  const Vector& e() const { return e_; }
  const Vector& w() const { return w_; }
  const Vector& lower() const { return lower_; }
  const Vector& upper() const { return upper_; }

  /// The projection (solvers/cascade/projection.py, its DAQP mode) of q_plain = q ⊕ v·dt: at most
  /// `iterations` Newton-chord corrections δ = argmin ‖δ‖² s.t. [J_top; J_keep] δ = [−err; 0],
  /// dt (lower − v) ≤ δ ≤ dt (upper − v) (shrunk by the motion made), by a primal active set of
  /// least-norm steps (else the dense QP); toward the predicted
  /// residual r + J v·dt of the projected rows (r, J, w: the last evaluate()). False where a
  /// Returns 1 (q_next corrected), 0 (q_plain met them: q_next = q_plain) or −1 where a correction
  /// has no solution (the reference then takes its other modes: the caller runs it).
  int project(const Vector& q_plain, const Vector& v, double dt, Vector& q_next);
  void reset();

 private:
  WeightedStep& stack_;
  std::vector<int> projected_, top_rows_, keep_rows_;
  int iterations_;
  double projection_tol_, chord_rate_;
  DenseQP correction_qp_;
  int correction_shape_[2] = {-1, -1};
  Vector r_, e_, w_, lower_, upper_;
  RowMatrix J_;
  // scratch of the corrections, sized once per shape
  Eigen::MatrixXd corr_H_, corr_A_, no_G_;
  Vector corr_c_, corr_b_, no_g_;
};

}  // namespace ikt
