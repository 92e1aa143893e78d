"""Position-level IK: Levenberg-Marquardt descents with random restarts in a time budget.

IK as optimisation (Toussaint): ``q* = argmin_q ‖r(q)‖²_W`` over the joint limits, solved
by damped Gauss-Newton steps on the stacked weighted goal residual ``e = W^½ r``::

    dq = −Jᵀ (J Jᵀ + λ I)⁻¹ e        (m ≤ n; else −(JᵀJ + λ I)⁻¹ Jᵀ e)
    λ = μ ‖e‖                        (error-scaled damping: Gauss-Newton near the goal)

A step is kept only if the error index ``G = ‖e‖²`` decreases (Tzafestas et al.'s rule for the
step size h); otherwise μ grows, which shortens and turns the step towards the gradient.
Joint limits hold at every iterate: a revolute coordinate that leaves its range is
turned by 2π back inside where possible (same pose; always for a full-turn range);
coordinates that a step still pushes past a limit are fixed at it, the step is
re-solved for the others on the linearised residual, and they stay held there while
the gradient keeps pushing them outwards (their bound multiplier). A descent that stalls
(a local minimum, often against a limit) restarts from the best of a few random
configurations, uniform in the middle of the joint ranges; a restart's descent that comes
back to where an earlier one ended without converging stops there. Near a solution the
stall test is relaxed (slow, linear convergence next to a singularity), and a stall there
first tries a move off the singularity (``unfold``). The best configuration found is
returned when the budget runs out.
"""

from __future__ import annotations

import math
import threading
import time
import weakref
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dposv

from ..errors import InvalidSettingError, check_fraction, check_int, check_positive, check_rng
from . import analytic, compiled
from .collision_check import configuration_filter
from .problem import IKProblem

# Keeps J Jᵀ + λ I invertible when a row or a column of J vanishes (a finger that does
# not move the TCP, a zero-weight row): far below any useful damping.
MIN_DAMPING = 1e-12


