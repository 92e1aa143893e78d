#include "lm.hpp"

// The pinocchio.Model that Python holds is read through the boost::python converters of the `pin` wheel.
#include <boost/python.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/spatial.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>

#include <Eigen/Cholesky>
#include <Eigen/SVD>

#include <algorithm>
#include <cmath>
#include <ctime>
#include <limits>
#include <stdexcept>

namespace ikt {

namespace {
constexpr double kTwoPi = 2.0 * 3.141592653589793;  // joints.TWO_PI (2 np.pi)
constexpr double kMinDamping = 1e-12;               // solver.MIN_DAMPING
constexpr double kInf = std::numeric_limits<double>::infinity();
using Matrix = Eigen::MatrixXd;

/// solver.Budget: iterations and wall time left (either may be infinite).
struct Budget {
  double deadline, max_iterations;
  long iterations;
  bool exhausted() const { return iterations >= max_iterations || monotonic_seconds() >= deadline; }
  bool spend() {
    if (exhausted()) return false;
    ++iterations;
    return true;
  }
};

/// The state of a descent: q, r, e = W^½ r, J (weighted), G = ‖e‖².
struct State {
  LMVector q, r, e;
  LMRows J;
  double G = 0.0;
};

pinocchio::Model python_model(PyObject* object) {
  boost::python::extract<const pinocchio::Model&> model(boost::python::object(boost::python::handle<>(boost::python::borrowed(object))));
  if (!model.check()) throw std::invalid_argument("expected a pinocchio.Model");
  return model();
}
}  // namespace

double monotonic_seconds() {
  timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

struct LMSolver::Impl {
  Impl(pinocchio::Model model, const LMJoints& joints, const std::vector<LMGoal>& goals, const LMOptions& options);

  void evaluate(const LMVector& q, State& s);
  bool converged(const LMVector& r, const double* G) const;
  LMVector damped_step(const LMRows& J, const LMVector& e, double damping);
  std::vector<int> move(const LMVector& q, const LMVector& dq, LMVector& q_new);
  std::vector<int> step_within_limits(const State& s, double damping, std::vector<int> held, LMVector& q_new);
  bool unfold(const State& s, Budget& budget, State& out);
  State descend(State s, Budget& budget, double mu, const std::vector<LMVector>* avoid, bool& converged);
  LMVector start_scores(const LMRows& Q);

  pinocchio::Model model;
  pinocchio::Data data;
  LMJoints joints;
  int n;
  LMVector middle;
  std::vector<int> bound_of_step;  // step index -> its position among the bounded coordinates (−1: unbounded)
  std::vector<LMGoal> goals;
  bool scores_by_error = false;  // start_scores by G (exact goals) instead of the frame origins
  std::vector<int> goal_row;
  int dim = 0;
  std::vector<Eigen::Vector3d> p_target, offset;
  std::vector<Eigen::Matrix3d> R_target_T;
  LMVector sqrt_weights;
  std::vector<int> checked;
  double tol = 1e-5, tol2 = 1e-10, r2_per_G = 1.0;
  LMOptions options;
  pinocchio::Data::Matrix6x J6;
  Eigen::LLT<Matrix> llt;
};

LMSolver::Impl::Impl(pinocchio::Model model_, const LMJoints& joints_, const std::vector<LMGoal>& goals_,
                     const LMOptions& options_)
    : model(std::move(model_)), data(model), joints(joints_), n(static_cast<int>(joints_.active.size())),
      goals(goals_), options(options_) {
  const size_t b = joints.bounded.size();
  if (n == 0) throw std::invalid_argument("no active joint");
  if (joints.bounded_q.size() != b || joints.revolute.size() != b || joints.lower.size() != static_cast<long>(b) ||
      joints.upper.size() != static_cast<long>(b))
    throw std::invalid_argument("joints: bounded, bounded_q, lower, upper and revolute differ in size");
  if (joints.vector_space && joints.active_q.size() != static_cast<size_t>(n))
    throw std::invalid_argument("joints: active_q must have one index per active coordinate");
  for (int v : joints.active)
    if (v < 0 || v >= model.nv) throw std::invalid_argument("joints: active index out of range");
  for (int i : joints.active_q)
    if (i < 0 || i >= model.nq) throw std::invalid_argument("joints: active_q index out of range");
  bound_of_step.assign(n, -1);
  for (size_t k = 0; k < b; ++k) {
    if (joints.bounded[k] < 0 || joints.bounded[k] >= n || joints.bounded_q[k] < 0 || joints.bounded_q[k] >= model.nq)
      throw std::invalid_argument("joints: bounded index out of range");
    bound_of_step[joints.bounded[k]] = static_cast<int>(k);
  }
  middle = 0.5 * (joints.lower + joints.upper);
  if (goals.empty()) throw std::invalid_argument("no goal");
  for (const LMGoal& g : goals) {
    scores_by_error = scores_by_error || g.exact;
    if (g.frame < 0 || g.frame >= static_cast<int>(model.nframes)) throw std::invalid_argument("goal frame out of range");
    if (g.rotation && g.offset) throw std::invalid_argument("a goal with an offset is a position goal");
    goal_row.push_back(dim);
    dim += g.rotation ? 6 : 3;
  }
  p_target.assign(goals.size(), Eigen::Vector3d::Zero());
  offset.assign(goals.size(), Eigen::Vector3d::Zero());
  R_target_T.assign(goals.size(), Eigen::Matrix3d::Identity());
  J6 = pinocchio::Data::Matrix6x::Zero(6, model.nv);
}

void LMSolver::Impl::evaluate(const LMVector& q, State& s) {
  // problem.IKProblem.evaluate for frame goals (_evaluate_pose / _evaluate_frames)
  s.q = q;
  s.r.resize(dim);
  s.J.resize(dim, n);
  for (size_t k = 0; k < goals.size(); ++k) {
    const LMGoal& g = goals[k];
    const int a = goal_row[k];
    J6.setZero();
    pinocchio::computeFrameJacobian(model, data, q, g.frame, pinocchio::LOCAL_WORLD_ALIGNED, J6);
    const pinocchio::SE3& M = data.oMf[g.frame];
    if (g.offset) {  // a point of the frame: p + R o, J = J_lin − S(R o) J_ang (point_jacobian)
      const Eigen::Vector3d arm = M.rotation() * offset[k];
      s.r.segment<3>(a) = M.translation() + arm - p_target[k];
      const Eigen::Matrix3d S = pinocchio::skew(arm);
      for (int c = 0; c < n; ++c) {
        const int v = joints.active[c];
        s.J.block<3, 1>(a, c) = J6.block<3, 1>(0, v) - S * J6.block<3, 1>(3, v);
      }
    } else {
      s.r.segment<3>(a) = M.translation() - p_target[k];
      for (int c = 0; c < n; ++c) s.J.block<3, 1>(a, c) = J6.block<3, 1>(0, joints.active[c]);
    }
    if (g.rotation) {
      const Eigen::Matrix3d R_e = M.rotation() * R_target_T[k];
      s.r.segment<3>(a + 3) = pinocchio::log3(R_e);
      if (g.exact) {  // FrameTask.compute: ė = Jlog3(R_e)ᵀ ω
        Eigen::Matrix3d Jlog;
        pinocchio::Jlog3(R_e, Jlog);
        const Eigen::Matrix3d JlogT = Jlog.transpose();
        for (int c = 0; c < n; ++c) s.J.block<3, 1>(a + 3, c) = JlogT * J6.block<3, 1>(3, joints.active[c]);
      } else {
        for (int c = 0; c < n; ++c) s.J.block<3, 1>(a + 3, c) = J6.block<3, 1>(3, joints.active[c]);
      }
    }
  }
  if (sqrt_weights.size()) {
    s.J = sqrt_weights.asDiagonal() * s.J;
    s.e = s.r.cwiseProduct(sqrt_weights);
  } else {
    s.e = s.r;
  }
  s.G = s.e.dot(s.e);
}

bool LMSolver::Impl::converged(const LMVector& r, const double* G) const {
  // IKProblem.converged: every checked row within tol; G = ‖e‖² rules most misses out first
  if (!checked.empty()) {
    double worst = 0.0;
    for (int i : checked) worst = std::max(worst, std::abs(r[i]));
    return worst <= tol;
  }
  if (G && *G * r2_per_G > dim * tol2) return false;
  return r.cwiseAbs().maxCoeff() <= tol;
}

LMVector LMSolver::Impl::damped_step(const LMRows& J, const LMVector& e, double damping) {
  // solver.damped_step: argmin ‖J dq + e‖² + λ‖dq‖² in the smaller normal form, Cholesky (else least squares)
  const long m = J.rows();
  if (m <= J.cols()) {
    Matrix A = J * J.transpose();
    A.diagonal().array() += damping;
    llt.compute(A);
    LMVector y;
    if (llt.info() == Eigen::Success) {
      y = llt.solve(e);
    } else {
      y = Eigen::JacobiSVD<Matrix>(A, Eigen::ComputeThinU | Eigen::ComputeThinV).solve(e);
    }
    return -(J.transpose() * y);
  }
  Matrix A = J.transpose() * J;
  A.diagonal().array() += damping;
  const LMVector g = J.transpose() * e;
  llt.compute(A);
  if (llt.info() == Eigen::Success) return -llt.solve(g);
  return -Eigen::JacobiSVD<Matrix>(A, Eigen::ComputeThinU | Eigen::ComputeThinV).solve(g);
}

std::vector<int> LMSolver::Impl::move(const LMVector& q, const LMVector& dq, LMVector& q_new) {
  // JointSpace.move: q ⊕ dq, then the bounded coordinates within their limits (JointSpace._within):
  // a revolute one out of range turned by the multiple of 2π nearest the middle when that lands
  // inside, else clamped and reported (its step index) as blocked.
  if (joints.all_of_q) {
    q_new = q + dq;
  } else if (joints.vector_space) {
    q_new = q;
    for (int c = 0; c < n; ++c) q_new[joints.active_q[c]] += dq[c];
  } else {
    LMVector full = LMVector::Zero(model.nv);
    for (int c = 0; c < n; ++c) full[joints.active[c]] = dq[c];
    q_new.resize(model.nq);
    pinocchio::integrate(model, q, full, q_new);
  }
  std::vector<int> blocked;
  const size_t b = joints.bounded.size();
  for (size_t k = 0; k < b; ++k) {
    double& x = q_new[joints.bounded_q[k]];
    const double lo = joints.lower[k], hi = joints.upper[k];
    const double clamped = std::min(std::max(x, lo), hi);
    if (clamped == x) continue;
    if (joints.revolute[k]) {
      // Python's round(): half to even, as nearbyint in the default rounding mode
      const double turned = x + kTwoPi * std::nearbyint((middle[k] - x) / kTwoPi);
      if (lo <= turned && turned <= hi) {
        x = turned;
        continue;
      }
    }
    x = clamped;
    blocked.push_back(joints.bounded[k]);
  }
  return blocked;
}

std::vector<int> LMSolver::Impl::step_within_limits(const State& s, double damping, std::vector<int> held,
                                                    LMVector& q_new) {
  // solver.step_within_limits: coordinates held at a limit stay there while the gradient Jᵀe pushes
  // them outwards; those this step pushes past a limit are fixed there and the step re-solved.
  const LMRows* J = &s.J;
  LMRows masked;
  if (!held.empty()) {
    const LMVector gradient = s.J.transpose() * s.e;
    std::vector<int> kept;
    for (int i : held) {  // JointSpace.pushed_outwards: the sign of the bound multiplier
      const int k = bound_of_step[i];
      if (gradient[i] * (s.q[joints.bounded_q[k]] - middle[k]) < 0.0) kept.push_back(i);
    }
    held.swap(kept);
    if (!held.empty()) {
      masked = s.J;
      for (int i : held) masked.col(i).setZero();
      J = &masked;
    }
  }
  const std::vector<int> blocked = move(s.q, damped_step(*J, s.e, damping), q_new);
  if (blocked.empty()) return held;
  const size_t nb = blocked.size();
  LMVector fixed(nb);
  LMVector e = s.e;
  for (size_t j = 0; j < nb; ++j) {
    const int qi = joints.bounded_q[bound_of_step[blocked[j]]];
    fixed[j] = q_new[qi] - s.q[qi];  // the part of the step the blocked coordinate takes, up to its limit
  }
  LMVector pushed = LMVector::Zero(dim);  // J[:, blocked] fixed
  for (size_t j = 0; j < nb; ++j) pushed += s.J.col(blocked[j]) * fixed[j];
  e += pushed;
  held.insert(held.end(), blocked.begin(), blocked.end());
  masked = s.J;
  for (int i : held) masked.col(i).setZero();
  LMVector dq = damped_step(masked, e, damping);
  for (size_t j = 0; j < nb; ++j) dq[blocked[j]] = fixed[j];
  move(s.q, dq, q_new);
  return held;
}

bool LMSolver::Impl::unfold(const State& s, Budget& budget, State& out) {
  // solver.unfold: a move of unfold_step along the weakest right-singular vector of J, to the side of
  // lower error (the vector's sign: its largest component positive, as on the Python path)
  Eigen::JacobiSVD<Matrix> svd(Matrix(s.J), Eigen::ComputeFullV);
  LMVector v = svd.matrixV().col(std::min(s.J.rows(), s.J.cols()) - 1);
  Eigen::Index largest;
  v.cwiseAbs().maxCoeff(&largest);
  if (v[largest] < 0.0) v = -v;
  bool found = false;
  State trial;
  LMVector q_new;
  for (double sign : {1.0, -1.0}) {
    if (!budget.spend()) break;
    move(s.q, (sign * options.unfold_step) * v, q_new);
    evaluate(q_new, trial);
    if (!found || trial.G < out.G) {
      out = trial;
      found = true;
    }
  }
  return found;
}

State LMSolver::Impl::descend(State s, Budget& budget, double mu, const std::vector<LMVector>* avoid,
                                              bool& done) {
  // solver.descend, line for line
  double G_window = s.G;
  std::vector<int> held;
  long k = 0;
  bool stalled_before = false;
  State stalled_at;
  State trial;
  LMVector q_new;
  while (true) {
    if (converged(s.r, &s.G)) {
      done = true;
      return s;
    }
    if (!budget.spend()) break;
    ++k;
    std::vector<int> held_new = step_within_limits(s, mu * std::sqrt(s.G) + kMinDamping, held, q_new);
    evaluate(q_new, trial);
    bool stalled = false;
    if (trial.G < s.G) {
      std::swap(s, trial);
      held.swap(held_new);
      mu = std::max(mu * options.decrease, options.min_damping);
    } else {
      mu *= options.increase;
      stalled = mu > options.max_damping;  // steps keep failing: a local minimum or a singular neighbourhood
    }
    const bool near = s.G < options.near_error;
    if (k >= (near ? options.near_iterations : options.attempt_iterations)) break;
    if (k % options.stall_window == 0) {
      stalled = stalled || s.G > (near ? options.near_ratio : options.stall_ratio) * G_window;
      G_window = s.G;
      if (avoid && !stalled) {
        double nearest = kInf;
        for (const LMVector& a : *avoid) nearest = std::min(nearest, (a - s.q).cwiseAbs().maxCoeff());
        if (nearest < options.revisit_radius) break;  // an earlier descent ended next to here, short of the goal
      }
    }
    if (stalled) {
      if (!(near && held.empty() && options.unfold_step != 0.0 && !stalled_before)) break;
      stalled_before = true;
      stalled_at = s;
      State moved;
      if (!unfold(s, budget, moved)) break;
      std::swap(s, moved);
      mu = options.damping;
      G_window = s.G;
    }
  }
  if (stalled_before && stalled_at.G < s.G) s = stalled_at;
  done = converged(s.r, &s.G);
  return s;
}

LMVector LMSolver::Impl::start_scores(const LMRows& Q) {
  // IKProblem.start_scores for frame goals: Σ ‖p − p_t‖² over the frame origins (forward kinematics only)
  LMVector scores(Q.rows());
  LMVector q(model.nq);
  State s;
  for (long i = 0; i < Q.rows(); ++i) {
    q = Q.row(i).transpose();
    if (scores_by_error) {  // the Python path's task goals: G = ‖e‖²
      evaluate(q, s);
      scores[i] = s.G;
      continue;
    }
    pinocchio::forwardKinematics(model, data, q);
    double sum = 0.0;
    for (size_t k = 0; k < goals.size(); ++k) {
      const Eigen::Vector3d d = pinocchio::updateFramePlacement(model, data, goals[k].frame).translation() - p_target[k];
      for (int j = 0; j < 3; ++j) sum += d[j] * d[j];
    }
    scores[i] = sum;
  }
  return scores;
}

// ------------------------------------------------------------------ the public class
LMSolver::LMSolver(PyObject* model, const LMJoints& joints, const std::vector<LMGoal>& goals, const LMOptions& options)
    : impl_(std::make_unique<Impl>(python_model(model), joints, goals, options)) {}
LMSolver::~LMSolver() = default;
int LMSolver::dim() const { return impl_->dim; }
int LMSolver::nq() const { return impl_->model.nq; }

void LMSolver::set_target(int goal, const double* p, const double* R, const double* offset) {
  Impl& s = *impl_;
  if (goal < 0 || goal >= static_cast<int>(s.goals.size())) throw std::out_of_range("goal index out of range");
  const LMGoal& g = s.goals[goal];
  if (!p || (g.rotation && !R) || (g.offset && !offset)) throw std::invalid_argument("goal target incomplete");
  s.p_target[goal] = Eigen::Map<const Eigen::Vector3d>(p);
  if (g.rotation) s.R_target_T[goal] = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(R).transpose();
  if (g.offset) s.offset[goal] = Eigen::Map<const Eigen::Vector3d>(offset);
}

void LMSolver::set_rows(const LMVector& sqrt_weights, const std::vector<int>& checked, double tol) {
  Impl& s = *impl_;
  if (sqrt_weights.size() && sqrt_weights.size() != s.dim) throw std::invalid_argument("sqrt_weights must have size dim");
  for (int i : checked)
    if (i < 0 || i >= s.dim) throw std::invalid_argument("checked row out of range");
  s.sqrt_weights = sqrt_weights;
  s.checked = checked;
  s.tol = tol;
  s.tol2 = tol * tol;
  // ‖r‖² ≥ G / max(W): a lower bound of the residual from G
  s.r2_per_G = sqrt_weights.size() ? 1.0 / std::pow(sqrt_weights.maxCoeff(), 2) : 1.0;
}

void LMSolver::evaluate(const LMVector& q, LMVector& r, LMVector& e, LMRows& J) {
  if (q.size() != impl_->model.nq) throw std::invalid_argument("q must have size nq");
  State s;
  impl_->evaluate(q, s);
  r = s.r;
  e = s.e;
  J = s.J;
}

LMVector LMSolver::start_scores(const LMRows& Q) {
  if (Q.cols() != impl_->model.nq) throw std::invalid_argument("configurations must have nq columns");
  return impl_->start_scores(Q);
}

LMOutcome LMSolver::descend(const LMVector& q, double deadline, double max_iterations, long spent, double damping,
                            const LMRows& avoid) {
  Impl& s = *impl_;
  if (q.size() != s.model.nq) throw std::invalid_argument("q must have size nq");
  if (avoid.rows() && avoid.cols() != s.model.nq) throw std::invalid_argument("avoid must have nq columns");
  Budget budget{deadline, max_iterations, spent};
  std::vector<LMVector> rows;
  for (long i = 0; i < avoid.rows(); ++i) rows.push_back(avoid.row(i).transpose());
  State start;
  s.evaluate(q, start);
  LMOutcome out;
  State end = s.descend(std::move(start), budget, damping, avoid.rows() ? &rows : nullptr, out.converged);
  out.q = end.q;
  out.r = end.r;
  out.G = end.G;
  out.iterations = budget.iterations;
  return out;
}

LMOutcome LMSolver::solve(const LMVector& q0, double deadline, double max_iterations, const LMSampler& sample,
                          const LMAccept& accept) {
  // solve_ik's loop: the seed's descent, then restarts from the best of restart_candidates random
  // configurations until a descent converges (and is accepted) or the budget is spent
  Impl& s = *impl_;
  if (q0.size() != s.model.nq) throw std::invalid_argument("q0 must have size nq");
  Budget budget{deadline, max_iterations, 0};
  State state;
  s.evaluate(q0, state);
  bool converged = false;
  State result = s.descend(std::move(state), budget, s.options.seed_damping, nullptr, converged);
  LMOutcome out;
  bool has_best = false;
  std::vector<LMVector> failed;  // where the descents so far ended, short of the goals (or rejected)
  while (true) {
    const bool valid = !(converged && accept && !accept(result.q));
    if (!valid) {  // a solution the filter rejects (in collision): restart elsewhere
      ++out.rejected;
      converged = false;
    }
    if (!has_best || (valid && (out.best_rejected || result.G < out.G))) {
      out.q = result.q;
      out.r = result.r;
      out.G = result.G;
      out.converged = converged;
      out.best_rejected = !valid;
      has_best = true;
    }
    if (converged || budget.exhausted()) break;
    failed.push_back(result.q);
    if (!budget.spend()) break;  // the screening of the candidates counts as one iteration
    const LMRows candidates = sample();
    if (candidates.rows() < 1 || candidates.cols() != s.model.nq)
      throw std::invalid_argument("the restart sampler must return configurations of size nq");
    Eigen::Index best;
    s.start_scores(candidates).minCoeff(&best);
    s.evaluate(candidates.row(best).transpose(), state);
    ++out.restarts;
    result = s.descend(std::move(state), budget, s.options.damping,
                       s.options.revisit_radius > 0.0 ? &failed : nullptr, converged);
  }
  out.iterations = budget.iterations;
  return out;
}

}  // namespace ikt
