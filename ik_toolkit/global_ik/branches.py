"""All solution branches of an IK problem (DeMers & Kreutz-Delgado: the inverse is not unique).

A non-redundant arm reaches a pose in finitely many ways: two for a planar 2-link arm
(elbow up / down), four "postures" of a PUMA for a wrist position (shoulder left /
right × elbow up / down), eight for a UR5 pose (× wrist flip). They are found by many
descents from random configurations; two solutions are the same branch when their joint
coordinates agree modulo 2π on revolute joints. A redundant arm has self-motion manifolds
instead of points: its "branches" are then distinct samples of those manifolds.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin

from ..errors import InvalidSettingError, check_int, check_positive
from . import analytic
from .analytic import Branch, Solutions
from .collision_check import configuration_filter
from .joints import TWO_PI
from .problem import IKProblem
from .solver import Budget, LMSettings, as_generator, check_solve, descend, scratch_robot


POLISH_TOL = 1e-10  # m, rad


def wrap_angle(x: np.ndarray) -> np.ndarray:
    """x wrapped to [−π, π)."""
    return (x + np.pi) % TWO_PI - np.pi


def nearest_turn(problem: IKProblem, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """q with each revolute coordinate moved by a multiple of 2π next to `reference`, within the limits."""
    joints = problem.joints
    idx = joints.bounded_q_index[joints.revolute]
    lo, hi = joints.lower[joints.revolute], joints.upper[joints.revolute]
    x = q[idx]
    shifted = x + TWO_PI * np.round((reference[idx] - x) / TWO_PI)
    shifted = np.where(shifted > hi, shifted - TWO_PI, shifted)
    shifted = np.where(shifted < lo, shifted + TWO_PI, shifted)
    q = q.copy()
    q[idx] = np.where((shifted < lo) | (shifted > hi), x, shifted)
    return q


def branch_difference(problem: IKProblem, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """q1 ⊖ q0 over the active joints, revolute coordinates taken modulo 2π (rad or m)."""
    dv = pin.difference(problem.model, q0, q1)
    joints = problem.joints
    revolute_v = joints.active[joints.bounded[joints.revolute]]
    dv[revolute_v] = wrap_angle(dv[revolute_v])
    return dv[joints.active]


def all_solutions(robot, targets, reference=None, *, attempts: int = 300, timeout: float | None = 2.0,
                  tol: float = 1e-5, min_distance: float = 1e-3, patience: int | None = 100, rng=0,
                  settings: LMSettings = LMSettings(), method: str = "auto", collision=False) -> Solutions:
    """The distinct solution branches of `targets`, nearest to `reference` first.

    One pose of a frame whose chain decomposes (``ik_toolkit.global_ik.analytic``) is solved
    in closed form (``method="auto"`` or ``"analytic"``): every branch, exact, labelled where
    the family names them; a 7-joint chain gives the branches at the swept joint's value in
    `reference`, or at the nearest value of the sweep that has any. Everything else (and
    ``method="numeric"``) goes to many descents from random configurations.

    Args:
        robot: the Robot.
        targets: as for :func:`solve_ik` (dict frame -> pose / position, or tasks; only
            the goals count here, preferences at priority ≥ 1 are not used).
        reference: configuration the solutions are sorted by (and whose value the joints
            that do not move any goal keep); default ``robot.home``.
        attempts: descents (the first from `reference`, then from random configurations).
        timeout: wall-time budget (s) or None.
        tol: success tolerance of each goal row (m, rad).
        min_distance: two solutions are one branch when every active coordinate agrees to
            this (rad or m; revolute joints modulo 2π).
        patience: stop after this many converged descents without a new branch (None: never).
        rng: seed or Generator of the random starts.
        method: ``"auto"``, ``"analytic"`` (NoAnalyticFamilyError where it does not apply)
            or ``"numeric"``; see above. `attempts`, `timeout`, `min_distance`, `patience`,
            `rng` and `settings` are the descents' (unused by the closed form).
        collision: True (or a ValidityChecker) drops the branches in self-collision or
            touching the robot's obstacles (``ik_toolkit.global_ik.collision_check``).

    Returns:
        Solutions: a list of configurations (size nq), each within the joint limits and
        meeting tol on every goal row, its revolute coordinates the 2π-representatives
        closest to `reference`, sorted by their distance to it; ``.branches`` holds each
        one's label, error and distance, ``.reason`` why the list is empty ("out of reach",
        "outside the joint limits"), ``.method`` the path taken.
    """
    check_solve(robot, rng, settings)
    check_int(attempts, "attempts", minimum=1)
    if timeout is not None:
        check_positive(timeout, "timeout (s)")
    check_positive(min_distance, "min_distance (rad, m)")
    if patience is not None:
        check_int(patience, "patience", minimum=1)
    closed_form = analytic.dispatch(robot, targets, method)
    accept = configuration_filter(robot, collision)
    reference = robot.check_q(robot.home if reference is None else reference, "reference")
    if closed_form is not None:
        solver, target = closed_form
        found = solver.solve(target, robot.clip_to_limits(reference.copy()), check_positive(tol, "tol (m, rad)"),
                             accept=accept)[0]
        if found or method == "analytic" or (solver.complete and not found.residual < analytic.NEAR_MISS):
            return found
        # EAIK found no exact branch but came close: next to a singularity it can miss a
        # reachable target (UR5 at |sin q5| < 1e-7). The descents decide.
    problem = IKProblem(robot, targets, tol, scratch=scratch_robot(robot), length_scale=settings.length_scale)
    generator = as_generator(rng)
    start = problem.joints.into_limits(reference.copy())
    _drop_free_joints(problem, generator, start)

    # Solutions met to tol can still sit 1e-3 rad from their branch's exact point near a
    # singularity; a few more Gauss-Newton steps to a far tighter tolerance make copies of
    # one branch coincide before they are compared.
    exact = IKProblem(robot, targets, POLISH_TOL, scratch=problem.scratch, length_scale=settings.length_scale)
    exact.restrict(problem.joints.active)
    polish = replace(settings, attempt_iterations=10)

    budget = Budget(timeout, None)
    found: list[np.ndarray] = []
    since_new = 0
    for k in range(attempts):
        q = start if k == 0 else problem.joints.sample(generator, start)
        result = descend(problem, q, budget, settings)
        if result.converged and problem.joints.within_limits(result.q):
            polished = descend(exact, result.q, budget, polish)
            q = polished.q if polished.G < result.G else result.q
            q = nearest_turn(problem, q, reference)
            if all(np.max(np.abs(branch_difference(problem, q, other))) > min_distance for other in found):
                found.append(q)
                since_new = 0
            else:
                since_new += 1
            if patience is not None and since_new >= patience:
                break
        if budget.exhausted:
            break
    branches, rejected = [], 0
    for q in found:
        success, errors = problem.report(q, problem.evaluate(q)[0])
        if success and accept is not None and not accept(q):
            rejected += 1
        elif success:
            # The motion to the representative (nearest the reference within the limits), as the closed form's.
            distance = float(np.linalg.norm(pin.difference(problem.model, reference, q)[problem.joints.active]))
            branches.append(Branch(q, None, max(e["max"] for e in errors.values() if "max" in e), distance))
    branches.sort(key=lambda b: b.distance)
    reason = "" if branches else (f"every solution found is in collision ({rejected} rejected)" if rejected else
                                  f"no solution found by {k + 1} descents (unreachable, or outside the joint limits)")
    return Solutions(branches, reason, "numeric")


def _drop_free_joints(problem: IKProblem, rng: np.random.Generator, start: np.ndarray, probes: int = 3) -> None:
    """Solve only over joints that move some task at random configurations.

    Example: the wrist of a PUMA under a wrist-centre position goal. Its joints would
    otherwise keep their random start values and turn one branch into many.
    """
    free = np.ones(problem.n, dtype=bool)
    for _ in range(probes):
        free &= problem.free_columns(problem.joints.sample(rng, start))
    if free.any() and not free.all():
        problem.restrict(problem.joints.active[~free])