@dataclass(frozen=True)
class LMSettings:
    """Knobs of the descent (defaults measured in ``benchmarks/global_ik.py``).

    Figures below: 3 x 10 000 TRAC-IK targets (``benchmarks/global_ik.py`` targets, seeds 0-2)
    solved with an iteration budget and no timeout, "within 150 / 200" iterations meaning
    success with ``max_iterations`` 150 / 200 (deterministic); 5 ms hold about 200 Panda
    iterations on a quiet 2-core machine, 75-170 with another process on the second core.
    Defaults unless said otherwise.

    Attributes:
        damping: μ at the start of a descent, in λ = μ ‖e‖ (1/(m or rad)). With λ = μ ‖e‖
            instead of μ ‖e‖² (Fan and Yuan's δ = 1 instead of 2) the damping falls more
            slowly near the goal: next to a singular target (s_min(J) ~ 1e-3) the error-squared
            rule drove μ up to 1e3 with rejected steps and converged linearly. Panda
            99.927 / 99.980 % within 150 / 200 (99.863 / 99.937 % with ‖e‖²), UR5 99.897 /
            99.983 (99.913 / 99.980), xArm7 100.000 / 100.000 (99.990 / 100.000); 11.2, 12.6,
            9.5 iterations on average (11.8, 13.4, 10.1).
        increase: factor on μ after a rejected step (G did not decrease).
        decrease: factor on μ after an accepted step.
        min_damping: floor of μ.
        max_damping: a descent whose μ exceeds this (steps keep failing) restarts.
        attempt_iterations: iterations per descent before a restart (`near_iterations`
            once near a solution).
        stall_window: a descent restarts when G has not dropped by `stall_ratio` over
            this many iterations.
        stall_ratio: see `stall_window`.
        refine_iterations: iterations spent on the preferences once the goals are met.
        length_scale: L (m) relating position and orientation errors of dict frame targets
            in the descent, ``G = ‖p − p_t‖²/L² + ‖θ‖²``; a quarter of an arm's reach takes
            13-15 % fewer iterations than 1 m on UR5 and Panda (12.6 instead of 14.9, 11.2
            instead of 12.9 on average).
        seed_damping: μ at the start of the descent from the seed. From the TRAC-IK
            mid-range seed that descent converges for 86.5 % of the Panda targets (86.1 %
            with 0.1, 83.6 % with 0.03), 81.7 % UR5 (80.5, 78.5 %), 90.7 % xArm7 (90.5,
            87.8 %); 11.2 / 12.6 / 9.5 iterations on average (11.3 / 12.9 / 9.6 with 0.1).
            Random restarts keep `damping`: 0.03 there did not shorten the tail.
        near_error: a descent whose G is below this is near a solution (G = 1e-3: about
            8 mm or 0.03 rad): it goes on while G drops by `near_ratio` per window, up to
            `near_iterations`. Targets close to a singularity (a stretched Panda elbow)
            converge linearly there: the strict stall test would restart them, again and
            again. Panda targets solved within 200 / 250 iterations: 99.980 / 99.990 % with
            this rule, 99.930 / 99.937 % without (no unfold in either).
        near_ratio: see `near_error`.
        near_iterations: iteration cap of a descent near a solution.
        unfold_step: a descent that stalls near a solution with no joint held at a limit
            moves this far (rad, m) once along the weakest singular direction of J (see
            ``unfold``) and goes on; 0 disables. It frees a descent stuck at a singular
            stationary point (``test_a_stall_at_a_singularity_unfolds``); on the Panda
            targets it no longer shows since λ = μ ‖e‖: 99.927 / 99.980 % within 150 / 200
            with it, 99.920 / 99.980 % without (under λ = μ ‖e‖² with 8 candidates:
            99.923 / 99.900 % within 200).
        restart_spread: restarts draw each bounded coordinate uniformly in the middle
            `restart_spread` of its range: starts next to a limit tend to end against it.
            Panda within 150 / 200: 99.927 / 99.980 %, 99.927 / 99.970 % with the whole
            ranges (1.0).
        restart_candidates: a restart descends from the best of this many random
            configurations (``IKProblem.start_scores``: the frame goals' position error,
            about 1.2 µs a candidate): a start closer to the target is more often in the
            basin of a solution. Panda within 150 / 200: 99.927 / 99.980 % with 16,
            99.903 / 99.963 % with 8, 99.860 / 99.933 % with 1; UR5 99.897 / 99.983 % with
            16, 99.893 / 99.953 % with 8.
        revisit_radius: a restart's descent stops when it comes within this distance (max
            over the coordinates, rad or m, checked every `stall_window` iterations) of where
            an earlier descent of the solve ended without converging: it would most likely
            end there again (on the hard Panda targets a fifth of the iterations went to
            such repeats). 0 disables. Panda within 150 / 200: 99.927 / 99.980 % with it,
            99.900 / 99.957 % without; UR5 99.897 / 99.983 %, 99.883 / 99.970 %.
    """

    damping: float = 0.01
    increase: float = 10.0
    decrease: float = 0.5
    min_damping: float = 1e-6
    max_damping: float = 1e6
    attempt_iterations: int = 40
    stall_window: int = 3
    stall_ratio: float = 0.7
    refine_iterations: int = 50
    length_scale: float = 0.25
    # Appended, so that positional construction keeps its meaning.
    seed_damping: float = 0.3
    near_error: float = 1e-3
    near_ratio: float = 0.95
    near_iterations: int = 200
    unfold_step: float = 0.2
    restart_spread: float = 0.8
    restart_candidates: int = 16
    revisit_radius: float = 0.3

    def __post_init__(self) -> None:
        for name in ("damping", "min_damping", "max_damping", "length_scale", "seed_damping"):
            check_positive(getattr(self, name), f"LMSettings.{name}")
        for name in ("near_error", "unfold_step", "revisit_radius"):
            check_positive(getattr(self, name), f"LMSettings.{name}", allow_zero=True)
        for name in ("stall_ratio", "near_ratio", "restart_spread"):
            check_fraction(getattr(self, name), f"LMSettings.{name}")
        for name, least in (("attempt_iterations", 1), ("stall_window", 1), ("refine_iterations", 0),
                            ("near_iterations", 1), ("restart_candidates", 1)):
            check_int(getattr(self, name), f"LMSettings.{name}", minimum=least)
        if not check_positive(self.increase, "LMSettings.increase") > 1:
            raise InvalidSettingError(f"LMSettings.increase must be > 1 (μ grows after a rejected step), got {self.increase!r}")
        if not check_fraction(self.decrease, "LMSettings.decrease") < 1:
            raise InvalidSettingError(f"LMSettings.decrease must be < 1 (μ falls after an accepted step), got {self.decrease!r}")
        if self.max_damping <= self.min_damping:
            raise InvalidSettingError(f"LMSettings.max_damping ({self.max_damping}) must exceed min_damping ({self.min_damping})")


