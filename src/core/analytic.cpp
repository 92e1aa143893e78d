#include "analytic.hpp"

// The pinocchio.Model that Python holds is read through the boost::python converters that the
// `pin` wheel's bindings registered (as weighted_step.cpp does).
#include <boost/python.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/spatial.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>

#include <Eigen/SVD>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

namespace ikt {

namespace {
constexpr double kTwoPi = 2.0 * M_PI;  // joints.py's TWO_PI
constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kAtLimit = 1e-12;  // EAIK's angles at a limit (AnalyticIK._lower_tol)
constexpr double kRcond = 1e-10;    // AnalyticIK.polish's lstsq cutoff

pinocchio::Model copy_model(PyObject* object) {
  namespace bp = boost::python;
  bp::object handle{bp::handle<>(bp::borrowed(object))};
  bp::extract<const pinocchio::Model&> model(handle);
  if (!model.check()) throw std::invalid_argument("expected a pinocchio.Model");
  return model();
}
}  // namespace

struct BranchSelect::Impl {
  pinocchio::Model model;
  pinocchio::Data data;
  int frame;
  std::vector<int> q_index, v_index;
  std::vector<bool> continuous;
  bool any_continuous;
  Eigen::VectorXd lower, upper, lower_tol, upper_tol;
  double polish_error, polish_window, same_branch;
  int polish_steps, n;
  // scratch
  pinocchio::Data::Matrix6x J;
  Eigen::Matrix<double, 6, Eigen::Dynamic> J_chain;

  Impl(PyObject* m, int f, const std::vector<int>& qi, const std::vector<int>& vi, const std::vector<bool>& c,
       const Eigen::VectorXd& lo, const Eigen::VectorXd& hi, double pe, double pw, int ps, double sb)
      : model(copy_model(m)), data(model), frame(f), q_index(qi), v_index(vi), continuous(c), lower(lo), upper(hi),
        polish_error(pe), polish_window(pw), same_branch(sb), polish_steps(ps), n(static_cast<int>(qi.size())) {
    if (vi.size() != qi.size() || c.size() != qi.size() || lo.size() != n || hi.size() != n)
      throw std::invalid_argument("BranchSelect: q_index, v_index, continuous, lower and upper differ in size");
    if (f < 0 || f >= static_cast<int>(model.nframes)) throw std::invalid_argument("BranchSelect: no such frame");
    any_continuous = std::any_of(c.begin(), c.end(), [](bool b) { return b; });
    lower_tol = lower.array() - kAtLimit;
    upper_tol = upper.array() + kAtLimit;
    J.setZero(6, model.nv);
    J_chain.resize(6, n);
  }

  /// `reference` with the chain's joints at `angles` (AnalyticIK.configuration).
  void configuration(const double* angles, const Eigen::VectorXd& reference, Eigen::Ref<Eigen::VectorXd> q) const {
    q = reference;
    for (int k = 0; k < n; ++k) {
      if (continuous[k]) {
        q[q_index[k]] = std::cos(angles[k]);
        q[q_index[k] + 1] = std::sin(angles[k]);
      } else {
        q[q_index[k]] = angles[k];
      }
    }
  }

  void angles_of(const Eigen::VectorXd& q, Eigen::VectorXd& angles) const {
    for (int k = 0; k < n; ++k)
      angles[k] = continuous[k] ? std::atan2(q[q_index[k] + 1], q[q_index[k]]) : q[q_index[k]];
  }

  /// TRAC-IK's six error components at the frame placement in data (AnalyticIK.residual).
  Eigen::Matrix<double, 6, 1> residual_at_placement(const double* target) const {
    const pinocchio::SE3& M = data.oMf[frame];
    Eigen::Matrix3d R_target;  // target: 4 x 4 row-major
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) R_target(i, j) = target[4 * i + j];
    Eigen::Matrix<double, 6, 1> r;
    for (int i = 0; i < 3; ++i) r[i] = M.translation()[i] - target[4 * i + 3];
    r.tail<3>() = pinocchio::log3(Eigen::Matrix3d(M.rotation() * R_target.transpose()));
    return r;
  }

  Eigen::Matrix<double, 6, 1> residual(const Eigen::VectorXd& q, const double* target) {
    pinocchio::forwardKinematics(model, data, q);
    pinocchio::updateFramePlacement(model, data, frame);
    return residual_at_placement(target);
  }

  static double largest(const Eigen::Matrix<double, 6, 1>& r) { return r.cwiseAbs().maxCoeff(); }

  /// Gauss-Newton steps on the chain's joints (AnalyticIK.polish): q updated in place, its error returned.
  double polish(Eigen::VectorXd& q, const double* target, double err) {
    Eigen::VectorXd angles(n), q_new(q.size());
    for (int step = 0; step < polish_steps; ++step) {
      if (err <= polish_error) break;
      J.setZero();
      pinocchio::computeFrameJacobian(model, data, q, frame, pinocchio::LOCAL_WORLD_ALIGNED, J);
      const Eigen::Matrix<double, 6, 1> r = residual_at_placement(target);
      for (int k = 0; k < n; ++k) J_chain.col(k) = J.col(v_index[k]);
      Eigen::JacobiSVD<Eigen::MatrixXd> svd(J_chain, Eigen::ComputeThinU | Eigen::ComputeThinV);
      svd.setThreshold(kRcond);
      const Eigen::VectorXd dq = svd.solve(r);
      angles_of(q, angles);
      angles -= dq;
      configuration(angles.data(), q, q_new);
      const double err_new = largest(residual(q_new, target));
      if (err_new >= err) break;
      q = q_new;
      err = err_new;
    }
    return err;
  }

