"""Settings valid here that read like Pink's or mink's conventions: warned about once.

- A task gain K is in 1/s here (ẋ* = −K r); Pink's and mink's gain is the fraction of the error
  removed per step, so their ``gain=0.5`` is ``gain=0.5/dt`` here. A gain 0 < K ≤ 1 1/s whose
  step covers at most a tenth of the error (K·dt ≤ 0.1) is what that habit gives, and is warned
  about (a ConventionWarning; filter it to keep such a slow gain on purpose).
- ``priority`` on tasks only orders a strict hierarchy; the weighted mode trades every task by
  its weight in one QP.
"""

from __future__ import annotations

import warnings

from ..errors import ConventionWarning

#: a step covering at most this fraction of the error, with K ≤ 1 1/s, reads like a per-step gain
_SLOW_STEP = 0.1


def warn_pink_gains(tasks, dt: float) -> None:
    """Warn once per task whose gain (1/s) looks like a fraction per step at this dt (s)."""
    for task in tasks:
        gain = task.gain
        if gain is None or not 0.0 < gain <= 1.0 or gain * dt > _SLOW_STEP or task.velocity_level \
                or getattr(task, "_gain_warned", False):  # (a velocity-level task's r is 0: its gain does nothing)
            continue
        task._gain_warned = True
        warnings.warn(
            f"{task.name}: gain={gain:g} is in 1/s here: a step of dt={dt:g} s removes {100 * gain * dt:.2g} % of the "
            f"error (time constant {1 / gain:.3g} s). Pink's and mink's gain is a fraction per step: their "
            f"gain={gain:g} is gain={gain / dt:g} here (gain/dt), and their 1.0 is gain=None. To keep this gain, "
            "filter ik_toolkit.errors.ConventionWarning.",
            ConventionWarning, stacklevel=3)


def warn_ignored_priorities(tasks) -> None:
    """Warn when tasks carry priorities that the weighted mode ignores."""
    levels = {t.priority for t in tasks}
    if len(levels) > 1:
        named = ", ".join(f"{t.name}: {t.priority}" for t in tasks if t.priority)
        warnings.warn(
            f"task priorities ({named}) are ignored by hierarchy='weighted', which trades all tasks by their weights "
            "in one QP; pass hierarchy='strict' to solve them level by level (0 the highest).",
            ConventionWarning, stacklevel=3)