@dataclass
class IKResult:
    """Outcome of :func:`solve_ik`.

    Attributes:
        q: the solution, or the configuration with the smallest error found (size nq),
            always within the joint limits.
        success: every goal row within tol and every joint within its limits.
        errors: task name -> error summary at q (``position`` m, ``orientation`` rad,
            ``max``: largest |r_i| over the task's rows, the quantity compared with tol).
        iterations: residual evaluations over all descents.
        restarts: descents started from random configurations (the best of
            ``LMSettings.restart_candidates`` each).
        time: wall time of the call (s).
        failure: why the solve did not run, or None: :func:`solve_many` reports a target
            whose worker process died (then q is the seed within the limits and errors is
            empty) instead of discarding the other results.
        method: ``"numeric"`` (the descent) or ``"analytic (EAIK <family>)"``; on the
            analytic path ``iterations`` counts the values of the swept joint tried (1 on a
            6-joint chain) and ``restarts`` is 0.
        reason: why no solution was found ("" on success or from the descent): out of
            reach, outside the joint limits, in collision.
    """

    q: np.ndarray
    success: bool
    errors: dict[str, dict[str, float]]
    iterations: int
    restarts: int
    time: float
    failure: str | None = None
    method: str = "numeric"
    reason: str = ""


_clock = time.perf_counter  # a module global: one lookup fewer per iteration


class Budget:
    """Iterations and wall time left to a solve (either may be unlimited)."""

    __slots__ = ("deadline", "max_iterations", "iterations")

    def __init__(self, timeout: float | None, max_iterations: int | None):
        self.deadline = math.inf if timeout is None else _clock() + timeout
        self.max_iterations = max_iterations if max_iterations is not None else math.inf
        self.iterations = 0

    def spend(self) -> bool:
        """Count one iteration; False (and nothing counted) once the budget is exhausted."""
        if self.iterations >= self.max_iterations or _clock() >= self.deadline:
            return False
        self.iterations += 1
        return True

    @property
    def exhausted(self) -> bool:
        return self.iterations >= self.max_iterations or _clock() >= self.deadline


def check_solve(robot, rng, settings) -> None:
    """The arguments every global solve shares: a Robot, a seed numpy takes, LMSettings."""
    from ..robot import as_robot

    as_robot(robot)
    check_rng(rng)
    if not isinstance(settings, LMSettings):
        raise InvalidSettingError(f"settings must be an LMSettings, got {type(settings).__name__}")


def check_budget(timeout: float | None, max_iterations: int | None) -> None:
    """timeout > 0 s or None, max_iterations ≥ 1 or None, not both None."""
    if timeout is None and max_iterations is None:
        raise InvalidSettingError("give a timeout (s) or max_iterations: an unreachable target would run forever")
    if timeout is not None:
        check_positive(timeout, "timeout (s)")
    if max_iterations is not None:
        check_int(max_iterations, "max_iterations", minimum=1)


_DIAGONALS: dict[int, np.ndarray] = {}


def _diagonal(size: int) -> np.ndarray:
    """Flat indices of the diagonal of a size x size matrix (cached)."""
    index = _DIAGONALS.get(size)
    if index is None:
        index = _DIAGONALS[size] = np.arange(0, size * size, size + 1)
    return index


