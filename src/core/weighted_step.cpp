#include "weighted_step.hpp"

#include "box_qp.hpp"
#include "collision_avoidance.hpp"
#include "dense_qp.hpp"

// The pinocchio.Model that Python holds is read through the boost::python converters that the
// `pin` wheel's bindings registered (this TU links the same libboost_python as they do).
#include <boost/python.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/spatial.hpp>
#include <pinocchio/algorithm/center-of-mass.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace ikt {

namespace {
// gain_ratio.py's constants
constexpr double kHold = 1e-6;
constexpr double kRoundoff = 1e-16;
constexpr double kMet = 0.25;
constexpr double kLambdaStart = 1e-6;
constexpr double kFollowed = 0.1;
constexpr double kInf = std::numeric_limits<double>::infinity();

double weighted_square(const Vector& w, const Vector& r) { return (w.array() * r.array()).matrix().dot(r); }
using Map3 = Eigen::Map<const Eigen::Vector3d>;
using RowMap3 = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>;
}  // namespace

struct Task {
  TaskKind kind;
  int frame = -1;
  int dim = 0;
  int row = 0;            // first row in the stack
  double gain = -1.0;     // K (1/s); negative: 1/dt
  // Read through pointers into the arrays that the Python task holds (solvers/compiled.py keeps
  // them alive and re-points on a new object), so that in-place edits count as on the Python path.
  const double* weights = nullptr;      // W (dim)
  const double* feedforward = nullptr;  // ẋ_d (dim), null for none
  const double* p_target = nullptr;     // position, CoM or pose-translation target (3)
  const double* R_target = nullptr;     // rotation target, 3 x 3 row-major
  const double* offset = nullptr;       // PositionTask: the point in the frame's axes (3)
  const double* q_target = nullptr;     // PostureTask (nq)
  std::vector<int> index; // PostureTask: selected dofs (v indices)
  bool lie = false;       // PostureTask: dDifference needed (free flyer, spherical)
  bool all = true;        // PostureTask: every dof selected, in order
};

struct Bound {
  BoundKind kind;
  bool admits_zero = true;
  double gain = 0.5;      // JointLimits
  Vector limits;          // VelocityLimits (scaled), AccelerationLimits (a_max)
};


/// Levenberg–Marquardt damping from the previous step's gain ratio (solvers/gain_ratio.py).
class GainRatio {
 public:
  explicit GainRatio(double floor) : floor_(floor), value_(floor) {}
  void reset();
  /// λ for the step at q with stacked residuals r and weights w; same_targets: the tasks'
  /// target objects are those of the step that recorded its prediction.
  double update(const Vector& q, const Vector& r, const Vector& w, bool same_targets);
  void expect(const Vector& q_next, const Vector& r, const Vector& w, const RowMatrix& J, const Vector& v, double dt);
  double value() const { return value_; }

 private:
  double floor_, value_, nu_ = 2.0;
  bool expected_ = false, held_ = false;
  Vector q_next_, r0_, w0_, v_;
  RowMatrix J_;
  double m_ = 0.0, dt_ = 0.0;
};


struct WeightedStep::Impl {
  Impl(const pinocchio::Model& model, const std::vector<int>& q_index, const std::vector<int>& v_index,
       const Vector& lower, const Vector& upper, double damping, const Vector& damping_unit, bool adapt_damping,
       double tolerance, const std::string& solver);
  void evaluate_tasks(const Vector& q, Vector& r, RowMatrix& J);
  /// One task's rows at the kinematics in data_ (its Jacobian rows too where `jacobian`).
  void evaluate_task(const Task& t, const Vector& q, Eigen::Ref<Vector> res, Eigen::Ref<RowMatrix> rows, bool jacobian);
  bool evaluate(const Vector& q, double dt, const Vector& v_prev, Vector& r, RowMatrix& J, Vector& e, Vector& w,
                Vector& lower, Vector& upper);
  void integrate(const Vector& q, const Vector& v, double dt, Vector& q_next) const;
  bool evaluate_bounds(const Vector& q, double dt, const Vector& v_prev, Vector& lower, Vector& upper);
  bool solve_with_collision(const Eigen::MatrixXd& H, StepOutput& out, Vector& v);
  void secure_collision(const Vector& q, double dt, StepOutput& out);

