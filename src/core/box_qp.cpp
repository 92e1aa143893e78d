#include "box_qp.hpp"

#include <Eigen/Cholesky>
#include <proxsuite/proxqp/dense/dense.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

namespace ikt {

namespace {
constexpr double kBig = 1e20;  // what "no bound" becomes for ProxQP (as the Python backend)
// The proximal rescue: ρ relative to H's largest diagonal entry (H + ρI's condition number then at
// most about 1/ρ, well within a Cholesky factor's reach), its iterations, and their fixed-point test
constexpr double kProximal = 1e-8;
constexpr int kProximalIterations = 200;
constexpr double kFixedPoint = 1e-12;
}

struct BoxQP::Proxsuite {
  explicit Proxsuite(int n, double tolerance) : qp(n, 0, 0, true) {
    auto& s = qp.settings;
    s.eps_abs = tolerance;
    s.eps_rel = 0.0;
    s.eps_primal_inf = 1e-5;
    s.eps_dual_inf = 1e-5;
    s.max_iter = 1000;
    s.verbose = false;
    s.initial_guess = proxsuite::proxqp::InitialGuessStatus::WARM_START_WITH_PREVIOUS_RESULT;
  }
  proxsuite::proxqp::dense::QP<double> qp;
  bool initialised = false;
  Eigen::VectorXd lo, up;
};

BoxQP::BoxQP(int n, double tolerance, const std::string& solver)
    : n_(n), tolerance_(tolerance), side_(Eigen::VectorXi::Zero(n)), warm_(Eigen::VectorXd::Zero(n)) {
  if (solver == "proxsuite") {
    proxsuite_ = std::make_unique<Proxsuite>(n, tolerance);
  } else if (solver != "active-set") {
    throw std::invalid_argument("unknown box QP solver '" + solver + "'; choose 'proxsuite' or 'active-set'");
  }
}

BoxQP::~BoxQP() = default;

void BoxQP::reset() {
  side_.setZero();
  has_warm_ = false;
  if (proxsuite_) proxsuite_->initialised = false;
}

bool BoxQP::solve(const Eigen::MatrixXd& H, const Eigen::VectorXd& c, const Eigen::VectorXd& given_lower,
                  const Eigen::VectorXd& upper, Eigen::VectorXd& x, std::string& status) {
  // A box crossed within the tolerance (one constraint's two bounds meeting at 0 up to round-off,
  // e.g. the acceleration limits' braking past a position limit) is pinned at its upper bound:
  // where the Python path's DAQP (primal tolerance) and its clip min(max(v, lower), upper) end
  const Eigen::VectorXd* bounded_below = &given_lower;
  for (int i = 0; i < n_; ++i) {
    const double crossing = given_lower[i] - upper[i];
    if (crossing > 0.0 && crossing <= tolerance_ * (1.0 + std::abs(upper[i]))) {
      if (bounded_below == &given_lower) lower_ = given_lower;
      lower_[i] = upper[i];
      bounded_below = &lower_;
    }
  }
  const Eigen::VectorXd& lower = *bounded_below;
  bool prox_ok = false;
  Eigen::VectorXd prox_x;
  if (proxsuite_) {
    using proxsuite::nullopt;
    auto& p = *proxsuite_;
    p.lo = lower.cwiseMax(-kBig);
    p.up = upper.cwiseMin(kBig);
    if (!p.initialised) {
      p.qp.init(H, c, nullopt, nullopt, nullopt, nullopt, nullopt, p.lo, p.up);
      p.initialised = true;
    } else {
      p.qp.update(H, c, nullopt, nullopt, nullopt, nullopt, nullopt, p.lo, p.up, false);
    }
    if (has_warm_) {
      p.qp.solve(warm_, nullopt, nullopt);
    } else {
      p.qp.solve();
    }
    const auto out = p.qp.results.info.status;
    prox_x = p.qp.results.x;
    prox_ok = (out == proxsuite::proxqp::QPSolverOutput::PROXQP_SOLVED ||
               out == proxsuite::proxqp::QPSolverOutput::PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE) &&
              prox_x.allFinite();
    // ProxQP's active set seeds the exact solve
    const double near = 1e-7;
    for (int i = 0; i < n_; ++i) {
      side_[i] = prox_x[i] >= upper[i] - near * (1.0 + std::abs(upper[i])) ? 1
                 : prox_x[i] <= lower[i] + near * (1.0 + std::abs(lower[i])) ? -1
                                                                               : 0;
    }
  }
  if (active_set(H, c, lower, upper, x)) {
    status = proxsuite_ ? (prox_ok ? "proxsuite: solved, active set polished" : "proxsuite: not solved, active set solved")
                        : "active set: solved";
  } else if (prox_ok) {
    x = prox_x;
    status = "proxsuite: solved (active-set polish did not converge)";
  } else if (proximal(H, c, lower, upper, x, status)) {
    status = (proxsuite_ ? "proxsuite: not solved, " : "active set: did not converge, ") + status;
  } else {
    status = proxsuite_ ? "proxsuite: no solution" : "active set: did not converge";
    has_warm_ = false;
    side_.setZero();
    return false;
  }
  warm_ = x;
  has_warm_ = true;
  return true;
}

bool BoxQP::active_set(const Eigen::MatrixXd& H, const Eigen::VectorXd& c, const Eigen::VectorXd& lower,
                       const Eigen::VectorXd& upper, Eigen::VectorXd& x) {
  // Primal active set on the box (Nocedal & Wright, Algorithm 16.3), from the previous solution
  // clipped into the box and the seeded working set. With the working set held at its bounds the
  // free block's optimum comes from a Cholesky solve; a step that would leave the box stops at the
  // first bound it meets (which joins the working set); at an optimum of the working set, the
  // bound whose multiplier has the wrong sign leaves it. KKT: H x + c = z_lower − z_upper, z ≥ 0.
  const int n = n_;
  for (int i = 0; i < n; ++i)
    if (!(lower[i] <= upper[i])) return false;  // (an empty box, or NaN)
  x = (has_warm_ ? warm_ : Eigen::VectorXd::Zero(n)).cwiseMax(lower).cwiseMin(upper);
  for (int i = 0; i < n; ++i) {
    if (side_[i] > 0 && std::isfinite(upper[i])) {
      x[i] = upper[i];
    } else if (side_[i] < 0 && std::isfinite(lower[i])) {
      x[i] = lower[i];
    } else {
      side_[i] = 0;
    }
  }
  const double scale = 1.0 + c.cwiseAbs().maxCoeff() + H.diagonal().cwiseAbs().maxCoeff();
  const double dual_tol = 1e-12 * scale;
  const int max_iterations = 5 * n + 20;
  free_.resize(n);
  for (int iteration = 0; iteration < max_iterations; ++iteration) {
    int m = 0;
    for (int i = 0; i < n; ++i)
      if (side_[i] == 0) free_[m++] = i;
    bool full_step = true;
    if (m > 0) {
      // the free block's optimum with the working set at its bounds
      H_free_.resize(m, m);
      rhs_.resize(m);
      for (int a = 0; a < m; ++a) {
        const int i = free_[a];
        double s = -c[i];
        for (int j = 0; j < n; ++j)
          if (side_[j] != 0) s -= H(i, j) * x[j];
        rhs_[a] = s;
        for (int b = 0; b < m; ++b) H_free_(a, b) = H(i, free_[b]);
      }
      Eigen::LLT<Eigen::MatrixXd> llt(H_free_);
      if (llt.info() != Eigen::Success) return false;
      rhs_ = llt.solve(rhs_);
      // longest step towards it that stays in the box
      double alpha = 1.0;
      int blocking = -1, blocking_side = 0;
      for (int a = 0; a < m; ++a) {
        const int i = free_[a];
        const double p = rhs_[a] - x[i];
        if (p > 0.0 && rhs_[a] > upper[i]) {
          const double t = (upper[i] - x[i]) / p;
          if (t < alpha) alpha = t, blocking = i, blocking_side = 1;
        } else if (p < 0.0 && rhs_[a] < lower[i]) {
          const double t = (lower[i] - x[i]) / p;
          if (t < alpha) alpha = t, blocking = i, blocking_side = -1;
        }
      }
      if (blocking >= 0) {
        full_step = false;
        for (int a = 0; a < m; ++a) {
          const int i = free_[a];
          x[i] = std::min(std::max(x[i] + alpha * (rhs_[a] - x[i]), lower[i]), upper[i]);
        }
        side_[blocking] = blocking_side;
        x[blocking] = blocking_side > 0 ? upper[blocking] : lower[blocking];
      } else {
        for (int a = 0; a < m; ++a) x[free_[a]] = rhs_[a];
      }
    }
    if (!full_step) continue;
    gradient_.noalias() = H * x + c;
    int worst = -1;
    double worst_violation = dual_tol;
    for (int i = 0; i < n; ++i) {
      // at the upper bound the gradient must be ≤ 0, at the lower bound ≥ 0
      const double violation = side_[i] > 0 ? gradient_[i] : side_[i] < 0 ? -gradient_[i] : 0.0;
      if (violation > worst_violation) worst_violation = violation, worst = i;
    }
    if (worst < 0) return x.allFinite();
    side_[worst] = 0;
  }
  return false;
}

}  // namespace ikt

