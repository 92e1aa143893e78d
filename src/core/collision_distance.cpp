#include "collision_distance.hpp"

#include <pinocchio/algorithm/geometry.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/collision/distance.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace ikt {

namespace {
// distance.py's constants
constexpr double kGjkTolerance = 1e-10;
constexpr double kInf = std::numeric_limits<double>::infinity();
}  // namespace

CollisionDistances::CollisionDistances(const pinocchio::Model& model, CollisionGeometry geometry,
                                       std::vector<int> rows, double activation_distance)
    : model_(model), geometry_(std::move(geometry)), data_(geometry_.model), rows_(std::move(rows)),
      activation_(activation_distance) {
  const CollisionGeometry& g = geometry_;
  const int P = n_pairs(), G = static_cast<int>(g.model.ngeoms), O = G - g.n_robot_geometries;
  if (g.weights.rows() != P || g.weights.cols() != model_.nv) throw std::invalid_argument("weights must be pairs x nv");
  if (g.radius.size() != G || g.centre.rows() != G || g.centre.cols() != 3)
    throw std::invalid_argument("radius and centre must have one entry per geometry object");
  if (g.box_min.rows() != O || g.box_max.rows() != O || g.extent.size() != O)
    throw std::invalid_argument("box_min, box_max and extent must have one entry per obstacle");
  for (int k : rows_)
    if (k < 0 || k >= P) throw std::invalid_argument("pair row out of range");
  for (auto& request : data_.distanceRequests) {  // as distance.py: coal's default 1e-6 leaves noise,
    request.gjk_tolerance = kGjkTolerance;        // and GJK starts from the pair's last answer
    request.epa_tolerance = kGjkTolerance;
    request.gjk_initial_guess = coal::GJKInitialGuess::CachedGuess;
  }
  sparse_weights_.resize(P);
  for (int k = 0; k < P; ++k)
    for (int i = 0; i < model_.nv; ++i)
      if (g.weights(k, i) != 0.0) sparse_weights_[k].emplace_back(i, g.weights(k, i));
  for (int o = 0; o < O; ++o) obstacle_pose_.push_back(g.model.geometryObjects[g.n_robot_geometries + o].placement);
  lower_ = Eigen::VectorXd::Constant(P, -kInf);
  exact_ = Eigen::VectorXd::Constant(P, -kInf);
  exact_pose_.assign(P, pinocchio::SE3::Identity());
  object_extent_ = g.centre.rowwise().norm() + g.radius;
  world_centre_ = g.centre;
  for (int o = 0; o < O; ++o)
    world_centre_.row(g.n_robot_geometries + o) = obstacle_pose_[o].act(Eigen::Vector3d(g.centre.row(g.n_robot_geometries + o))).transpose();
}

void CollisionDistances::move_obstacle(int obstacle, const pinocchio::SE3& placement) {
  CollisionGeometry& g = geometry_;
  const int O = static_cast<int>(obstacle_pose_.size());
  if (obstacle < 0 || obstacle >= O) throw std::out_of_range("obstacle index out of range");
  const int object = g.n_robot_geometries + obstacle;
  g.model.geometryObjects[object].placement = placement;
  world_centre_.row(object) = placement.act(Eigen::Vector3d(g.centre.row(object))).transpose();
  if (bounded_) {  // |Δx| ≤ |Δt| + 2 sin(θ/2) |x_local| (motion_bound.placement_displacement)
    const pinocchio::SE3& old = obstacle_pose_[obstacle];
    const Eigen::Matrix3d dR = placement.rotation() * old.rotation().transpose();
    const double chord = std::sqrt(std::max(3.0 - dR.trace(), 0.0));
    const double moved = (placement.translation() - old.translation()).norm() + chord * g.extent[obstacle];
    for (int k = g.n_self_pairs; k < n_pairs(); ++k)
      if (static_cast<int>(g.model.collisionPairs[k].second) == object) lower_[k] -= moved;
  }
  obstacle_pose_[obstacle] = placement;
  cached_ = false;
}

double CollisionDistances::motion_bound(int pair, const Eigen::VectorXd& abs_step) const {
  double bound = 0.0;
  for (const auto& [i, w] : sparse_weights_[pair]) bound += w * abs_step[i];
  return bound;
}

void CollisionDistances::advance_bounds(const Eigen::VectorXd& q) {
  if (bounded_) {
    Eigen::VectorXd step(model_.nv);
    pinocchio::difference(model_, bound_q_, q, step);
    step = step.cwiseAbs();
    for (int k : rows_) lower_[k] -= motion_bound(k, step);
  } else {
    lower_.setConstant(-kInf);
    bounded_ = true;
  }
  bound_q_ = q;
}

