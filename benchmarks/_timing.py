"""The timed control loop shared by the step benchmarks."""

from __future__ import annotations

import time
from typing import Callable

import numpy as np


def timed_steps(step: Callable[[np.ndarray], np.ndarray], q0: np.ndarray, steps: int, stats: dict,
                done: Callable[[int, np.ndarray], bool]) -> np.ndarray:
    """Run ``q = step(q)`` from q0 for up to `steps` steps, until ``done(i, q)`` is true.

    Each step's wall time (s) is appended to ``stats["times"]``; a step that raises (Pink
    raises when its backend finds no solution) counts in ``stats["failures"]`` and ends the
    run. `done` is called after the timing, so its checks are not timed. Returns the last q.
    """
    q = q0.copy()
    for i in range(steps):
        t0 = time.perf_counter()
        try:
            q = step(q)
        except Exception:
            stats["failures"] += 1
            break
        stats["times"].append(time.perf_counter() - t0)
        if done(i, q):
            break
    return q
