#include "collision_avoidance.hpp"

#include <pinocchio/algorithm/joint-configuration.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace ikt {

namespace {
// avoidance.py's constants (see its module doc)
constexpr double kMarginFactor = 1.5;
constexpr double kSlideFraction = 1.0;
constexpr double kMotionFraction = 0.1;
constexpr double kMarginDecay = 0.97;
constexpr double kRateMargin = 0.9;
constexpr double kInf = std::numeric_limits<double>::infinity();
}  // namespace

CollisionAvoidanceRows::CollisionAvoidanceRows(const pinocchio::Model& model, CollisionGeometry geometry,
                                               std::vector<int> rows, AvoidanceSettings settings)
    : distances_(model, std::move(geometry), std::move(rows), settings.influence_distance),
      settings_(std::move(settings)),
      separation_qp_(settings_.tolerance) {
  const AvoidanceSettings& s = settings_;
  const int n = static_cast<int>(s.q_index.size());
  if (s.velocity_limit.size() != model.nv) throw std::invalid_argument("velocity_limit must have size nv");
  if (static_cast<int>(s.v_index.size()) != n || s.lower.size() != n || s.upper.size() != n)
    throw std::invalid_argument("limits: q_index, v_index, lower and upper differ in size");
  for (int k = 0; k < n; ++k)
    if (s.q_index[k] < 0 || s.q_index[k] >= model.nq || s.v_index[k] < 0 || s.v_index[k] >= model.nv)
      throw std::invalid_argument("limits: index out of range");
  if (!(s.safety_distance >= 0.0 && s.influence_distance > s.safety_distance && s.approach_speed > 0.0))
    throw std::invalid_argument("need 0 <= safety_distance < influence_distance and approach_speed > 0");
  margin_ = Eigen::VectorXd::Zero(distances_.n_pairs());
}

void CollisionAvoidanceRows::update_margins(const pinocchio::Data& data, const Eigen::VectorXd& q, double dt,
                                            const NearPairs& now) {
  // m_k ← max(0.97 m_k, 1.5 · shortfall below the last prediction, the witness points' slide,
  // 0.1 · the motion bound of the last step), over the pairs near at both calls; a motion no
  // step of dt could make (a new start) teaches nothing
  margin_ *= kMarginDecay;
  const NearPairs& then = last_;
  if (!has_previous_ || now.size() == 0 || then.size() == 0) return;
  const int nv = distances_.nv();
  Eigen::VectorXd step(nv);
  pinocchio::difference(distances_.model(), previous_q_, q, step);
  for (int i = 0; i < nv; ++i)
    if (std::abs(step[i]) > settings_.velocity_limit[i] * (1.001 * dt) + 1e-12) return;
  const Eigen::VectorXd abs_step = step.cwiseAbs();
  int a = 0, b = 0;  // both index lists ascend: walk them together
  while (a < now.size() && b < then.size()) {
    if (now.index[a] < then.index[b]) {
      ++a;
      continue;
    }
    if (now.index[a] > then.index[b]) {
      ++b;
      continue;
    }
    const int pair = now.index[a];
    const double shortfall = then.distance[b] + then.jacobian.row(b).dot(step) - now.distance[a];
    Eigen::Vector3d moved = Eigen::Vector3d::Zero();  // relative displacement of the material witness points
    for (int side = 0; side < 2; ++side) {
      const int j = side ? distances_.joint_b(pair) : distances_.joint_a(pair);
      const Eigen::Vector3d p = (side ? then.point_b : then.point_a).row(b).transpose();
      const pinocchio::SE3& before = previous_placements_[j];
      const pinocchio::SE3& after = data.oMi[j];
      const Eigen::Vector3d local = before.rotation().transpose() * (p - before.translation());
      const Eigen::Vector3d displacement = after.rotation() * local + after.translation() - p;
      if (side) moved -= displacement; else moved += displacement;
    }
    const Eigen::Vector3d n = then.normal.row(b).transpose();
    const double slide = (moved - moved.dot(n) * n).norm();
    const double motion = std::max(kSlideFraction * slide, kMotionFraction * distances_.motion_bound(pair, abs_step));
    margin_[pair] = std::max(margin_[pair], std::max(kMarginFactor * shortfall, motion));
    ++a;
    ++b;
  }
}