  pinocchio::Model model_;
  pinocchio::Data data_;
  std::vector<int> q_index_, v_index_;
  Vector lim_lower_, lim_upper_, q_lower_, q_upper_;
  double damping_;
  double qp_tolerance_;
  Vector damping_unit_;
  std::unique_ptr<GainRatio> gain_ratio_;
  std::vector<Task> tasks_;
  std::vector<Bound> bounds_;
  int rows_ = 0;
  std::vector<int> task_rows_{0};
  bool needs_jacobians_ = false, needs_com_ = false;
  std::unique_ptr<BoxQP> qp_;
  Eigen::Matrix<double, 6, Eigen::Dynamic> J6_;
  Vector e_, w_, scratch_lo_, scratch_up_;
  Vector fallback_;  // |v| bounds of a fallback step (safeguard.py's fallback_limits); +inf: none
  RowMatrix WJ_;
  CollisionAvoidanceRows* collision_ = nullptr;  // its rows G v ≤ h join the QP
  std::unique_ptr<DenseQP> dense_qp_;
  bool box_sufficed_ = true;  // no collision row was active at the last step's optimum
};

// ------------------------------------------------------------------ gain ratio
void GainRatio::reset() {
  value_ = floor_;
  nu_ = 2.0;
  expected_ = false;
  held_ = false;
}

double GainRatio::update(const Vector& q, const Vector& r, const Vector& w, bool same_targets) {
  if (!expected_) return value_;
  expected_ = false;
  const double m_now = weighted_square(w, r);
  if (m_now < m_ && value_ <= floor_) return value_;
  if (held_ && std::abs(m_now - m_) <= kHold * m_) return value_;
  held_ = false;
  if (!same_targets) {
    reset();
    return value_;
  }
  const double moved = q.size() ? (q - q_next_).cwiseAbs().maxCoeff() : 0.0;
  const double vmax = v_.size() ? std::max(0.0, v_.cwiseAbs().maxCoeff()) : 0.0;
  if (std::max(moved, 0.0) > kFollowed * dt_ * vmax) return value_;
  const Vector p = r0_ + dt_ * (J_ * v_);
  const double m_hat = weighted_square(w0_, p);
  const double predicted = m_ - m_hat;
  if (!(predicted > kHold * m_ + kRoundoff && m_hat > kMet * m_)) {
    held_ = true;
    return value_;
  }
  const double rho = (m_ - m_now) / predicted;
  if (rho > 0.0) {
    value_ = std::max(floor_, value_ * std::max(1.0 / 3.0, 1.0 - std::pow(2.0 * rho - 1.0, 3)));
    nu_ = 2.0;
  } else {
    value_ = std::max(std::max(value_, floor_), kLambdaStart) * nu_;
    nu_ *= 2.0;
  }
  return value_;
}

void GainRatio::expect(const Vector& q_next, const Vector& r, const Vector& w, const RowMatrix& J, const Vector& v,
                       double dt) {
  q_next_ = q_next;
  m_ = weighted_square(w, r);
  r0_ = r;
  w0_ = w;
  J_ = J;
  v_ = v;
  dt_ = dt;
  expected_ = true;
}

