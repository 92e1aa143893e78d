"""Universal Robots UR5 (6 revolute joints), from example-robot-data."""

from ik_toolkit.robot_spec import RobotSpec

SPEC = RobotSpec(
    name="ur5",
    urdf="ur_description/urdf/ur5_robot.urdf",
    srdf="ur_description/srdf/ur5.srdf",
    floating_base=False,
    end_effectors={"tool": "tool0"},
    # Bent elbow and wrist: away from the shoulder, elbow and wrist singularities.
    postures={"home": [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]},
    description="UR5 6-dof arm; end effector tool0",
    # Convex hulls of the meshes: tight (capsules would be 1.6-5.7x their volume) and ~1 us per pair in coal.
    collision_geometry="convex",
)
