#include "cascade.hpp"

#include <Eigen/Cholesky>

#include <cmath>
#include <limits>
#include <stdexcept>

namespace ikt {

namespace {
constexpr double kGramRcond = 1e-10;  // Cholesky pivots² of A Aᵀ below this fraction of its largest: the QP instead

bool solved(QPStatus status, const Vector& x) { return status == QPStatus::Solved && std::isfinite(x.squaredNorm()); }
}  // namespace

CascadeStep::CascadeStep(WeightedStep& stack, const std::vector<int>& projected, const std::vector<int>& top_rows,
                         const std::vector<int>& keep_rows, int iterations, double projection_tol, double chord_rate,
                         double qp_tolerance)
    : stack_(stack),
      projected_(projected),
      top_rows_(top_rows),
      keep_rows_(keep_rows),
      iterations_(iterations),
      projection_tol_(projection_tol),
      chord_rate_(chord_rate),
      correction_qp_(qp_tolerance) {
  int dim = 0;
  for (int i : projected) dim += stack.task_dim(i);
  if (dim != static_cast<int>(top_rows.size())) throw std::invalid_argument("top_rows must be the projected tasks' rows");
  for (int row : top_rows)
    if (row < 0 || row >= stack.rows()) throw std::invalid_argument("top_rows: row out of range");
  for (int row : keep_rows)
    if (row < 0 || row >= stack.rows()) throw std::invalid_argument("keep_rows: row out of range");
}

bool CascadeStep::evaluate(const Vector& q, double dt, const Vector& v_prev) {
  return stack_.evaluate(q, dt, v_prev, r_, J_, e_, w_, lower_, upper_);
}

int CascadeStep::project(const Vector& q_plain, const Vector& v, double dt, Vector& q_next) {
  q_next = q_plain;
  if (projected_.empty() || iterations_ <= 0) return 0;
  const int n = static_cast<int>(v.size()), k = static_cast<int>(top_rows_.size());
  const int kept = static_cast<int>(keep_rows_.size()), m = k + kept;
  if (n != stack_.nv() || J_.rows() != stack_.rows()) throw std::logic_error("project: evaluate() first, v of size nv");
  // predicted = r + J v·dt and √W on the projected rows; the rows to leave unchanged
  Vector predicted(k), weights(k);
  const Vector Jv = J_ * v;
  for (int i = 0; i < k; ++i) {
    const int row = top_rows_[i];
    predicted[i] = r_[row] + dt * Jv[row];
    weights[i] = std::sqrt(w_[row]);
  }
  if (correction_shape_[0] != m || correction_shape_[1] != n) {
    corr_H_ = Eigen::MatrixXd::Identity(n, n);
    corr_A_.resize(m, n);
    corr_c_ = Vector::Zero(n);
    corr_b_ = Vector::Zero(m);
    correction_qp_.reset();
    correction_shape_[0] = m, correction_shape_[1] = n;
  }
  for (int i = 0; i < kept; ++i) corr_A_.row(k + i) = J_.row(keep_rows_[i]);
  Vector lo = dt * (lower_ - v), hi = dt * (upper_ - v);  // the room of δ, shrunk by each correction
  Vector r_now, err, delta, q_before, moved;
  RowMatrix J_now;
  Eigen::LLT<Eigen::MatrixXd> gram;  // of A Aᵀ, for the least-norm corrections (A is the same for every one)
  bool least_norm = false;
  bool first = true;
  double size = -1.0, previous = -1.0;
  int corrected = 0;
  for (int it = 0; it < iterations_; ++it) {
    stack_.evaluate_tasks(q_next, projected_, r_now, first ? &J_now : nullptr);  // Jacobians once: chord steps
    if (first) {
      corr_A_.topRows(k) = weights.asDiagonal() * J_now;
      gram.compute(corr_A_ * corr_A_.transpose());
      const auto L = gram.matrixLLT().diagonal();
      least_norm = gram.info() == Eigen::Success && m > 0 &&
                   L.cwiseAbs2().minCoeff() > kGramRcond * (corr_A_ * corr_A_.transpose()).diagonal().maxCoeff();
    }
    err = weights.cwiseProduct(r_now - predicted);
    previous = size;
    size = std::sqrt(err.dot(err));
    if (size < projection_tol_) break;
    corr_b_.head(k) = -err;
    bool inside = false;
    if (least_norm) {  // the least-norm δ meets A δ = b: where it lies in the box, it is the QP's optimum
      delta.noalias() = corr_A_.transpose() * gram.solve(corr_b_);
      inside = std::isfinite(delta.squaredNorm()) && (delta - lo).minCoeff() >= 0.0 && (hi - delta).minCoeff() >= 0.0;
    }
    if (!inside) {
      no_G_.resize(0, n);
      const QPStatus status = correction_qp_.solve(corr_H_, corr_c_, corr_A_, corr_b_, no_G_, no_g_, no_g_, lo, hi, delta);
      if (!solved(status, delta)) {
        correction_qp_.reset();
        return -1;
      }
    }
    first = false;
    delta = delta.cwiseMax(lo).cwiseMin(hi);
    q_before = q_next;
    stack_.integrate(q_before, delta, 1.0, q_next);
    corrected = 1;
    // the chord step just taken leaves ≈ size²/previous: below the tolerance, unevaluated
    if (previous >= 0.0 && chord_rate_ * size * size < projection_tol_ * previous) break;
    // the room shrinks by the motion made (which the position limits may have clipped)
    stack_.difference(q_before, q_next, moved);
    lo -= moved;
    hi -= moved;
  }
  return corrected;
}

void CascadeStep::reset() { correction_qp_.reset(); }

}  // namespace ikt