// ------------------------------------------------------------------ the step
WeightedStep::Impl::Impl(const pinocchio::Model& model, const std::vector<int>& q_index,
                           const std::vector<int>& v_index, const Vector& lower, const Vector& upper, double damping,
                           const Vector& damping_unit, bool adapt_damping, double tolerance,
                           const std::string& solver)
    : model_(model),
      data_(model_),
      q_index_(q_index),
      v_index_(v_index),
      lim_lower_(lower),
      lim_upper_(upper),
      damping_(damping),
      qp_tolerance_(tolerance),
      damping_unit_(damping_unit),
      qp_(std::make_unique<BoxQP>(model.nv, tolerance, solver)) {
  const int n = static_cast<int>(q_index.size());
  if (static_cast<int>(v_index.size()) != n || lower.size() != n || upper.size() != n)
    throw std::invalid_argument("limits: q_index, v_index, lower and upper differ in size");
  if (damping_unit.size() != model.nv) throw std::invalid_argument("damping_unit must have size nv");
  q_lower_ = Vector::Constant(model.nq, -kInf);
  q_upper_ = Vector::Constant(model.nq, kInf);
  for (int k = 0; k < n; ++k) {
    if (q_index[k] < 0 || q_index[k] >= model.nq || v_index[k] < 0 || v_index[k] >= model.nv)
      throw std::invalid_argument("limits: index out of range");
    q_lower_[q_index[k]] = lower[k];
    q_upper_[q_index[k]] = upper[k];
  }
  if (adapt_damping) gain_ratio_ = std::make_unique<GainRatio>(damping);
  fallback_ = Vector::Constant(model.nv, kInf);
  J6_ = Eigen::Matrix<double, 6, Eigen::Dynamic>::Zero(6, model.nv);
}

int WeightedStep::add_task(int kind, int frame, int dim) {
  Impl& s = *impl_;
  if (kind < 0 || kind > static_cast<int>(TaskKind::CoM)) throw std::invalid_argument("unknown task kind");
  Task task;
  task.kind = static_cast<TaskKind>(kind);
  const bool framed = task.kind != TaskKind::Posture && task.kind != TaskKind::CoM;
  if (framed && (frame < 0 || frame >= static_cast<int>(s.model_.nframes))) throw std::invalid_argument("frame out of range");
  task.frame = frame;
  task.dim = dim;
  task.row = s.rows_;
  s.rows_ += dim;
  s.task_rows_.push_back(s.rows_);
  s.needs_jacobians_ = s.needs_jacobians_ || framed;
  s.needs_com_ = s.needs_com_ || task.kind == TaskKind::CoM;
  s.tasks_.push_back(std::move(task));
  return static_cast<int>(s.tasks_.size()) - 1;
}

template <typename Tasks>
static auto& checked(Tasks& tasks, int i) {
  if (i < 0 || i >= static_cast<int>(tasks.size())) throw std::out_of_range("task index out of range");
  return tasks[i];
}

void WeightedStep::set_weights(int i, const double* weights) { checked(impl_->tasks_, i).weights = weights; }

void WeightedStep::set_rate(int i, double gain, const double* feedforward) {
  Impl& s = *impl_;
  Task& t = checked(s.tasks_, i);
  t.gain = gain;
  t.feedforward = feedforward;
}

void WeightedStep::set_target(int i, const double* p, const double* R) {
  Impl& s = *impl_;
  Task& t = checked(s.tasks_, i);
  t.p_target = p;
  t.R_target = R;
}

void WeightedStep::set_offset(int i, const double* offset) { checked(impl_->tasks_, i).offset = offset; }

void WeightedStep::set_posture(int i, const double* q_target, const std::vector<int>& index, bool lie, bool all) {
  Impl& s = *impl_;
  Task& t = checked(s.tasks_, i);
  if (static_cast<int>(index.size()) != t.dim) throw std::invalid_argument("posture index must have the task's dimension");
  for (int k : index)
    if (k < 0 || k >= s.model_.nv) throw std::invalid_argument("posture index out of range");
  t.q_target = q_target;
  t.index = index;
  t.lie = lie;
  t.all = all;
}