  bool same(const double* a, const double* b) const {
    for (int k = 0; k < n; ++k) {
      const double d = std::fmod(std::abs(a[k] - b[k]), kTwoPi);
      if (std::min(d, kTwoPi - d) > same_branch) return false;
    }
    return true;
  }
};

BranchSelect::BranchSelect(PyObject* model, int frame, const std::vector<int>& q_index,
                           const std::vector<int>& v_index, const std::vector<bool>& continuous,
                           const Eigen::VectorXd& lower, const Eigen::VectorXd& upper, double polish_error,
                           double polish_window, int polish_steps, double same_branch)
    : impl_(std::make_unique<Impl>(model, frame, q_index, v_index, continuous, lower, upper, polish_error,
                                   polish_window, polish_steps, same_branch)) {}
BranchSelect::~BranchSelect() = default;
int BranchSelect::n() const { return impl_->n; }
int BranchSelect::nq() const { return impl_->model.nq; }

void BranchSelect::select(const double* Q, int rows, const bool* least_squares, const Eigen::VectorXd& ref,
                          const Eigen::VectorXd& reference, const double* target, double tol, bool nearest_only,
                          bool check_flagged, bool keep_residual, BranchSet& out) {
  Impl& s = *impl_;
  const int n = s.n, nq = s.model.nq;
  if (ref.size() != n || reference.size() != nq) throw std::invalid_argument("BranchSelect.select: wrong sizes");
  out.exact = out.outside = 0;
  out.residual = kInf;
  out.nearest.resize(0);
  out.angles.resize(0, n);
  out.q.resize(0, nq);
  out.residuals.resize(0, 6);
  out.errors.resize(0);
  out.distances.resize(0);
  if (rows == 0) return;
  // AnalyticIK.into_limits: the 2π representative nearest the reference, then within the limits.
  AnalyticRows A(rows, n);
  std::vector<char> inside(rows), exact_row(rows);
  Eigen::VectorXd distance(rows);
  bool any = false;
  for (int i = 0; i < rows; ++i) {
    bool in = true;
    double d2 = 0.0;
    for (int k = 0; k < n; ++k) {
      const double a = Q[i * n + k];
      double x = a + kTwoPi * std::nearbyint((ref[k] - a) * (1.0 / kTwoPi));
      if (x > s.upper[k]) x -= kTwoPi;
      if (x < s.lower[k]) x += kTwoPi;
      in = in && x >= s.lower_tol[k] && x <= s.upper_tol[k];
      A(i, k) = x;
      d2 += (x - ref[k]) * (x - ref[k]);
    }
    exact_row[i] = !least_squares[i];
    if (!check_flagged) in = in && exact_row[i];
    inside[i] = in;
    distance[i] = d2;
    out.exact += exact_row[i];
    out.outside += exact_row[i] && !in;
    any = any || in;
  }
  if (!any) return;
  std::vector<int> order(rows);
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return distance[a] < distance[b]; });
  std::vector<int> kept_rows;  // rows of A kept (their angles before any polish: the dedup key)
  std::vector<Eigen::VectorXd> angles_kept, q_kept;
  std::vector<Eigen::Matrix<double, 6, 1>> r_kept;
  std::vector<double> err_kept, dist_kept;
  Eigen::VectorXd q(nq), angles(n);
  for (int k : order) {
    if (!inside[k]) continue;
    const double* row = A.data() + k * n;
    bool copy = false;
    for (int other : kept_rows) copy = copy || s.same(row, A.data() + other * n);
    if (copy) continue;  // a copy of a branch (EAIK at a singularity): the nearest one is kept
    s.configuration(row, reference, q);
    Eigen::Matrix<double, 6, 1> r = s.residual(q, target);
    double err = Impl::largest(r);
    bool polished = false;
    if (err > s.polish_error && (exact_row[k] || err < s.polish_window)) {
      s.polish(q, target, err);
      s.angles_of(q, angles);
      angles = angles.cwiseMax(s.lower).cwiseMin(s.upper);  // a polish may step past a limit
      s.configuration(angles.data(), reference, q);
      r = s.residual(q, target);
      err = Impl::largest(r);
      polished = true;
    } else {
      angles = Eigen::Map<const Eigen::VectorXd>(row, n);
    }
    if (err > tol) {
      out.exact -= exact_row[k] != 0;
      if (!exact_row[k] && keep_residual && err < out.residual) {
        out.residual = err;
        out.nearest = q;
      }
      continue;
    }
    out.exact += exact_row[k] == 0;
    kept_rows.push_back(k);
    angles_kept.push_back(angles);
    q_kept.push_back(q);
    r_kept.push_back(r);
    err_kept.push_back(err);
    dist_kept.push_back(polished ? std::sqrt((angles - ref).squaredNorm()) : std::sqrt(distance[k]));
    if (nearest_only) break;
  }
  const int m = static_cast<int>(q_kept.size());
  out.angles.resize(m, n);
  out.q.resize(m, nq);
  out.residuals.resize(m, 6);
  out.errors.resize(m);
  out.distances.resize(m);
  for (int i = 0; i < m; ++i) {
    out.angles.row(i) = angles_kept[i].transpose();
    out.q.row(i) = q_kept[i].transpose();
    out.residuals.row(i) = r_kept[i].transpose();
    out.errors[i] = err_kept[i];
    out.distances[i] = dist_kept[i];
  }
}

}  // namespace ikt
