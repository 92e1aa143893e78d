"""The robot catalog: one module per robot, each defining ``SPEC``, an ik_toolkit.robot_spec.RobotSpec (see ik_toolkit.catalog)."""
