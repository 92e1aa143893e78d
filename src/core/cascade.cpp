#include "cascade.hpp"

#include <Eigen/Cholesky>

#include <cmath>
#include <algorithm>
#include <limits>
#include <stdexcept>

namespace ikt {

namespace {
constexpr double kGramRcond = 1e-10;  // Cholesky pivots² of A_F A_Fᵀ below this fraction of the largest: the QP instead

bool solved(QPStatus status, const Vector& x) { return status == QPStatus::Solved && std::isfinite(x.squaredNorm()); }

/// δ = argmin ½‖δ‖² s.t. A δ = b, lo ≤ δ ≤ hi by a primal active set on the bounds, from the
/// coordinates `side` holds (+1 at hi, −1 at lo, 0 free; updated): the free ones take the
/// least-norm step δ_F = A_Fᵀ (A_F A_Fᵀ)⁻¹ (b − A_H δ_H); then the most crossed bound is held, or
/// else the held one of most negative multiplier z (δ + Aᵀλ + z = 0) freed, until neither is
/// left: the KKT conditions, the unique optimum. False where A_F A_Fᵀ is singular or it does not
/// settle within its iterations (the dense QP then).
bool box_least_norm(const Eigen::MatrixXd& A, const Vector& b, const Vector& lo, const Vector& hi,
                    std::vector<int>& side, Vector& delta) {
  const int n = static_cast<int>(A.cols());
  delta.setZero(n);
  Eigen::MatrixXd AF;
  Eigen::LLT<Eigen::MatrixXd> gram;
  Vector y, pull;
  for (int iteration = 0; iteration <= 3 * n; ++iteration) {
    AF = A;
    for (int i = 0; i < n; ++i) {
      if (side[i]) {
        delta[i] = side[i] > 0 ? hi[i] : lo[i];
        AF.col(i).setZero();
      }
    }
    Vector rhs = b;
    for (int i = 0; i < n; ++i)
      if (side[i]) rhs.noalias() -= A.col(i) * delta[i];
    gram.compute(AF * AF.transpose());
    if (gram.info() != Eigen::Success) return false;
    const auto L = gram.matrixLLT().diagonal();
    if (L.cwiseAbs2().minCoeff() <= kGramRcond * L.cwiseAbs2().maxCoeff()) return false;
    y = gram.solve(rhs);
    pull.noalias() = A.transpose() * y;  // the least-norm step's coordinates, and −z + δ on the held ones
    double crossed = 0.0, wrong = 0.0;
    int add = -1, drop = -1;
    const double scale = 1e-14 * (1.0 + pull.cwiseAbs().maxCoeff());
    for (int i = 0; i < n; ++i) {
      if (!side[i]) {
        delta[i] = pull[i];
        const double over = std::max(pull[i] - hi[i], lo[i] - pull[i]);
        if (over > scale && over > crossed) crossed = over, add = i;
      } else {
        const double z = side[i] > 0 ? pull[i] - delta[i] : delta[i] - pull[i];  // ≥ 0 where it holds
        if (z < -scale && -z > wrong) wrong = -z, drop = i;
      }
    }
    if (add >= 0) {
      side[add] = pull[add] > hi[add] ? 1 : -1;
    } else if (drop >= 0) {
      side[drop] = 0;
    } else {
      return std::isfinite(delta.squaredNorm());
    }
  }
  return false;
}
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
  std::vector<int> side(n, 0);  // the active set of the corrections, from one to the next (chord steps)
  bool first = true;
  double size = -1.0, previous = -1.0;
  int corrected = 0;
  for (int it = 0; it < iterations_; ++it) {
    stack_.evaluate_tasks(q_next, projected_, r_now, first ? &J_now : nullptr);  // Jacobians once: chord steps
    if (first) corr_A_.topRows(k) = weights.asDiagonal() * J_now;
    err = weights.cwiseProduct(r_now - predicted);
    previous = size;
    size = std::sqrt(err.dot(err));
    if (size < projection_tol_) break;
    corr_b_.head(k) = -err;
    if (!box_least_norm(corr_A_, corr_b_, lo, hi, side, delta)) {  // (singular or not settled: the dense QP)
      std::fill(side.begin(), side.end(), 0);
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