void WeightedStep::set_fallback_limits(const Vector& limits) {
  Impl& s = *impl_;
  if (limits.size() != s.model_.nv) throw std::invalid_argument("fallback limits must have size nv");
  s.fallback_ = limits;
}

void WeightedStep::add_joint_limits(double gain) { impl_->bounds_.push_back({BoundKind::Joint, true, gain, Vector()}); }

void WeightedStep::add_velocity_limits(const Vector& limits) {
  Impl& s = *impl_;
  if (limits.size() != s.model_.nv) throw std::invalid_argument("velocity limits must have size nv");
  s.bounds_.push_back({BoundKind::Velocity, true, 0.0, limits});
}

void WeightedStep::add_acceleration_limits(const Vector& limits) {
  Impl& s = *impl_;
  if (limits.size() != s.model_.nv) throw std::invalid_argument("acceleration limits must have size nv");
  s.bounds_.push_back({BoundKind::Acceleration, false, 0.0, limits});
}

void WeightedStep::Impl::evaluate_tasks(const Vector& q, Vector& r, RowMatrix& J) {
  if (needs_jacobians_) pinocchio::computeJointJacobians(model_, data_, q);
  if (needs_com_) pinocchio::jacobianCenterOfMass(model_, data_, q, false);
  for (const Task& t : tasks_) evaluate_task(t, q, r.segment(t.row, t.dim), J.middleRows(t.row, t.dim), true);
}

void WeightedStep::Impl::evaluate_task(const Task& t, const Vector& q, Eigen::Ref<Vector> res, Eigen::Ref<RowMatrix> rows,
                                       bool jacobian) {
  using pinocchio::LOCAL_WORLD_ALIGNED;
  {
    switch (t.kind) {
      case TaskKind::FramePose:
      case TaskKind::FrameSE3:
      case TaskKind::Position:
      case TaskKind::Orientation: {
        const pinocchio::SE3& oMf = pinocchio::updateFramePlacement(model_, data_, t.frame);
        if (jacobian) {
          J6_.setZero();
          pinocchio::getFrameJacobian(model_, data_, t.frame, LOCAL_WORLD_ALIGNED, J6_);
        }
        if (t.kind == TaskKind::FrameSE3) {  // r = log6(T_t⁻¹ T), J = Jlog6 · J^LOCAL
          const pinocchio::SE3 T_target{Eigen::Matrix3d(RowMap3(t.R_target)), Eigen::Vector3d(Map3(t.p_target))};
          const pinocchio::SE3 tMf = T_target.actInv(oMf);
          res = pinocchio::log6(tMf).toVector();
          if (!jacobian) break;
          const Eigen::Matrix3d Rt = oMf.rotation().transpose();
          Eigen::Matrix<double, 6, Eigen::Dynamic> J_local(6, model_.nv);
          J_local.topRows<3>().noalias() = Rt * J6_.topRows<3>();
          J_local.bottomRows<3>().noalias() = Rt * J6_.bottomRows<3>();
          Eigen::Matrix<double, 6, 6> Jlog;
          pinocchio::Jlog6(tMf, Jlog);
          rows.noalias() = Jlog * J_local;
        } else if (t.kind == TaskKind::Position) {  // r = p + R o − p_t, J = J_lin − S(R o) J_ang
          const Eigen::Vector3d arm = oMf.rotation() * Map3(t.offset);
          res = oMf.translation() + arm - Map3(t.p_target);
          if (!jacobian) break;
          rows = J6_.topRows<3>();
          rows.noalias() -= pinocchio::skew(arm) * J6_.bottomRows<3>();
        } else {  // log3(R R_tᵀ), ė = Jlog3(R_e)ᵀ ω
          const Eigen::Matrix3d R_e = oMf.rotation() * RowMap3(t.R_target).transpose();
          const int o = t.kind == TaskKind::FramePose ? 3 : 0;
          if (o) res.head<3>() = oMf.translation() - Map3(t.p_target);
          res.segment<3>(o) = pinocchio::log3(R_e);
          if (!jacobian) break;
          Eigen::Matrix3d Jlog;
          pinocchio::Jlog3(R_e, Jlog);
          if (o) rows.topRows<3>() = J6_.topRows<3>();
          rows.middleRows<3>(o).noalias() = Jlog.transpose() * J6_.bottomRows<3>();
        }
        break;
      }
      case TaskKind::Posture: {  // r = (q ⊖ q_t)[index]
        Vector diff(model_.nv);
        const Eigen::Map<const Vector> q_target(t.q_target, model_.nq);
        pinocchio::difference(model_, q_target, q, diff);
        if (jacobian && t.lie) {
          Eigen::MatrixXd D = Eigen::MatrixXd::Zero(model_.nv, model_.nv);
          pinocchio::dDifference(model_, q_target, q, D, pinocchio::ARG1);
          for (int k = 0; k < t.dim; ++k) rows.row(k) = D.row(t.index[k]);
        } else if (jacobian) {
          rows.setZero();
          for (int k = 0; k < t.dim; ++k) rows(k, t.index[k]) = 1.0;
        }
        if (t.all) {
          res = diff;
        } else {
          for (int k = 0; k < t.dim; ++k) res[k] = diff[t.index[k]];
        }
        break;
      }
      case TaskKind::CoM:
        res = data_.com[0] - Map3(t.p_target);
        if (jacobian) rows = data_.Jcom;
        break;
    }
  }
}

