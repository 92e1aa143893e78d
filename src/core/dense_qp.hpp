// The core's general dense QP (declared here for every part that needs one; implemented in
// dense_qp.cpp):
//
//     minimise ½ xᵀ H x + cᵀ x
//     subject to  A x = b,   g_lower ≤ G x ≤ g_upper,   lower ≤ x ≤ upper
//
// solved exactly (to round-off, the unique solution an exact solver such as DAQP finds on the
// Python path) by an active-set method, warm-started from the previous solve's working set.
// H symmetric positive definite; with set_proximal(ε > 0), positive semi-definite (the proximal
// point iterations x ← argmin f(x) + ε/2 ‖x − x_prev‖², as DAQP's eps_prox). Any of A, G may have
// no rows; ±infinity in a bound means no bound on that side.
#pragma once

#include <Eigen/Core>

#include <memory>

namespace ikt {

/// NotConvex: H (+ εI with the proximal term) is not positive definite (its Cholesky factor failed)
enum class QPStatus : int { Solved = 0, Infeasible = 1, IterationLimit = 2, NotFinite = 3, NotConvex = 4 };

/// "solved", "infeasible", "iteration limit", "not finite", "not convex"
const char* status_name(QPStatus status);

class DenseQP {
 public:
  /// tolerance: on the primal feasibility and the multipliers' signs; max_iterations 0: a default
  /// proportional to the number of variables and rows
  explicit DenseQP(double tolerance = 1e-9, int max_iterations = 0);
  ~DenseQP();
  DenseQP(DenseQP&&) noexcept;
  DenseQP& operator=(DenseQP&&) noexcept;

  QPStatus solve(const Eigen::MatrixXd& H, const Eigen::VectorXd& c, const Eigen::MatrixXd& A,
                 const Eigen::VectorXd& b, const Eigen::MatrixXd& G, const Eigen::VectorXd& g_lower,
                 const Eigen::VectorXd& g_upper, const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
                 Eigen::VectorXd& x);

  /// Multipliers of the last solve (KKT: H x + c + Aᵀ y + Gᵀ z + z_box = 0): y of A's rows;
  /// z of G's rows and z_box of the bounds, > 0 where the upper side is active, < 0 at the lower.
  const Eigen::VectorXd& y() const;
  const Eigen::VectorXd& z() const;
  const Eigen::VectorXd& z_box() const;
  int iterations() const;             ///< working-set changes of the last solve (all proximal iterations)
  int proximal_iterations() const;    ///< proximal-point iterations of the last solve (0 without)
  void set_proximal(double epsilon);  ///< 0 (default): H must be positive definite
  double proximal() const;
  void reset();                       ///< forget the working set (the next solve starts cold)

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace ikt