def damped_step(J: np.ndarray, e: np.ndarray, damping: float) -> np.ndarray:
    """dq = argmin ‖J dq + e‖² + λ‖dq‖², solved in the smaller of the two normal forms.

    For m ≤ n rows, ``dq = −Jᵀ (J Jᵀ + λ I)⁻¹ e`` by a Cholesky solve of the m x m system
    (LU via lstsq only if it is not numerically positive definite). ``.dot`` rather than
    ``@``, a cached diagonal index and the transposed (Fortran-ordered) view of the
    symmetric matrix for LAPACK: a few µs on 6 x 7 arrays, most of it call overhead.
    """
    m, n = J.shape
    if m <= n:
        A = J.dot(J.T)
        A.ravel()[_diagonal(m)] += damping  # ravel: a view of the fresh product
        _, y, info = dposv(A.T, e, overwrite_a=1)  # A is symmetric: A.T is its Fortran-ordered view
        if info:
            y = np.linalg.lstsq(J.dot(J.T) + damping * np.eye(m), e, rcond=None)[0]
        return -y.dot(J)
    A = J.T.dot(J)
    A.ravel()[_diagonal(n)] += damping
    g = e.dot(J)
    _, x, info = dposv(A.T, g, overwrite_a=1)
    if info:
        x = np.linalg.lstsq(J.T.dot(J) + damping * np.eye(n), g, rcond=None)[0]
    return -x


def step_within_limits(problem: IKProblem, q: np.ndarray, J: np.ndarray, e: np.ndarray, damping: float,
                       held: tuple[int, ...] = ()) -> tuple[np.ndarray, tuple[int, ...]]:
    """q ⊕ dq for the damped step, within the limits, and the coordinates held at a limit.

    `held` (step indices) are coordinates sitting at a limit that earlier steps pushed
    outwards: they stay fixed while the gradient ``Jᵀe`` still pushes them out (the sign
    of their bound multiplier) and are released otherwise. Coordinates that this step
    pushes past a limit are fixed there and the step is re-solved for the others on the
    linearised residual ``e + J dq_fixed``. Holding saves that second solve on the
    following steps, which matters against limits (Panda: 40 % of the steps).
    """
    joints = problem.joints
    if held:
        held = joints.pushed_outwards(q, e.dot(J), held)
    q_new, blocked = joints.move(q, damped_step(J * joints.column_mask(held) if held else J, e, damping))
    if not blocked:
        return q_new, held
    index, columns = joints.q_index(blocked), list(blocked)
    fixed = q_new[index] - q[index]  # the part of the step the blocked coordinates take, up to their limit
    held = held + blocked
    dq = damped_step(J * joints.column_mask(held), e + J[:, columns].dot(fixed), damping)
    dq[columns] = fixed
    return joints.move(q, dq)[0], held


@dataclass
class Descent:
    """End of one descent: configuration, goal residual r, error index G, convergence."""

    q: np.ndarray
    r: np.ndarray
    G: float
    converged: bool


def unfold(problem: IKProblem, q: np.ndarray, J: np.ndarray, budget: Budget, step: float):
    """q moved by `step` (rad, m) along the weakest right-singular vector of J, to the side of
    lower error: ``(q, r, e, J, G)`` there, or None once the budget is spent.

    A descent that stalls near a solution with no joint at a limit sits at a singular
    stationary point (``Jᵀe = 0`` with e ≠ 0, e.g. a stretched elbow short of a target
    close to the edge of the workspace); the residual left lies along the direction that
    J has (almost) lost, which a finite move along that direction brings back.
    """
    v = np.linalg.svd(J)[2][min(J.shape) - 1]
    if v[np.argmax(np.abs(v))] < 0:  # the vector's sign set by itself (LAPACK's is arbitrary; the core's the same)
        v = -v
    best = None
    for dq in (step * v, -step * v):
        if not budget.spend():
            break
        q_new = problem.joints.move(q, dq)[0]
        r, e, J_new = problem.evaluate(q_new)
        G = float(e.dot(e))
        if best is None or G < best[4]:
            best = (q_new, r, e, J_new, G)
    return best