bool WeightedStep::Impl::evaluate_bounds(const Vector& q, double dt, const Vector& v_prev, Vector& lower, Vector& upper) {
  // differential.py's _evaluate_constraints, for boxes: intersect in rank order; where two boxes
  // conflict (only possible when one may exclude v = 0), keep the earlier one's interval as close
  // to the new one as it allows.
  const int nv = model_.nv;
  const int n = static_cast<int>(q_index_.size());
  bool first = true, admit_zero = true, relaxed = false;
  Vector& lo = scratch_lo_;
  Vector& up = scratch_up_;
  for (const Bound& b : bounds_) {
    switch (b.kind) {
      case BoundKind::Joint: {
        lo = Vector::Constant(nv, -kInf);
        up = Vector::Constant(nv, kInf);
        const double scale = b.gain / dt;
        for (int k = 0; k < n; ++k) {
          const double x = q[q_index_[k]];
          lo[v_index_[k]] = std::min((lim_lower_[k] - x) * scale, 0.0);
          up[v_index_[k]] = std::max((lim_upper_[k] - x) * scale, 0.0);
        }
        break;
      }
      case BoundKind::Velocity:
        lo = -b.limits;
        up = b.limits;
        break;
      case BoundKind::Acceleration: {
        lo = v_prev - b.limits * dt;
        up = v_prev + b.limits * dt;
        for (int k = 0; k < n; ++k) {
          const int i = v_index_[k];
          const double x = q[q_index_[k]];
          const double a = b.limits[i];
          up[i] = std::min(up[i], std::sqrt(2 * a * std::max(lim_upper_[k] - x, 0.0)));
          lo[i] = std::max(lo[i], -std::sqrt(2 * a * std::max(x - lim_lower_[k], 0.0)));
        }
        break;
      }
    }
    if (first) {
      lower = lo;
      upper = up;
      admit_zero = b.admits_zero;
      first = false;
      continue;
    }
    admit_zero = admit_zero && b.admits_zero;
    for (int i = 0; i < nv; ++i) {
      double new_lo = std::max(lower[i], lo[i]);
      double new_up = std::min(upper[i], up[i]);
      if (!admit_zero && new_lo > new_up) {
        relaxed = true;
        new_lo = std::min(std::max(lo[i], lower[i]), upper[i]);
        new_up = std::max(std::min(up[i], upper[i]), new_lo);
      }
      lower[i] = new_lo;
      upper[i] = new_up;
    }
  }
  if (first) {
    lower = Vector::Constant(nv, -kInf);
    upper = Vector::Constant(nv, kInf);
  }
  return relaxed;
}

