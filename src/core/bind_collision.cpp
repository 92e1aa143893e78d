// ik_toolkit._core.CollisionAvoidance: the velocity damper's rows in one call (collision_avoidance.hpp),
// standalone (its own kinematics at q) or attached to a WeightedStep (the step's kinematics).
// ik_toolkit/collision/avoidance.py builds it from CollisionModel.of(robot)'s arrays.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/vector.h>

#include "collision_avoidance.hpp"
#include "numpy_out.hpp"
#include "weighted_step.hpp"

#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>

namespace nb = nanobind;
using namespace nb::literals;

namespace {

using ikt::RowMatrixXd;
using ikt::to_numpy;

/// The rows object with kinematics of its own for the standalone calls.
struct Avoidance {
  ikt::CollisionAvoidanceRows rows;
  pinocchio::Data data;
  Avoidance(const pinocchio::Model& model, ikt::CollisionGeometry geometry, std::vector<int> pair_rows,
            ikt::AvoidanceSettings settings)
      : rows(model, std::move(geometry), std::move(pair_rows), std::move(settings)), data(model) {}
  const pinocchio::Model& model() { return rows.distances().model(); }
  void check_q(const Eigen::VectorXd& q) {
    if (q.size() != model().nq) throw std::invalid_argument("q must have size nq");
  }
};

nb::tuple rows_out(const ikt::CollisionAvoidanceRows& rows) {
  return nb::make_tuple(to_numpy(rows.G(), true), to_numpy(rows.h(), false));
}

}  // namespace

void bind_collision(nb::module_& m) {
  nb::class_<Avoidance>(m, "CollisionAvoidance",
                        "The velocity damper's rows G v <= h of ik_toolkit.collision.CollisionAvoidance in one call.")
      .def("__init__",
           [](Avoidance* self, nb::handle model, nb::handle geometry_model, int n_robot_geometries, int n_self_pairs,
              const RowMatrixXd& weights, const Eigen::VectorXd& radius, const RowMatrixXd& centre,
              const RowMatrixXd& box_min, const RowMatrixXd& box_max, const Eigen::VectorXd& extent,
              const std::vector<int>& pair_rows, double safety_distance, double influence_distance,
              double approach_speed, double self_margin_cap, const Eigen::VectorXd& velocity_limit,
              const std::vector<int>& q_index, const std::vector<int>& v_index, const Eigen::VectorXd& lower,
              const Eigen::VectorXd& upper, double tolerance) {
             ikt::CollisionGeometry g{ikt::copy_python_geometry_model(geometry_model.ptr()), n_robot_geometries,
                                      n_self_pairs, weights, radius, centre, box_min, box_max, extent};
             ikt::AvoidanceSettings s{safety_distance, influence_distance, approach_speed, self_margin_cap,
                                      velocity_limit, q_index, v_index, lower, upper, tolerance};
             new (self) Avoidance(ikt::copy_python_model(model.ptr()), std::move(g), pair_rows, std::move(s));
           },
           "model"_a, "geometry_model"_a, "n_robot_geometries"_a, "n_self_pairs"_a, "weights"_a, "radius"_a,
           "centre"_a, "box_min"_a, "box_max"_a, "extent"_a, "rows"_a, "safety_distance"_a, "influence_distance"_a,
           "approach_speed"_a, "self_margin_cap"_a, "velocity_limit"_a, "q_index"_a, "v_index"_a, "lower"_a,
           "upper"_a, "tolerance"_a)
      .def(
          "move_obstacle",
          [](Avoidance& a, int obstacle, const Eigen::Matrix3d& rotation, const Eigen::Vector3d& translation) {
            a.rows.move_obstacle(obstacle, pinocchio::SE3(rotation, translation));
          },
          "obstacle"_a, "rotation"_a, "translation"_a, "An obstacle's new pose (world).")
      .def(
          "rows",
          [](Avoidance& a, const Eigen::VectorXd& q, double dt) {
            a.check_q(q);
            pinocchio::computeJointJacobians(a.model(), a.data, q);
            a.rows.rows(a.data, q, dt);
            return rows_out(a.rows);
          },
          "q"_a, "dt"_a, "(G, h) at q over dt, from this object's own kinematics (the margins advance).")
      .def(
          "holds",
          [](Avoidance& a, const Eigen::VectorXd& q_next) {
            a.check_q(q_next);
            pinocchio::forwardKinematics(a.model(), a.data, q_next);
            return a.rows.holds(a.data, q_next);
          },
          "q_next"_a, "CollisionAvoidance.holds at q_next, against the last rows().")
      .def("last_rows", [](const Avoidance& a) { return rows_out(a.rows); }, "(G, h) of the last rows()")
      .def_prop_ro("distance_calls", [](Avoidance& a) { return a.rows.distances().distance_calls(); },
                   "how many narrow-phase (coal) distance calls it has made")
      .def(
          "last",
          [](const Avoidance& a) {
            const ikt::NearPairs& n = a.rows.last();
            Eigen::VectorXd index(n.size());
            for (int k = 0; k < n.size(); ++k) index[k] = n.index[k];
            return nb::make_tuple(to_numpy(index, false), to_numpy(n.distance, false), to_numpy(n.point_a, true),
                                  to_numpy(n.point_b, true), to_numpy(n.normal, true), to_numpy(n.jacobian, true));
          },
          "(pair_index as floats, distance, point_a, point_b, normal, jacobian) of the last rows()");
  m.def(
      "attach_collision",
      [](ikt::WeightedStep& step, Avoidance& avoidance) { step.set_collision(&avoidance.rows); },
      "step"_a, "avoidance"_a, nb::keep_alive<1, 2>(),
      "The avoidance's rows join the step's QP (the general dense QP then solves it); it is checked after the step.");
}