def descend(problem: IKProblem, q: np.ndarray, budget: Budget, settings: LMSettings, damping: float | None = None,
            evaluated: tuple | None = None, avoid: np.ndarray | None = None) -> Descent:
    """One Levenberg-Marquardt descent from q (within the limits) until convergence, stall or
    budget, starting with μ = `damping` (default ``settings.damping``); `evaluated` is
    ``problem.evaluate(q)`` when the caller has it.

    `avoid`: configurations (rows, size nq) where earlier descents ended without converging.
    Every ``settings.stall_window`` iterations the descent stops if it is within
    ``settings.revisit_radius`` of one of them (max |Δq_i|, rad or m): it would end there again.

    Frame goals run on the compiled core (``compiled.solver_for``), the same iterates.
    """
    core = compiled.solver_for(problem, settings)
    if core is not None:
        q, r, G, converged, budget.iterations = core.descend(
            q, budget.deadline, float(budget.max_iterations), budget.iterations,
            settings.damping if damping is None else damping, avoid)[:5]
        return Descent(q, r, G, converged)
    r, e, J = problem.evaluate(q) if evaluated is None else evaluated
    G = float(e.dot(e))
    mu = settings.damping if damping is None else damping
    G_window = G
    held = ()
    k = 0
    stalled_at = None  # (q, r, G) where the descent stalled before it unfolded
    while True:
        if problem.converged(r, G):
            return Descent(q, r, G, True)
        if not budget.spend():
            break
        k += 1
        q_new, held_new = step_within_limits(problem, q, J, e, mu * math.sqrt(G) + MIN_DAMPING, held)
        r_new, e_new, J_new = problem.evaluate(q_new)
        G_new = float(e_new.dot(e_new))
        stalled = False
        if G_new < G:
            q, r, e, J, G, held = q_new, r_new, e_new, J_new, G_new, held_new
            mu = max(mu * settings.decrease, settings.min_damping)
        else:
            mu *= settings.increase
            stalled = mu > settings.max_damping  # steps keep failing: a local minimum or a singular neighbourhood
        near = G < settings.near_error
        if k >= (settings.near_iterations if near else settings.attempt_iterations):
            break
        if k % settings.stall_window == 0:
            stalled = stalled or G > (settings.near_ratio if near else settings.stall_ratio) * G_window
            G_window = G
            if avoid is not None and not stalled and float(np.abs(avoid - q).max(axis=1).min()) < settings.revisit_radius:
                break  # an earlier descent ended next to here, short of the goal
        if stalled:
            if not (near and not held and settings.unfold_step and stalled_at is None):
                break
            stalled_at = (q, r, G)
            moved = unfold(problem, q, J, budget, settings.unfold_step)
            if moved is None:
                break
            q, r, e, J, G = moved
            mu, G_window = settings.damping, G
    if stalled_at is not None and stalled_at[2] < G:
        q, r, G = stalled_at
    return Descent(q, r, G, problem.converged(r, G))


def restart(problem: IKProblem, rng: np.random.Generator, seed: np.ndarray, budget: Budget,
            settings: LMSettings) -> tuple[np.ndarray, tuple] | None:
    """The start of a new descent: the one of ``settings.restart_candidates`` random
    configurations (``JointSpace.sample``) with the best ``problem.start_scores``, and its
    ``problem.evaluate``; None once the budget is spent. The screening (forward kinematics
    of the candidates) counts as one iteration; the start's evaluation, like the seed's, is
    the descent's own."""
    if not budget.spend():
        return None
    candidates = problem.joints.sample(rng, seed, settings.restart_spread, settings.restart_candidates)
    q = candidates[int(np.argmin(problem.start_scores(candidates)))]
    return q, problem.evaluate(q)


def refine(problem: IKProblem, q: np.ndarray, budget: Budget, settings: LMSettings) -> np.ndarray:
    """Lower the preference cost while the goals stay within tol (null-space steps, halved when refused)."""
    r, e, J = problem.evaluate(q)
    step, cost = problem.preference_step(q, J)
    h = 1.0
    for _ in range(settings.refine_iterations):
        if not budget.spend():
            break
        dq = damped_step(J, e, MIN_DAMPING) + h * step  # the first term holds the goals at their tol
        q_new = problem.joints.move(q, dq)[0]
        r_new, e_new, J_new = problem.evaluate(q_new)
        if problem.converged(r_new):
            step_new, cost_new = problem.preference_step(q_new, J_new)
        else:
            cost_new = np.inf
        if cost_new < cost:
            done = cost - cost_new <= 1e-10 * (1.0 + cost)
            q, e, J, step, cost, h = q_new, e_new, J_new, step_new, cost_new, min(1.0, 2.0 * h)
            if done:
                break
        else:
            h *= 0.5
            if h < 1e-3:
                break
    return q


