"""Hard constraints on the joint velocity v (tangent space, size nv).

A constraint evaluates to one of three typed results:

- ``Bounds(lower, upper)``: lower ≤ v ≤ upper elementwise (rad/s or m/s; ±inf for none);
- ``Inequality(G, h)``: G v ≤ h;
- ``Equality(A, b)``: A v = b.

Constraints hold above every task level.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Bounds(NamedTuple):
    """lower ≤ v ≤ upper, elementwise, size nv."""

    lower: np.ndarray
    upper: np.ndarray


class Inequality(NamedTuple):
    """G v ≤ h."""

    G: np.ndarray
    h: np.ndarray


class Equality(NamedTuple):
    """A v = b."""

    A: np.ndarray
    b: np.ndarray


class Constraint:
    """Base class of hard constraints.

    ``rank`` orders bound constraints when their intervals conflict: a lower rank is more
    important, and a conflicting bound of a higher rank is dropped for that coordinate
    (the step then reports status ``relaxed``).
    """

    rank: int = 10
    #: True when compute() depends on nothing but the bound robot: evaluated once per solver.
    static: bool = False
    #: True when the Bounds it returns always admit v = 0, so that two such boxes never conflict.
    admits_zero: bool = False

    def bind(self, robot) -> "Constraint":
        """Check the constraint against `robot`; raise on bad settings."""
        return self

    def compute(self, robot, q: np.ndarray, dt: float, v_prev: np.ndarray) -> Bounds | Inequality | Equality | None:
        """Evaluate at the robot's last update (configuration q, time step dt in s)."""
        raise NotImplementedError

    @property
    def name(self) -> str:
        return type(self).__name__

    #: True when the constraint can be checked at the position level after a step (``holds``).
    checked_after_step: bool = False

    def holds(self, robot, q: np.ndarray, q_next: np.ndarray) -> bool:
        """Does the constraint hold at q_next (the robot updated there), the step's result from q?
        Only for constraints with ``checked_after_step``; a step whose result breaks it is reduced."""
        return True
