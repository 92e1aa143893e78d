// The pairs near contact in C++: the broad phase (distance lower bounds lowered by the motion bound,
// raised by bounding spheres and obstacle boxes), coal's distance calls (through Pinocchio's
// GeometryData, as pin.computeDistance on the Python path), the witness points and the distance
// Jacobians J_d = nᵀ (J_{p_b} − J_{p_a}). It mirrors ik_toolkit/collision/distance.py (the
// reference, CollisionModel.compute) operation for operation.
#pragma once

// Pinocchio's collision headers need these (pinocchio_default's and coal's compile definitions:
// lib/cmake/pinocchio/pinocchioTargets.cmake, lib/cmake/coal/coalTargets.cmake); only the
// collision translation units include this header.
#ifndef PINOCCHIO_WITH_COLLISION
#define PINOCCHIO_WITH_COLLISION
#endif
#ifndef PINOCCHIO_WITH_HPP_FCL
#define PINOCCHIO_WITH_HPP_FCL
#endif
#ifndef COAL_HAS_OCTOMAP
#define COAL_HAS_OCTOMAP
#define COAL_HAVE_OCTOMAP
#define OCTOMAP_MAJOR_VERSION 1
#define OCTOMAP_MINOR_VERSION 10
#define OCTOMAP_PATCH_VERSION 0
#endif

#include <Python.h>

#include <pinocchio/geometry.hpp>
#include <pinocchio/multibody.hpp>

#include <Eigen/Core>

#include <vector>

namespace ikt {

using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

/// The pairs nearer than the activation distance at one configuration (PairDistances, K rows).
struct NearPairs {
  std::vector<int> index;        // pair index in the geometry model's collision pairs
  Eigen::VectorXd distance;      // signed d (m), < 0 in penetration
  RowMatrixXd point_a, point_b;  // K x 3 witness points (world, m), p_b = p_a + d n
  RowMatrixXd normal;            // K x 3 unit normals from a towards b
  RowMatrixXd jacobian;          // K x nv, ∂d/∂q
  int size() const { return static_cast<int>(index.size()); }
};

/// What CollisionModel knows of its geometry, as arrays (distance.py computes them once).
struct CollisionGeometry {
  pinocchio::GeometryModel model;  // simplified robot objects, then one per obstacle; their pairs
  int n_robot_geometries = 0;      // objects before the obstacles
  int n_self_pairs = 0;            // self pairs come first, then robot–obstacle pairs
  RowMatrixXd weights;             // P x nv: the motion bound w of every pair (motion_bound.py)
  Eigen::VectorXd radius;          // per object: bounding-sphere radius (m)
  RowMatrixXd centre;              // per object x 3: sphere centre, in the parent joint's frame (obstacles: own frame)
  RowMatrixXd box_min, box_max;    // per obstacle x 3: its local axis-aligned box
  Eigen::VectorXd extent;          // per obstacle: |centre| + radius (placement_displacement)
};

class CollisionDistances {
 public:
  /// rows: the pairs this object serves (CollisionModel's "self", "environment" or "both" rows)
  CollisionDistances(const pinocchio::Model& model, CollisionGeometry geometry, std::vector<int> rows,
                     double activation_distance);

  /// An obstacle's new pose: its pairs' lower bounds drop by how far any of its points moved.
  void move_obstacle(int obstacle, const pinocchio::SE3& placement);
  /// The pairs nearer than the activation distance at q, whose joint placements are data.oMi:
  /// distances and witness points (not the Jacobians). A call at the q of the previous one (to
  /// 1e-12 per coordinate: the step's q is the last q_next, its quaternions renormalised by
  /// Robot.check_q) with no obstacle moved returns the previous result (CollisionModel's cache).
  const NearPairs& compute(const pinocchio::Data& data, const Eigen::VectorXd& q);
  /// near.jacobian from data.J (the WORLD joint Jacobians at near's configuration).
  void jacobian(const pinocchio::Data& data, NearPairs& near) const;

  const CollisionGeometry& geometry() const { return geometry_; }
  int n_pairs() const { return static_cast<int>(geometry_.model.collisionPairs.size()); }
  bool environment(int pair) const { return pair >= geometry_.n_self_pairs; }
  int joint(int object) const { return static_cast<int>(geometry_.model.geometryObjects[object].parentJoint); }
  int joint_a(int pair) const { return joint(static_cast<int>(geometry_.model.collisionPairs[pair].first)); }
  int joint_b(int pair) const { return joint(static_cast<int>(geometry_.model.collisionPairs[pair].second)); }
  /// w·|step| of a pair (m): how far, at most, its distance changes over the tangent step
  double motion_bound(int pair, const Eigen::VectorXd& abs_step) const;
  int nv() const { return model_.nv; }
  /// How many narrow-phase (coal) distance calls this object has made
  long distance_calls() const { return distance_calls_; }
  const pinocchio::Model& model() const { return model_; }

 private:
  void advance_bounds(const Eigen::VectorXd& q);
  void candidates(const pinocchio::Data& data, std::vector<int>& out);
  void update_centres(const pinocchio::Data& data);
  /// The pose of object g's frame (its parent joint's, an obstacle's own) in the world
  const pinocchio::SE3& frame(const pinocchio::Data& data, int object) const;
  void repair(int row, int pair);

  pinocchio::Model model_;
  CollisionGeometry geometry_;
  pinocchio::GeometryData data_;
  std::vector<int> rows_;
  double activation_;
  // the motion bound, sparse: per pair, its non-zero coordinates and weights
  std::vector<std::vector<std::pair<int, double>>> sparse_weights_;
  std::vector<pinocchio::SE3> obstacle_pose_;
  Eigen::VectorXd lower_;  // per pair: a lower bound of its distance at bound_q_
  // per pair: its distance at its last coal call and the pose of b's frame in a's frame then
  // (a lower bound now: that distance minus how far b's points moved relative to a since)
  Eigen::VectorXd exact_;
  std::vector<pinocchio::SE3> exact_pose_;
  Eigen::VectorXd object_extent_;  // per object: |centre| + radius, in its frame (m)
  Eigen::VectorXd bound_q_;
  bool bounded_ = false;
  RowMatrixXd world_centre_;  // per object: its sphere centre in the world
  NearPairs near_;
  Eigen::VectorXd cached_q_;
  bool cached_ = false;
  long distance_calls_ = 0;
  std::vector<int> scratch_;
};

}  // namespace ikt

namespace ikt {
/// Copies of the Python objects of the `pin` wheel (boost::python wrappers), read through the
/// converters its bindings registered; std::invalid_argument when `object` is not one.
pinocchio::Model copy_python_model(PyObject* object);
pinocchio::GeometryModel copy_python_geometry_model(PyObject* object);
}  // namespace ikt