bool WeightedStep::Impl::evaluate(const Vector& q, double dt, const Vector& v_prev, Vector& r, RowMatrix& J, Vector& e,
                                  Vector& w, Vector& lower, Vector& upper) {
  const int nv = model_.nv;
  if (q.size() != model_.nq) throw std::invalid_argument("q must have size nq");
  if (v_prev.size() != nv) throw std::invalid_argument("v_prev must have size nv");
  for (const Task& t : tasks_) {
    const bool framed = t.kind != TaskKind::Posture && t.kind != TaskKind::CoM;
    const bool ready = t.weights && (t.kind == TaskKind::Posture ? t.q_target != nullptr
                                     : t.kind == TaskKind::Orientation ? t.R_target != nullptr
                                     : t.kind == TaskKind::Position ? t.p_target && t.offset
                                     : t.p_target && (!framed || t.R_target));
    if (!ready) throw std::logic_error("a task of the compiled step has no target or weights");
  }
  r.resize(rows_);
  J.resize(rows_, nv);
  evaluate_tasks(q, r, J);
  // ẋ* = ẋ_d − K r
  e.resize(rows_);
  w.resize(rows_);
  for (const Task& t : tasks_) {
    const double rate = t.gain < 0.0 ? -1.0 / dt : -t.gain;
    e.segment(t.row, t.dim) = r.segment(t.row, t.dim) * rate;
    if (t.feedforward) e.segment(t.row, t.dim) += Eigen::Map<const Vector>(t.feedforward, t.dim);
    w.segment(t.row, t.dim) = Eigen::Map<const Vector>(t.weights, t.dim);
  }
  return evaluate_bounds(q, dt, v_prev, lower, upper);
}

void WeightedStep::step(const Vector& q, double dt, const Vector& v_prev, bool same_targets, StepOutput& out) {
  Impl& s = *impl_;
  const int nv = s.model_.nv;
  // H = Jᵀ W J + λ·unit, c = −(W J)ᵀ ẋ*
  const bool relaxed = s.evaluate(q, dt, v_prev, out.residual, out.jacobian, s.e_, s.w_, out.lower, out.upper);
  s.WJ_ = s.w_.asDiagonal() * out.jacobian;
  out.H.resize(nv, nv);
  out.H.noalias() = out.jacobian.transpose() * s.WJ_;
  double lambda = s.damping_;
  if (s.gain_ratio_) lambda = s.gain_ratio_->update(q, out.residual, s.w_, same_targets);
  out.H.diagonal() += lambda * s.damping_unit_;
  out.damping = lambda;
  out.c.noalias() = -(s.WJ_.transpose() * s.e_);
  Eigen::MatrixXd H = out.H;  // column-major copy for the solver
  Vector v;
  out.status = relaxed ? Status::Relaxed : Status::Ok;
  if (s.collision_) {
    s.collision_->rows(s.data_, q, dt);
    if (!s.collision_->h().size()) s.box_sufficed_ = true;
  }
  const bool solved = s.collision_ && s.collision_->h().size() ? s.solve_with_collision(H, out, v)
                                                               : s.qp_->solve(H, out.c, out.lower, out.upper, v, out.backend_status);
  if (!solved) {
    v = Vector::Zero(nv);
    out.status = Status::SolverFailed;
  }
  out.v = v.cwiseMax(out.lower).cwiseMin(out.upper);
  // safeguard.py's order: q_next and v finite, else v = 0 (q stays) and solver_failed; a fallback
  // step within the fallback box, v scaled down as a whole (its direction kept); then the
  // position-level check of the collision distances
  s.integrate(q, out.v, dt, out.q_next);
  if (!(out.v.allFinite() && out.q_next.allFinite())) {
    out.v.setZero();
    s.integrate(q, out.v, dt, out.q_next);
    out.status = Status::SolverFailed;
  }
  if (out.status == Status::Infeasible || out.status == Status::SolverFailed) {
    double excess = 0.0;
    for (int i = 0; i < nv; ++i) excess = std::max(excess, std::abs(out.v[i]) / s.fallback_[i]);  // (NaN: 0/0 ignored)
    if (excess > 1.0) {
      out.v /= excess;
      s.integrate(q, out.v, dt, out.q_next);
    }
  }
  if (s.collision_) s.secure_collision(q, dt, out);
  if (s.gain_ratio_) s.gain_ratio_->expect(out.q_next, out.residual, s.w_, out.jacobian, out.v, dt);
}