namespace ikt {

bool BoxQP::proximal(const Eigen::MatrixXd& H, const Eigen::VectorXd& c, const Eigen::VectorXd& lower,
                     const Eigen::VectorXd& upper, Eigen::VectorXd& x, std::string& status) {
  // Where the active set fails (H too ill-conditioned for a Cholesky factor of a free block, or
  // cycling on round-off), as the Python path's rescue (solvers/qp.py: DAQP with proximal
  // iterations): x⁺ = argmin ½ xᵀHx + cᵀx + ½ρ‖x − x_k‖² over the box, each an active-set solve
  // with H + ρI. Their fixed point is the box QP's optimum; each iterate is in the box and lowers
  // the objective, so the last one is kept where the iterations stop first (the components left
  // unconverged are those along H's eigenvalues far below ρ: what the damping treats as noise).
  const int n = n_;
  if (!(H.allFinite() && c.allFinite())) return false;
  for (int i = 0; i < n; ++i)
    if (!(lower[i] <= upper[i])) return false;
  const double rho = kProximal * std::max(H.diagonal().cwiseAbs().maxCoeff(), 1e-300);
  Eigen::MatrixXd H_rho = H;
  H_rho.diagonal().array() += rho;
  Eigen::VectorXd x_k = Eigen::VectorXd::Zero(n).cwiseMax(lower).cwiseMin(upper);
  warm_ = x_k;
  has_warm_ = true;
  side_.setZero();
  for (int k = 1; k <= kProximalIterations; ++k) {
    if (!active_set(H_rho, c - rho * x_k, lower, upper, x)) return false;
    warm_ = x;
    if ((x - x_k).cwiseAbs().maxCoeff() <= kFixedPoint * (1.0 + x.cwiseAbs().maxCoeff())) {
      status = "proximal active set solved (" + std::to_string(k) + " iterations)";
      return true;
    }
    x_k = x;
  }
  status = "proximal active set: " + std::to_string(kProximalIterations) + " iterations, kept the last (not at a fixed point)";
  return true;
}

}  // namespace ikt
