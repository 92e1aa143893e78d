"""Hard constraints: joint limits, velocity and acceleration limits (and, later, collisions, contacts)."""

from .base import Bounds, Constraint, Equality, Inequality
from .joint import AccelerationLimits, JointLimits, VelocityLimits
from .contact import FrameContact, PointContact
from .frame_distance import FrameDistance
from .support import CoMInSupport, SupportPolygon, sole_rectangle

__all__ = ["Bounds", "Constraint", "Equality", "Inequality", "JointLimits", "VelocityLimits", "AccelerationLimits",
           "FrameContact", "PointContact", "CoMInSupport", "SupportPolygon", "sole_rectangle", "FrameDistance"]