_scratch_robots = threading.local()


def scratch_robot(robot):
    """A per-thread copy of `robot` to evaluate on (creating Pinocchio data costs 20 µs - 1 ms)."""
    cache = getattr(_scratch_robots, "cache", None)
    if cache is None:
        cache = _scratch_robots.cache = weakref.WeakKeyDictionary()
    copy = cache.get(robot)
    if copy is None or copy.model is not robot.model:
        copy = cache[robot] = robot.copy()
    return copy


def as_generator(rng) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def solve_closed_form(robot, closed_form, seed, tol: float, method: str, accept, t0: float) -> IKResult | None:
    """solve_ik's closed-form path for ``analytic.dispatch``'s (solver, 4x4 target): the branch
    nearest the seed as an IKResult (``iterations``: values of the swept joint tried, 1 without
    one), or None when the descent should try (no branch, but a near miss: ``analytic.NEAR_MISS``).
    No branch and no near miss: success False, q the least-squares solution of smallest error
    within the limits (6 joints) if better than the seed, else the seed."""
    solver, target = closed_form
    start = robot.clip_to_limits(robot.check_q(robot.home if seed is None else seed, "seed"))
    tol = check_positive(tol, "tol (m, rad)")
    fast = solver.nearest(target, start, tol) if accept is None else None
    if fast is not None:  # the common case, without solve's bookkeeping (the same branch)
        q, r, tried = fast
        return IKResult(q=q, success=True, errors={solver.frame: analytic.error_summary(r.tolist())}, iterations=tried,
                        restarts=0, time=time.perf_counter() - t0, method=solver.method, reason="")
    found, tried = solver.solve(target, start, tol, nearest_only=True, accept=accept)
    if not found and method != "analytic" and (not solver.complete or found.residual < analytic.NEAR_MISS):
        return None
    if found:
        branch = found.branches[0]
        q, r = branch.q, branch.residual
    else:
        q, r = start, solver.residual(start, target)
        if found.nearest is not None and found.residual < max(map(abs, r)):
            q = found.nearest  # the best effort: EAIK's nearest least-squares solution, if nearer than the seed
            r = solver.residual(q, target)
    return IKResult(q=q, success=bool(found), errors={solver.frame: analytic.error_summary(r)}, iterations=tried,
                    restarts=0, time=time.perf_counter() - t0, method=solver.method, reason=found.reason)


