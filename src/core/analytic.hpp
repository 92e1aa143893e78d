// The closed-form IK's branch selection in C++ (ik_toolkit/global_ik/analytic.py, AnalyticIK.candidates,
// is the reference): EAIK's rows of chain angles turned into the joint limits by multiples of 2π,
// sorted by their distance to the reference, copies of a branch dropped, each checked by Pinocchio's
// forward kinematics (and refined by Gauss-Newton steps where EAIK lost digits next to a singularity).
#pragma once

#include <Python.h>

#include <Eigen/Core>

#include <memory>
#include <vector>

namespace ikt {

using AnalyticRows = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// What one selection keeps (the exact branches within the limits, nearest the reference first)
/// and counts.
struct BranchSet {
  AnalyticRows angles;     // kept × n: chain angles (rad)
  AnalyticRows q;          // kept × nq: configurations
  AnalyticRows residuals;  // kept × 6: position difference (m) and error rotation vector (rad), world axes
  Eigen::VectorXd errors;     // kept: largest |residual| component
  Eigen::VectorXd distances;  // kept: ‖angles − reference angles‖ (rad)
  int exact = 0;    // exact solutions before the limits
  int outside = 0;  // of those, outside the limits
  double residual;  // no exact solution kept: the smallest error of the rejected non-flagged rows (m, rad)
  Eigen::VectorXd nearest;  // its configuration (size 0: none)
};

/// The constants of one AnalyticIK (see its attributes) and a Pinocchio data of its own.
class BranchSelect {
 public:
  /// model: the Python pinocchio.Model (copied); frame: the frame id; q_index: the chain's first
  /// coordinates; v_index: its velocity columns; continuous: (cos, sin) joints; lower, upper: the
  /// chain's limits (±inf for continuous ones); polish_error, polish_window, polish_steps,
  /// same_branch: analytic.py's POLISH_ERROR, the 1e-6 below which a non-flagged row is refined,
  /// the Gauss-Newton steps, SAME_BRANCH.
  BranchSelect(PyObject* model, int frame, const std::vector<int>& q_index, const std::vector<int>& v_index,
               const std::vector<bool>& continuous, const Eigen::VectorXd& lower, const Eigen::VectorXd& upper,
               double polish_error, double polish_window, int polish_steps, double same_branch);
  ~BranchSelect();

  /// Q: rows × n chain angles (row-major), least_squares: EAIK's flags (rows), ref_angles (n),
  /// reference (nq), target: 4 × 4 row-major; keep_residual: record the smallest error of the
  /// rejected rows (6-joint chains).
  void select(const double* Q, int rows, const bool* least_squares, const Eigen::VectorXd& ref_angles,
              const Eigen::VectorXd& reference, const double* target, double tol, bool nearest_only,
              bool check_flagged, bool keep_residual, BranchSet& out);

  int n() const;
  int nq() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace ikt
