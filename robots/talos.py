"""PAL Talos humanoid (reduced model, free-flyer base), from example-robot-data."""

from ik_toolkit.robot_spec import RobotSpec

SPEC = RobotSpec(
    name="talos",
    urdf="talos_data/robots/talos_reduced.urdf",
    srdf="talos_data/srdf/talos.srdf",
    floating_base=True,
    end_effectors={
        "left_foot": "left_sole_link",
        "right_foot": "right_sole_link",
        "left_hand": "gripper_left_base_link",
        "right_hand": "gripper_right_base_link",
    },
    home="half_sitting",  # from the SRDF
    description="Talos humanoid, 32 joints + free flyer; soles and grippers",
    # Convex hulls of the meshes: the boxy torso and base make capsules 2-3x the hull volume.
    collision_geometry="convex",
)