def solve_ik(robot, targets, seed=None, timeout: float | None = 0.005, tol: float = 1e-5, *,
             max_iterations: int | None = None, rng=0, settings: LMSettings = LMSettings(),
             method: str = "auto", collision=False) -> IKResult:
    """A configuration that meets `targets`, from `seed` then from random restarts.

    Args:
        robot: the Robot.
        targets: dict frame -> pinocchio.SE3 (or 4x4) pose or (3,) position (m), or a list
            of Task objects. Tasks at priority 0 are goals (met to `tol`); tasks at
            priority ≥ 1 (e.g. ``PostureTask(home, priority=1)``) are preferences,
            minimised without disturbing the goals and not part of the success test.
        seed: first configuration (size nq); default ``robot.home``. Wrapped / clamped
            into the joint limits.
        timeout: wall-time budget of the descents (s), > 0, or None for `max_iterations`
            only. Validation and set-up (tens of µs, about 1 ms on a robot's first call)
            come on top; ``IKResult.time`` includes them.
        tol: success tolerance on every goal row (m or rad; for a pose: each of x, y, z
            and of the error rotation vector, see ``ik_toolkit.global_ik.problem``).
        max_iterations: budget of residual evaluations over all descents (deterministic,
            unlike the timeout), or None.
        rng: seed or numpy Generator of the restarts (default 0: reproducible).
        settings: LMSettings.
        method: ``"auto"``: one pose of a frame whose chain decomposes (see
            ``ik_toolkit.global_ik.analytic``) takes the closed-form branch nearest the seed,
            and the descent if none is found but EAIK's least-squares solutions come within
            ``analytic.NEAR_MISS`` (next to a singularity); anything else the descent.
            ``"analytic"``: the closed form only (NoAnalyticFamilyError if it does not
            apply). ``"numeric"``: the descent only.
        collision: True (or a ValidityChecker) rejects configurations in self-collision or
            touching the robot's obstacles (``ik_toolkit.global_ik.collision_check``): the
            next closed-form branch, or a restart of the descent, is tried instead.

    Returns:
        IKResult. An unreachable target is not an error: success is False and q is the
        best configuration found.
    """
    t0 = time.perf_counter()
    check_solve(robot, rng, settings)
    check_budget(timeout, max_iterations)
    closed_form = analytic.dispatch(robot, targets, method)
    accept = configuration_filter(robot, collision)
    if closed_form is not None:
        result = solve_closed_form(robot, closed_form, seed, tol, method, accept, t0)
        if result is not None:
            return result
    problem = IKProblem(robot, targets, tol, scratch=scratch_robot(robot), length_scale=settings.length_scale)
    q0 = problem.joints.into_limits(robot.check_q(robot.home if seed is None else seed, "seed"))
    # The clock starts after the set-up: a first call also builds the robot's cached joint
    # structure (about a millisecond), which should not eat a 5 ms budget.
    budget = Budget(timeout, max_iterations)
    best, restarts, rejected, best_rejected = descents(problem, q0, budget, settings, rng, accept)
    q, r = best.q, best.r
    if best.converged and problem.preferences:
        refined = refine(problem, q, budget, settings)
        if accept is None or accept(refined):
            q, r = refined, problem.evaluate(refined)[0]
    success, errors = problem.report(q, r)
    success = success and not best_rejected
    reason = f"in collision: {rejected} solution(s) rejected" if rejected and not success else ""
    return IKResult(q=q, success=success, errors=errors, iterations=budget.iterations, restarts=restarts,
                    time=time.perf_counter() - t0, reason=reason)


def descents(problem: IKProblem, q0: np.ndarray, budget: Budget, settings: LMSettings, rng,
             accept) -> tuple[Descent, int, int, bool]:
    """solve_ik's descents: from q0 (μ = ``settings.seed_damping``), then from restarts until one
    converges (and `accept`, if given, takes it) or the budget is spent. Returns the best descent,
    the restarts, the solutions `accept` rejected and whether the best is one of them.
    Frame goals run the whole loop in one call to the compiled core (``compiled.solver_for``)."""
    generator = None
    core = compiled.solver_for(problem, settings)
    if core is not None:
        def candidates() -> np.ndarray:  # a restart's random configurations: the same stream as restart's
            nonlocal generator
            generator = generator or as_generator(rng)
            return problem.joints.sample(generator, q0, settings.restart_spread, settings.restart_candidates)

        q, r, G, converged, budget.iterations, restarts, rejected, best_rejected = core.solve(
            q0, budget.deadline, float(budget.max_iterations), candidates, accept)
        return Descent(q, r, G, converged), restarts, rejected, best_rejected
    best, restarts = None, 0
    failed = []  # where the descents so far ended, short of the goals (or in collision)
    rejected, best_rejected = 0, False
    result = descend(problem, q0, budget, settings, settings.seed_damping)
    while True:
        valid = not (result.converged and accept is not None and not accept(result.q))
        if not valid:  # a solution in collision: restart elsewhere
            rejected += 1
            result = Descent(result.q, result.r, result.G, False)
        if best is None or (valid and (best_rejected or result.G < best.G)):
            best, best_rejected = result, not valid
        if result.converged or budget.exhausted:
            break
        failed.append(result.q)
        generator = generator or as_generator(rng)
        start = restart(problem, generator, q0, budget, settings)
        if start is None:
            break
        restarts += 1
        avoid = np.array(failed) if settings.revisit_radius > 0 else None
        result = descend(problem, start[0], budget, settings, evaluated=start[1], avoid=avoid)
    return best, restarts, rejected, best_rejected
