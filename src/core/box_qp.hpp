// The step's QP, box constraints only:  minimise ½ vᵀ H v + cᵀ v  subject to  lower ≤ v ≤ upper.
#pragma once

#include <Eigen/Core>

#include <memory>
#include <string>

namespace ikt {

/// Solves the box QP of a strictly convex H (the damped normal matrix of a step).
///
/// "proxsuite": ProxQP's dense solver (proxsuite wheel, header-only) with native box
/// constraints, warm-started from the previous solution; its answer's active set then seeds
/// an exact active-set solve (free coordinates from the Cholesky factor of their block of H,
/// multiplier signs checked), so that the step equals the one of an exact solver (DAQP on the
/// Python path) to round-off. "active-set": the same active-set iteration alone, seeded with
/// the previous step's active set. Where both fail, proximal iterations of the active set (the
/// Python path's rescue).
class BoxQP {
 public:
  BoxQP(int n, double tolerance, const std::string& solver);
  ~BoxQP();
  /// x: the solution (or ProxQP's answer where the active-set solve did not converge);
  /// returns false when neither found one. status: what happened, in words.
  bool solve(const Eigen::MatrixXd& H, const Eigen::VectorXd& c, const Eigen::VectorXd& lower,
             const Eigen::VectorXd& upper, Eigen::VectorXd& x, std::string& status);
  void reset();

 private:
  bool active_set(const Eigen::MatrixXd& H, const Eigen::VectorXd& c, const Eigen::VectorXd& lower,
                  const Eigen::VectorXd& upper, Eigen::VectorXd& x);
  bool proximal(const Eigen::MatrixXd& H, const Eigen::VectorXd& c, const Eigen::VectorXd& lower,
                const Eigen::VectorXd& upper, Eigen::VectorXd& x, std::string& status);
  struct Proxsuite;
  int n_;
  double tolerance_;
  std::unique_ptr<Proxsuite> proxsuite_;  // null for "active-set"
  Eigen::VectorXi side_;                  // −1 at the lower bound, +1 at the upper, 0 free
  Eigen::VectorXd warm_;
  bool has_warm_ = false;
  Eigen::VectorXi free_;
  Eigen::MatrixXd H_free_;
  Eigen::VectorXd rhs_, gradient_;
  Eigen::VectorXd lower_;  // the lower bounds where a box crossed within the tolerance is pinned
};

}  // namespace ikt