void CollisionDistances::update_centres(const pinocchio::Data& data) {
  const CollisionGeometry& g = geometry_;
  for (int o = 0; o < g.n_robot_geometries; ++o) {
    const int j = joint(o);
    if (j > 0) world_centre_.row(o) = data.oMi[j].act(Eigen::Vector3d(g.centre.row(o))).transpose();
  }
}

const pinocchio::SE3& CollisionDistances::frame(const pinocchio::Data& data, int object) const {
  const int o = object - geometry_.n_robot_geometries;
  return o >= 0 ? obstacle_pose_[o] : data.oMi[joint(object)];
}

void CollisionDistances::candidates(const pinocchio::Data& data, std::vector<int>& out) {
  out.clear();
  if (!std::isfinite(activation_)) {
    out = rows_;
    return;
  }
  for (int k : rows_)
    if (lower_[k] < activation_) out.push_back(k);
  // Where the motion bound leaves a pair, two more lower bounds (distance.py takes the first from
  // 24 rows on, where it costs less than coal; here it always does): the gap between bounding
  // spheres |c_a − c_b| − r_a − r_b (for an obstacle, also the gap between the robot sphere and
  // the obstacle's own box: a table's sphere is useless); and the distance at the pair's last coal
  // call minus how far b's points can have moved relative to a since, |Δt| + 2 sin(θ/2) e_b with
  // (θ, Δt) the change of b's pose in a's frame (motion_bound.placement_displacement).
  update_centres(data);
  const CollisionGeometry& g = geometry_;
  int kept = 0;
  for (int k : out) {
    const int a = static_cast<int>(g.model.collisionPairs[k].first), b = static_cast<int>(g.model.collisionPairs[k].second);
    double gap = (world_centre_.row(a) - world_centre_.row(b)).norm() - (g.radius[a] + g.radius[b]);
    if (exact_[k] > -kInf) {
      const pinocchio::SE3 now = frame(data, a).actInv(frame(data, b));
      const pinocchio::SE3& then = exact_pose_[k];
      const double chord = std::sqrt(std::max(3.0 - (now.rotation() * then.rotation().transpose()).trace(), 0.0));
      gap = std::max(gap, exact_[k] - ((now.translation() - then.translation()).norm() + chord * object_extent_[b]));
    }
    if (k >= g.n_self_pairs) {
      const int o = b - g.n_robot_geometries;
      const pinocchio::SE3& pose = obstacle_pose_[o];
      const Eigen::Vector3d local = pose.rotation().transpose() * (world_centre_.row(a).transpose() - pose.translation());
      const Eigen::Vector3d outside = local - local.cwiseMax(g.box_min.row(o).transpose()).cwiseMin(g.box_max.row(o).transpose());
      gap = std::max(gap, outside.norm() - g.radius[a]);
    }
    lower_[k] = std::max(lower_[k], gap);
    if (lower_[k] < activation_) out[kept++] = k;
  }
  out.resize(kept);
}

void CollisionDistances::repair(int row, int pair) {
  // coal's EPA can fail in deep penetration (−DBL_MAX) and a normal be degenerate at exact contact:
  // the bounding-sphere estimate instead (a lower bound of the distance), finite numbers
  const CollisionGeometry& g = geometry_;
  const int a = static_cast<int>(g.model.collisionPairs[pair].first), b = static_cast<int>(g.model.collisionPairs[pair].second);
  const Eigen::Vector3d delta = (world_centre_.row(b) - world_centre_.row(a)).transpose();
  const double length = delta.norm();
  const Eigen::Vector3d n = length > 1e-12 ? Eigen::Vector3d(delta / std::max(length, 1e-12)) : Eigen::Vector3d(0.0, 0.0, 1.0);
  near_.distance[row] = length - g.radius[a] - g.radius[b];
  near_.point_a.row(row) = world_centre_.row(a) + g.radius[a] * n.transpose();
  near_.normal.row(row) = n.transpose();
}

