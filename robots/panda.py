"""Franka Emika Panda (7 revolute joints + 2 prismatic fingers), from example-robot-data."""

from ik_toolkit.robot_spec import RobotSpec

SPEC = RobotSpec(
    name="panda",
    urdf="panda_description/urdf/panda.urdf",
    srdf="panda_description/srdf/panda.srdf",
    floating_base=False,
    end_effectors={"tool": "panda_hand_tcp", "hand": "panda_hand"},
    # The usual "ready" posture, fingers half open (m).
    postures={"home": [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.02, 0.02]},
    description="Panda 7-dof arm with gripper; end effector panda_hand_tcp",
    # Convex hulls of the meshes: tight (capsules would be 2.1-2.5x their volume) and ~1 us per pair in coal.
    collision_geometry="convex",
)
