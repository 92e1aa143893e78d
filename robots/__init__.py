"""The robot catalog: one module per robot, each defining ``SPEC`` (see ik_toolkit.catalog)."""
