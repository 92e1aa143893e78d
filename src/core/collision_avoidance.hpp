// The velocity damper on pair distances in C++: the margins kept above d_s, the rows
// G v ≤ h (G = −J_d, h = ξ' (d − d_s − m)), the jointly reachable separation of the pairs inside
// their margin (a small dense QP), and the position-level check of a step. It mirrors
// ik_toolkit/collision/avoidance.py (the reference, CollisionAvoidance) operation for operation.
#pragma once

#include "collision_distance.hpp"
#include "dense_qp.hpp"

#include <memory>

namespace ikt {

struct AvoidanceSettings {
  double safety_distance = 0.01;     // d_s (m)
  double influence_distance = 0.05;  // d_i (m)
  double approach_speed = 0.5;       // ξ (m/s)
  double self_margin_cap = 0.002;    // the largest margin of a self pair (m)
  Eigen::VectorXd velocity_limit;    // nv, robot.velocity_limit (inf: none)
  // the joint position limits (Robot.limits), for the separation's joint-limit box of gain 1
  std::vector<int> q_index, v_index;
  Eigen::VectorXd lower, upper;
  double tolerance = 1e-9;           // of the separation QP
};

class CollisionAvoidanceRows {
 public:
  CollisionAvoidanceRows(const pinocchio::Model& model, CollisionGeometry geometry, std::vector<int> rows,
                         AvoidanceSettings settings);

  /// The damper's rows at q over dt (data: joint placements and WORLD joint Jacobians at q): G() (K x nv),
  /// h() (K), one row per pair nearer than d_i; the margins are updated from the motion since the last call.
  void rows(const pinocchio::Data& data, const Eigen::VectorXd& q, double dt);
  const RowMatrixXd& G() const { return G_; }
  const Eigen::VectorXd& h() const { return h_; }
  /// No pair's distance at q_next (data: joint placements at q_next) below 0, or below its distance
  /// at the last rows() where it was already below 0 there.
  bool holds(const pinocchio::Data& data, const Eigen::VectorXd& q_next);
  /// The pairs of the last rows() (with their Jacobians)
  const NearPairs& last() const { return last_; }
  void move_obstacle(int obstacle, const pinocchio::SE3& placement) { distances_.move_obstacle(obstacle, placement); }
  CollisionDistances& distances() { return distances_; }

 private:
  void update_margins(const pinocchio::Data& data, const Eigen::VectorXd& q, double dt, const NearPairs& now);
  void separate(const Eigen::VectorXd& q, double dt, const std::vector<int>& inside, const Eigen::VectorXd& wanted,
                RowMatrixXd& G, Eigen::VectorXd& h);

  CollisionDistances distances_;
  AvoidanceSettings settings_;
  NearPairs last_;
  RowMatrixXd G_;
  Eigen::VectorXd h_;
  Eigen::VectorXd margin_;  // per pair: the margin kept above d_s (m)
  // the last rows(): its configuration and pairs (in last_) and every joint's placement
  bool has_previous_ = false;
  Eigen::VectorXd previous_q_;
  std::vector<pinocchio::SE3> previous_placements_;
  DenseQP separation_qp_;
};

}  // namespace ikt