void CollisionAvoidanceRows::rows(const pinocchio::Data& data, const Eigen::VectorXd& q, double dt) {
  RowMatrixXd& G = G_;
  Eigen::VectorXd& h = h_;
  NearPairs near = distances_.compute(data, q);
  distances_.jacobian(data, near);
  update_margins(data, q, dt, near);
  last_ = std::move(near);
  has_previous_ = true;
  previous_q_ = q;
  previous_placements_.assign(data.oMi.begin(), data.oMi.end());
  const NearPairs& n = last_;
  const int K = n.size(), nv = distances_.nv();
  G.resize(K, nv);
  h.resize(K);
  if (K == 0) return;
  const AvoidanceSettings& s = settings_;
  const double rate = std::min(s.approach_speed / (s.influence_distance - s.safety_distance), 1.0 / dt);  // 1/s
  std::vector<int> inside;
  Eigen::VectorXd wanted(K);
  for (int row = 0; row < K; ++row) {
    const int pair = n.index[row];
    const double m = distances_.environment(pair) ? margin_[pair] : std::min(margin_[pair], s.self_margin_cap);
    const double gap = n.distance[row] - s.safety_distance - m;  // what the first-order step may still close (m)
    h[row] = rate * gap;
    G.row(row) = -n.jacobian.row(row);
    if (gap < 0.0) {  // within the margin of d_s, or below: pushed back out
      wanted[static_cast<int>(inside.size())] = std::min(-gap / dt, s.approach_speed);
      inside.push_back(row);
    }
  }
  if (!inside.empty()) separate(q, dt, inside, wanted.head(static_cast<int>(inside.size())), G, h);
}

void CollisionAvoidanceRows::separate(const Eigen::VectorXd& q, double dt, const std::vector<int>& inside,
                                      const Eigen::VectorXd& wanted, RowMatrixXd& G, Eigen::VectorXd& h) {
  // v* = argmin ‖J_P v − s‖² + μ‖v‖²  s.t. J_P v ≥ 0, the other pairs' rows, the velocity limits
  // and the joint-limit box (gain 1); the rows then require ḋ_k ≥ 0.9 min(J_k v*, s_k)
  const AvoidanceSettings& s = settings_;
  const int nv = distances_.nv(), P = static_cast<int>(inside.size()), K = static_cast<int>(h.size());
  Eigen::MatrixXd J(P, nv);
  std::vector<bool> is_inside(K, false);
  for (int r = 0; r < P; ++r) {
    J.row(r) = -G.row(inside[r]);
    is_inside[inside[r]] = true;
  }
  Eigen::VectorXd lower = -s.velocity_limit, upper = s.velocity_limit;
  Eigen::VectorXd box_lower = Eigen::VectorXd::Constant(nv, -kInf), box_upper = Eigen::VectorXd::Constant(nv, kInf);
  const double scale = 1.0 / dt;
  for (size_t k = 0; k < s.q_index.size(); ++k) {
    const double x = q[s.q_index[k]];
    box_lower[s.v_index[k]] = std::min((s.lower[k] - x) * scale, 0.0);
    box_upper[s.v_index[k]] = std::max((s.upper[k] - x) * scale, 0.0);
  }
  lower = box_lower.cwiseMax(lower);
  upper = box_upper.cwiseMin(upper);
  Eigen::MatrixXd H = J.transpose() * J;
  H.diagonal().array() += 1e-6 * std::max(H.diagonal().maxCoeff(), 1e-12);
  const Eigen::VectorXd c = -(J.transpose() * wanted);
  Eigen::MatrixXd G_all(K, nv);  // −J_P, then the other pairs' rows
  Eigen::VectorXd g_upper(K);
  for (int r = 0; r < P; ++r) {
    G_all.row(r) = -J.row(r);
    g_upper[r] = 0.0;
  }
  for (int row = 0, r = P; row < K; ++row)
    if (!is_inside[row]) {
      G_all.row(r) = G.row(row);
      g_upper[r++] = h[row];
    }
  const Eigen::VectorXd g_lower = Eigen::VectorXd::Constant(K, -kInf);
  Eigen::VectorXd x;
  const QPStatus status = separation_qp_.solve(H, c, Eigen::MatrixXd(0, nv), Eigen::VectorXd(0), G_all, g_lower,
                                                g_upper, lower, upper, x);
  const bool usable = status == QPStatus::Solved && x.size() == nv && x.allFinite();
  for (int r = 0; r < P; ++r) {
    double rate = 0.0;  // hold where nothing was found: v = 0 satisfies ḋ ≥ 0 and every other row
    if (usable) {
      // a little less than v* reaches, and nothing where it reaches next to nothing: nearly
      // opposed rows then keep slack, which active-set solvers need to not cycle
      rate = kRateMargin * std::min(std::max(J.row(r).dot(x), 0.0), wanted[r]);
      if (!(rate > 1e-3 * wanted[r])) rate = 0.0;
    }
    h[inside[r]] = -rate;
  }
}

bool CollisionAvoidanceRows::holds(const pinocchio::Data& data, const Eigen::VectorXd& q_next) {
  const NearPairs& now = distances_.compute(data, q_next);
  bool deep = false;
  for (int row = 0; row < now.size(); ++row) deep = deep || now.distance[row] < 0.0;
  if (!deep) return true;
  if (last_.size() == 0) return false;
  for (int row = 0; row < now.size(); ++row) {
    if (!(now.distance[row] < 0.0)) continue;
    const auto at = std::lower_bound(last_.index.begin(), last_.index.end(), now.index[row]);
    const double was = at != last_.index.end() && *at == now.index[row] ? last_.distance[at - last_.index.begin()] : 0.0;
    if (!(now.distance[row] >= std::min(0.0, was) - 1e-9)) return false;
  }
  return true;
}

}  // namespace ikt