void WeightedStep::Impl::integrate(const Vector& q, const Vector& v, double dt, Vector& q_next) const {
  // q ⊕ v·dt, bounded coordinates kept inside [min(q_low, q), max(q_high, q)]
  Vector moved(model_.nq);
  if (dt != 1.0) {
    pinocchio::integrate(model_, q, (v * dt).eval(), moved);
  } else {
    pinocchio::integrate(model_, q, v, moved);
  }
  q_next = moved.cwiseMax(q_lower_.cwiseMin(q)).cwiseMin(q_upper_.cwiseMax(q));
}

bool WeightedStep::Impl::solve_with_collision(const Eigen::MatrixXd& H, StepOutput& out, Vector& v) {
  // the QP with the collision rows (DAQP with G v ≤ h on the Python path): the box QP's optimum where
  // it meets every row (rows inactive at the optimum change nothing: most steps near contact; tried
  // when no row was active at the last step), else the general dense QP; an infeasible one (a
  // joint-limit gain below 1 at a limit) keeps its best-effort answer
  const int nv = model_.nv;
  if (box_sufficed_ && qp_->solve(H, out.c, out.lower, out.upper, v, out.backend_status) &&
      (collision_->G() * v - collision_->h()).maxCoeff() <= 0.0)
    return true;
  const Eigen::MatrixXd G = collision_->G();
  const Vector g_lower = Vector::Constant(G.rows(), -kInf);
  const QPStatus status = dense_qp_->solve(H, out.c, Eigen::MatrixXd(0, nv), Vector(0), G, g_lower, collision_->h(),
                                           out.lower, out.upper, v);
  out.backend_status = status_name(status);
  box_sufficed_ = status == QPStatus::Solved && (dense_qp_->z().size() == 0 || dense_qp_->z().cwiseAbs().maxCoeff() == 0.0);
  if (status == QPStatus::Solved) return true;
  if (status == QPStatus::Infeasible && v.size() == nv && v.allFinite()) {
    out.status = Status::Infeasible;
    return true;
  }
  return false;
}

void WeightedStep::Impl::secure_collision(const Vector& q, double dt, StepOutput& out) {
  // safeguard.py: the distances at q_next hold (no pair below 0, or no deeper than it was),
  // otherwise v is halved until they do (v = 0 at worst, where q stays)
  constexpr int kHalvings = 8;
  for (int halving = 0; halving < kHalvings + 2; ++halving) {
    pinocchio::forwardKinematics(model_, data_, out.q_next);
    if (collision_->holds(data_, out.q_next)) break;
    if (halving < kHalvings) {
      out.v *= 0.5;
    } else {
      out.v.setZero();
    }
    integrate(q, out.v, dt, out.q_next);
  }
}

void WeightedStep::set_collision(CollisionAvoidanceRows* collision) {
  Impl& s = *impl_;
  if (collision && collision->distances().nv() != s.model_.nv) throw std::invalid_argument("the collision rows are of another model");
  s.collision_ = collision;
  s.needs_jacobians_ = s.needs_jacobians_ || collision;  // its rows read oMi and the joint Jacobians
  if (collision && !s.dense_qp_) s.dense_qp_ = std::make_unique<DenseQP>(s.qp_tolerance_);
}

