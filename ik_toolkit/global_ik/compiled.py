"""The compiled path of global IK's descent: ``ik_toolkit._core.LMSolver`` (C++ on Pinocchio).

Where the problem's goals are frame goals (``IKProblem.frames``: a dict frame -> pose / position,
or a task list of world-referenced ``FrameTask`` (log error) / ``PositionTask`` goals;
``IKProblem.task_frames`` when the list also has preferences, e.g. a ``PostureTask`` at priority
1: then with the tasks' own orientation Jacobian, as ``Task.compute``), ``solve_ik`` runs all its
descents in one call to the core (the seed's, the random restarts and their screening, the
revisit rule, the unfold move, the collision filter through a callback) and ``all_solutions``
each of its descents; the preferences' null-space refinement after them stays in Python. The restarts' random candidates come from
the same ``JointSpace.sample`` on the same numpy Generator (a callback per restart), so both paths
draw the same starts: for the same seed and budget of iterations the two paths give the same
iterates and answer (to 1e-9; tests/test_global_ik_compiled.py). The time budget is read on the
clock of ``time.perf_counter``.

Anything else (other goal tasks: CoM, posture, relative or non-log orientation goals) runs on the
Python path (solver.py), which stays the reference;
``IKT_PURE_PYTHON=1`` forces it, and where the core was not built the first use says so once.
"""

from __future__ import annotations

import dataclasses
import threading
import weakref
from operator import is_

import numpy as np

from ..solvers import compiled

_local = threading.local()  # per thread: robot -> {problem shape: LMSolver} (each solver has its own Pinocchio data)
_EMPTY = np.zeros(0)
_UNSET = (object(),) * 3


def _new_solver(module, problem, goals, exact: bool, settings):
    joints = problem.joints
    active_q = np.arange(problem.model.nq)[joints.active_q].tolist() if joints.vector_space else []
    return module.LMSolver(problem.model, joints.active.tolist(), joints._all_of_q, joints.vector_space, active_q,
                           joints.bounded.tolist(), joints.bounded_q_index.tolist(), joints.lower, joints.upper,
                           joints.revolute.astype(int).tolist(), [g.fid for g in goals],
                           [g.rotation is not None for g in goals], [g.offset is not None for g in goals],
                           [exact] * len(goals), [float(getattr(settings, f.name)) for f in dataclasses.fields(settings)])


def solver_for(problem, settings):
    """The core's descent set to `problem`'s goals, rows and tol, or None where the Python path runs."""
    goals, exact = (problem.frames, False) if problem.frames is not None else (problem.task_frames, True)
    if goals is None or compiled.pure_python_forced():
        return None
    module = compiled.core()
    if module is None or not hasattr(module, "LMSolver"):  # (a core built before this part)
        return None
    cache = getattr(_local, "cache", None)
    if cache is None:
        cache = _local.cache = weakref.WeakKeyDictionary()
    per_robot = cache.get(problem.robot)
    if per_robot is None:
        per_robot = cache[problem.robot] = {}
    # JointSpace objects are cached per robot and model: the same one is the same joints and limits
    key = (problem.joints, exact, tuple((g.fid, g.rotation is not None, g.offset is not None) for g in goals), settings)
    entry = per_robot.get(key)  # [solver, the (weights, checked rows, tol) objects it was given]
    if entry is None:
        entry = per_robot[key] = [_new_solver(module, problem, goals, exact, settings), _UNSET]
    solver = entry[0]
    for i, g in enumerate(goals):
        solver.set_target(i, g.translation, g.rotation, g.offset)
    rows = (problem.sqrt_weights, problem.checked_rows, problem.tol)
    if not all(map(is_, rows, entry[1])):  # dict targets: one weights array per layout, set once
        checked = problem.checked_rows
        solver.set_rows(_EMPTY if problem.sqrt_weights is None else problem.sqrt_weights,
                        [] if checked is None else checked.tolist(), problem.tol)
        entry[1] = rows
    return solver
