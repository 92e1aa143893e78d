#include "box_qp.hpp"

#include <Eigen/Cholesky>
#include <proxsuite/proxqp/dense/dense.hpp>

#include <cmath>
#include <limits>

namespace ikt {

namespace {
constexpr double kBig = 1e20;  // what "no bound" becomes for ProxQP (as the Python backend)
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

bool BoxQP::solve(const Eigen::MatrixXd& H, const Eigen::VectorXd& c, const Eigen::VectorXd& lower,
                  const Eigen::VectorXd& upper, Eigen::VectorXd& x, std::string& status) {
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