void WeightedStep::reset() {
  Impl& s = *impl_;
  if (s.gain_ratio_) s.gain_ratio_->reset();
  s.qp_->reset();
  if (s.dense_qp_) s.dense_qp_->reset();
  s.box_sufficed_ = true;
}

// ------------------------------------------------------------------ the public class
const char* pinocchio_version() { return PINOCCHIO_VERSION; }

namespace {
pinocchio::Model model_from_python(PyObject* object) {
  namespace bp = boost::python;
  bp::object handle{bp::handle<>(bp::borrowed(object))};
  bp::extract<const pinocchio::Model&> model(handle);
  if (!model.check()) throw std::invalid_argument("expected a pinocchio.Model");
  return model();  // a copy: the core keeps no reference into Python's model
}
}  // namespace

WeightedStep::WeightedStep(PyObject* model, const std::vector<int>& q_index, const std::vector<int>& v_index,
                           const Vector& lower, const Vector& upper, double damping, const Vector& damping_unit,
                           bool adapt_damping, double tolerance, const std::string& solver)
    : impl_(std::make_unique<Impl>(model_from_python(model), q_index, v_index, lower, upper, damping, damping_unit,
                                   adapt_damping, tolerance, solver)) {}
WeightedStep::~WeightedStep() = default;
int WeightedStep::task_dim(int task) const { return checked(impl_->tasks_, task).dim; }
int WeightedStep::nq() const { return impl_->model_.nq; }
double WeightedStep::damping() const { return impl_->gain_ratio_ ? impl_->gain_ratio_->value() : impl_->damping_; }
int WeightedStep::rows() const { return impl_->rows_; }
int WeightedStep::nv() const { return impl_->model_.nv; }

bool WeightedStep::evaluate(const Vector& q, double dt, const Vector& v_prev, Vector& r, RowMatrix& J, Vector& e,
                            Vector& w, Vector& lower, Vector& upper) {
  return impl_->evaluate(q, dt, v_prev, r, J, e, w, lower, upper);
}

void WeightedStep::evaluate_tasks(const Vector& q, const std::vector<int>& tasks, Vector& r, RowMatrix* J) {
  Impl& s = *impl_;
  if (q.size() != s.model_.nq) throw std::invalid_argument("q must have size nq");
  bool frames = false, com = false;
  int dim = 0;
  for (int i : tasks) {
    const Task& t = checked(s.tasks_, i);
    frames = frames || (t.kind != TaskKind::Posture && t.kind != TaskKind::CoM);
    com = com || t.kind == TaskKind::CoM;
    dim += t.dim;
  }
  if (J) {
    if (frames) pinocchio::computeJointJacobians(s.model_, s.data_, q);
    if (com) pinocchio::jacobianCenterOfMass(s.model_, s.data_, q, false);
  } else {
    if (frames) pinocchio::forwardKinematics(s.model_, s.data_, q);
    if (com) pinocchio::centerOfMass(s.model_, s.data_, q, false);
  }
  r.resize(dim);
  RowMatrix none;
  if (J) J->resize(dim, s.model_.nv);
  int row = 0;
  for (int i : tasks) {
    const Task& t = s.tasks_[i];
    s.evaluate_task(t, q, r.segment(row, t.dim), J ? J->middleRows(row, t.dim) : none.middleRows(0, 0), J != nullptr);
    row += t.dim;
  }
}

void WeightedStep::integrate(const Vector& q, const Vector& v, double dt, Vector& q_next) const {
  impl_->integrate(q, v, dt, q_next);
}

void WeightedStep::difference(const Vector& q0, const Vector& q1, Vector& d) const {
  d.resize(impl_->model_.nv);
  pinocchio::difference(impl_->model_, q0, q1, d);
}
const std::vector<int>& WeightedStep::task_rows() const { return impl_->task_rows_; }

}  // namespace ikt