const NearPairs& CollisionDistances::compute(const pinocchio::Data& data, const Eigen::VectorXd& q) {
  if (cached_ && q.size() == cached_q_.size() && (q - cached_q_).cwiseAbs().maxCoeff() <= 1e-12) return near_;
  advance_bounds(q);
  candidates(data, scratch_);
  const CollisionGeometry& g = geometry_;
  NearPairs& near = near_;
  near.index.clear();
  if (!scratch_.empty()) pinocchio::updateGeometryPlacements(model_, data, g.model, data_);
  const int most = static_cast<int>(scratch_.size());
  near.distance.resize(most);
  near.point_a.resize(most, 3);
  near.normal.resize(most, 3);
  std::vector<int> bad;
  for (int k : scratch_) {
    const coal::DistanceResult& res = pinocchio::computeDistance(g.model, data_, k);
    data_.distanceRequests[k].updateGuess(res);
    ++distance_calls_;
    const double d = res.min_distance;
    lower_[k] = d;
    exact_[k] = d == d ? d : -kInf;
    exact_pose_[k] = frame(data, static_cast<int>(g.model.collisionPairs[k].first))
                         .actInv(frame(data, static_cast<int>(g.model.collisionPairs[k].second)));
    if (d < activation_ || d != d) {  // NaN is kept, for repair
      const int row = near.size();
      const Eigen::Vector3d n = res.normal, p = res.nearest_points[0];
      const int a = static_cast<int>(g.model.collisionPairs[k].first), b = static_cast<int>(g.model.collisionPairs[k].second);
      if (!(d > -(g.radius[a] + g.radius[b]) && std::abs(n.dot(n) - 1.0) < 1e-6 && p.dot(p) < 1e12)) bad.push_back(row);
      near.index.push_back(k);
      near.distance[row] = d;
      near.point_a.row(row) = p.transpose();
      near.normal.row(row) = n.transpose();
    }
  }
  const int K = near.size();
  near.distance.conservativeResize(K);
  near.point_a.conservativeResize(K, 3);
  near.normal.conservativeResize(K, 3);
  if (!bad.empty()) {
    update_centres(data);
    for (int row : bad) repair(row, near.index[row]);
    for (int row = 0; row < K; ++row) lower_[near.index[row]] = near.distance[row];
    for (int row : bad) exact_[near.index[row]] = near.distance[row];  // (a lower bound there)
  }
  near.point_b = near.point_a;
  for (int row = 0; row < K; ++row) near.point_b.row(row) += near.distance[row] * near.normal.row(row);
  near.jacobian.resize(0, model_.nv);
  cached_q_ = q;
  cached_ = true;
  return near;
}

void CollisionDistances::jacobian(const pinocchio::Data& data, NearPairs& near) const {
  // With the WORLD joint Jacobian (spatial velocity at the world origin), a point p on joint j
  // moves at v + ω × p, so nᵀ J_p = nᵀ J_lin + (p × n)ᵀ J_ang over the coordinates supporting j.
  const int K = near.size();
  near.jacobian.setZero(K, model_.nv);
  for (int row = 0; row < K; ++row) {
    const Eigen::Vector3d n = near.normal.row(row).transpose();
    const int pair = near.index[row];
    for (int side = 1; side >= 0; --side) {  // b first: J_d = (rates_b − 0) − rates_a, as distance.py
      const int j = side ? joint_b(pair) : joint_a(pair);
      if (j == 0) continue;
      const Eigen::Vector3d p = (side ? near.point_b : near.point_a).row(row).transpose();
      const Eigen::Vector3d moment = p.cross(n);
      const double sign = side ? 1.0 : -1.0;
      for (int k : model_.supports[j]) {
        if (k == 0) continue;
        const int start = model_.idx_vs[k], count = model_.nvs[k];
        for (int c = start; c < start + count; ++c) {
          const double rate = n.dot(data.J.col(c).head<3>()) + moment.dot(data.J.col(c).tail<3>());
          near.jacobian(row, c) += sign * rate;
        }
      }
    }
  }
}

}  // namespace ikt

// ------------------------------------------------------------------ from Python
#include <boost/python.hpp>

namespace ikt {
namespace {
template <typename T>
T copy_from_python(PyObject* object, const char* what) {
  namespace bp = boost::python;
  bp::object handle{bp::handle<>(bp::borrowed(object))};
  bp::extract<const T&> value(handle);
  if (!value.check()) throw std::invalid_argument(std::string("expected a ") + what);
  return value();  // a copy: the core keeps no reference into Python's object (shapes are shared)
}
}  // namespace

pinocchio::Model copy_python_model(PyObject* object) { return copy_from_python<pinocchio::Model>(object, "pinocchio.Model"); }
pinocchio::GeometryModel copy_python_geometry_model(PyObject* object) {
  return copy_from_python<pinocchio::GeometryModel>(object, "pinocchio.GeometryModel");
}
}  // namespace ikt
