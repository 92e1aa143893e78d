"""Hard constraints: joint limits, velocity and acceleration limits (and, later, collisions, contacts)."""

from .base import Bounds, Constraint, Equality, Inequality
from .joint import AccelerationLimits, JointLimits, VelocityLimits

__all__ = ["Bounds", "Constraint", "Equality", "Inequality", "JointLimits", "VelocityLimits", "AccelerationLimits"]
