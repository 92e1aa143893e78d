"""Collision-checked global IK: the test solve_ik and all_solutions apply to their answers.

``collision=True`` checks each candidate configuration with the robot's
:class:`~ik_toolkit.collision.validity.ValidityChecker` (margin 0): within the limits and no
pair in contact on the real-time geometry (convex hulls enclosing the meshes, obstacles
included), then no original mesh in contact. A rejected closed-form branch gives way to the
next one (the next value of the swept joint on a 7-joint chain); a rejected descent restarts.
A ValidityChecker passed instead sets its own margin.
"""

from __future__ import annotations

import threading
import weakref
from typing import Callable

import numpy as np

from ..collision.validity import ValidityChecker
from ..errors import InvalidSettingError

_checkers: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_lock = threading.Lock()


def configuration_filter(robot, collision) -> Callable[[np.ndarray], bool] | None:
    """``q -> bool`` (True: collision-free) for ``collision`` True or a ValidityChecker; None for False."""
    if collision is False or collision is None:
        return None
    if isinstance(collision, ValidityChecker):
        return collision.is_valid_on_meshes
    if collision is not True:
        raise InvalidSettingError(f"collision must be True, False or a ValidityChecker, got {type(collision).__name__}")
    with _lock:
        checker = _checkers.get(robot)
        if checker is None or checker.model is not robot.model:
            checker = _checkers[robot] = ValidityChecker(robot, margin=0.0)
    return checker.is_valid_on_meshes
