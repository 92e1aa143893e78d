// One weighted differential-IK step in C++: the tasks' residuals and Jacobians, H and c, the
// bounds of the joint constraints, the box QP, the integration and the gain-ratio damping.
// It mirrors ik_toolkit/solvers/differential.py (the reference) operation for operation.
#pragma once

#include <Python.h>

#include <Eigen/Core>

#include <memory>
#include <string>
#include <vector>

namespace ikt {

class CollisionAvoidanceRows;

using Vector = Eigen::VectorXd;
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// The tasks the core evaluates (ik_toolkit.tasks), world-referenced, log orientation errors.
enum class TaskKind : int { FramePose = 0, FrameSE3 = 1, Position = 2, Orientation = 3, Posture = 4, CoM = 5 };

/// The bound constraints the core evaluates (ik_toolkit.constraints.joint), in rank order.
enum class BoundKind : int { Joint = 0, Velocity = 1, Acceleration = 2 };

/// StepStatus of the Python reference, as integers.
enum class Status : int { Ok = 0, Relaxed = 1, Infeasible = 2, SolverFailed = 3 };

/// What one step returns (arrays are copied out to Python).
struct StepOutput {
  Vector q_next, v, residual, lower, upper, c;
  RowMatrix jacobian, H;
  Status status = Status::Ok;
  double damping = 0.0;   // λ used by this step
  std::string backend_status;
};

/// The Pinocchio version this core was compiled against (PINOCCHIO_VERSION).
const char* pinocchio_version();

class WeightedStep {
 public:
  /// model: the Python pinocchio.Model (copied); q_index, v_index, lower, upper: the bounded coordinates
  /// (Robot.limits); damping_unit: 1 or the metric's diagonal (nv); solver: "proxsuite" (ProxQP
  /// dense, then an exact active-set polish) or "active-set" (the polish alone, warm-started).
  WeightedStep(PyObject* model, const std::vector<int>& q_index, const std::vector<int>& v_index,
               const Vector& lower, const Vector& upper, double damping, const Vector& damping_unit, bool adapt_damping,
               double tolerance, const std::string& solver);
  ~WeightedStep();

  int add_task(int kind, int frame, int dim);
  // The task's parameters are read, at every step, from these arrays (not copied): the caller
  // keeps them alive and unchanged in size. weights, feedforward (null: none): dim; p: 3;
  // R: 3 x 3 row-major; offset: 3; q_target: nq.
  void set_weights(int task, const double* weights);
  void set_rate(int task, double gain, const double* feedforward);
  void set_target(int task, const double* p, const double* R);
  void set_offset(int task, const double* offset);
  void set_posture(int task, const double* q_target, const std::vector<int>& index, bool lie, bool all);
  int task_dim(int task) const;
  int nq() const;
  /// |v| bounds (nv) of a fallback step (infeasible / solver_failed): v is scaled down within them.
  void set_fallback_limits(const Vector& limits);
  void add_joint_limits(double gain);
  void add_velocity_limits(const Vector& limits);
  void add_acceleration_limits(const Vector& limits);
  /// The collision constraint's rows join the QP (then the general dense QP), and the step is checked
  /// at q_next (collision_avoidance.hpp); the caller keeps `collision` alive. Null: none.
  void set_collision(CollisionAvoidanceRows* collision);

  /// One step from q over dt; v_prev is the previous velocity (acceleration limits).
  void step(const Vector& q, double dt, const Vector& v_prev, bool same_targets, StepOutput& out);
  void reset();
  double damping() const;
  int rows() const;
  /// First row of each task in the stack, then the number of rows.
  const std::vector<int>& task_rows() const;

  // The parts of a step, for the strict cascade (cascade.hpp), which solves the same stack:
  /// The stack at q: residuals r and Jacobians J, desired rates e = ẋ_d − K r, row weights w, and
  /// the bounds of v intersected in rank order; returns whether a conflict relaxed them.
  bool evaluate(const Vector& q, double dt, const Vector& v_prev, Vector& r, RowMatrix& J, Vector& e, Vector& w,
                Vector& lower, Vector& upper);
  /// The residuals of the tasks `tasks` at q, stacked in that order, and their Jacobians when J is
  /// not null (null: forward kinematics only).
  void evaluate_tasks(const Vector& q, const std::vector<int>& tasks, Vector& r, RowMatrix* J);
  /// q ⊕ v·dt, the bounded coordinates kept inside [min(q_low, q), max(q_high, q)].
  void integrate(const Vector& q, const Vector& v, double dt, Vector& q_next) const;
  /// q1 ⊖ q0 (size nv).
  void difference(const Vector& q0, const Vector& q1, Vector& d) const;
  int nv() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace ikt
