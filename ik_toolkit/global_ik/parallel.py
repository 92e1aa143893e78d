"""Many IK solves in parallel: local processes by default, a Dask cluster on request.

Why Dask (``distributed``) rather than Ray: it is pure Python and light to install (no
object store or daemon), its ``LocalCluster`` starts in a second or two for tests and
laptops, and the same ``Client`` API reaches a remote scheduler by address. Each solve
is independent and a few hundred microseconds long, so the work is sent in chunks and
the robot model is shipped once per worker.

Tip: Dask workers sample their Python stacks every 10 ms for the dashboard's profile,
which slows these pure-Python solves by about a third; start clusters with
``dask.config.set({"distributed.worker.profile.enabled": False})`` for throughput.

Reproducibility: target i draws its restarts from ``SeedSequence(rng).spawn`` child i,
whatever the chunking or the worker that runs it, and the default budget is a number
of iterations, not a timeout (a loaded worker would otherwise stop earlier). Serial,
process and cluster runs then return identical configurations.
"""

from __future__ import annotations

import os
import pickle
import uuid
from typing import Sequence

import numpy as np

from ..errors import DimensionError, InvalidSettingError
from . import analytic
from .problem import IKProblem
from .collision_check import configuration_filter
from .solver import IKResult, check_budget, scratch_robot, solve_closed_form, solve_ik


def _portable(robot) -> tuple[str, bytes]:
    """What a worker needs to rebuild the robot: a token and its pickled Pinocchio model
    (geometry is not needed)."""
    return uuid.uuid4().hex, pickle.dumps((robot.model, robot.name))


_worker_robots: dict[str, object] = {}


def _worker_robot(payload: tuple[str, bytes]):
    """The robot of `payload`, rebuilt once per worker process (keyed by the payload's token)."""
    from ..robot import Robot

    token, model_bytes = payload
    robot = _worker_robots.get(token)
    if robot is None:
        _worker_robots.clear()  # one robot at a time: a worker serves one solve_many call
        model, name = pickle.loads(model_bytes)
        robot = _worker_robots[token] = Robot(model, name=name)
    return robot


def _solve_chunk(robot, start: int, targets: Sequence, seeds: Sequence[np.ndarray], entropy, options: dict) -> list[IKResult]:
    return [
        solve_ik(robot, t, seed=s, rng=np.random.SeedSequence(entropy, spawn_key=(start + k,)), **options)
        for k, (t, s) in enumerate(zip(targets, seeds))
    ]


def _solve_chunk_remote(payload: tuple[str, bytes], start: int, targets, seeds, entropy, options) -> list[IKResult]:
    return _solve_chunk(_worker_robot(payload), start, targets, seeds, entropy, options)


def solve_many(robot, targets: Sequence, seed=None, *, workers: int | None = None, client=None,
               chunk_size: int | None = None, progress: bool = True, rng=0, timeout: float | None = None,
               max_iterations: int | None = 500, **options) -> list[IKResult]:
    """Solve every entry of `targets` with :func:`solve_ik`; results in the same order.

    Args:
        robot: the Robot.
        targets: sequence of solve_ik targets (dicts frame -> pose / position, or task lists).
        seed: start configuration(s): None (``robot.home``), one (nq,) or one per target (N, nq).
        workers: local processes; default ``os.cpu_count()``; 1 solves in this process. By
            default, targets that all take the closed form (``ik_toolkit.global_ik.analytic``)
            are solved in this process (about 0.1 ms each: less than shipping them).
        client: a ``dask.distributed.Client`` or a scheduler address (``"tcp://host:8786"``);
            then the cluster does the work and `workers` is ignored.
        chunk_size: targets per task sent to a worker (default: about 8 tasks per worker).
        progress: show a tqdm progress bar.
        rng: int seed (or SeedSequence, or None for fresh entropy) from which target i
            gets its own restart stream.
        timeout: per-solve wall-time budget (s); None (default) keeps runs reproducible.
        max_iterations: per-solve iteration budget.
        **options: passed to solve_ik (tol, settings).
    """
    targets = list(targets)
    check_budget(timeout, max_iterations)
    if workers is not None and (not isinstance(workers, (int, np.integer)) or workers < 1):
        raise InvalidSettingError(f"workers must be an integer >= 1, got {workers!r}")
    n = len(targets)
    seeds = _seeds(robot, seed, n)
    tol = options.get("tol", 1e-5)
    # Poses with a closed form (tens of µs each) are solved here: shipping them to processes
    # costs more than solving them. Their dispatch validates them.
    closed_form = None
    if client is None and workers is None and n > 0 and options.get("method", "auto") != "numeric":
        closed_form = [analytic.dispatch(robot, t, options.get("method", "auto")) for t in targets]
        if any(c is None for c in closed_form):
            closed_form = None
    if closed_form is None:
        scratch = scratch_robot(robot)
        for t in targets:  # malformed targets (unknown frame, NaN ...) fail here, not in a worker
            IKProblem(robot, t, tol, scratch=scratch)
    if n == 0:
        return []
    entropy = np.random.SeedSequence(rng).entropy
    options = dict(options, timeout=timeout, max_iterations=max_iterations)
    if client is not None:
        client, owned = _dask_client(client)
        try:
            size = chunk_size or _chunk_size(n, sum(client.nthreads().values()))
            return _on_dask(client, robot, _chunks(targets, seeds, size), entropy, options, progress, n)
        finally:
            if owned:
                client.close()
    if closed_form is not None:
        return _closed_forms(robot, closed_form, targets, seeds, entropy, options, progress)
    workers = workers or os.cpu_count() or 1
    if workers == 1 or n == 1:
        return _serial(robot, targets, seeds, entropy, options, progress)
    size = chunk_size or _chunk_size(n, workers)
    return _on_processes(workers, robot, _chunks(targets, seeds, size), entropy, options, progress, n)


def _chunk_size(n: int, parallelism: int) -> int:
    """About 8 chunks per worker: balances the load and amortises the per-task overhead."""
    return max(1, -(-n // (8 * max(1, parallelism))))


def _chunks(targets, seeds, size: int) -> list[tuple[int, list, list]]:
    return [(a, targets[a:a + size], seeds[a:a + size]) for a in range(0, len(targets), size)]


def _seeds(robot, seed, n: int) -> list[np.ndarray]:
    if seed is None:
        return [robot.home] * n
    arr = np.asarray(seed, dtype=float)
    if arr.ndim == 1:
        q = robot.check_q(arr, "seed")
        return [q] * n
    if arr.ndim != 2 or arr.shape[0] != n:
        raise DimensionError(f"seed has shape {arr.shape}: give one configuration (nq,) or one per target ({n}, nq)")
    return [robot.check_q(row, f"seed {i}") for i, row in enumerate(arr)]


def _bar(progress: bool, n: int):
    from tqdm.auto import tqdm

    return tqdm(total=n, disable=not progress, desc="solve_many", unit="target")


def _serial(robot, targets, seeds, entropy, options, progress) -> list[IKResult]:
    results = []
    with _bar(progress, len(targets)) as bar:
        for i, (t, s) in enumerate(zip(targets, seeds)):
            results.extend(_solve_chunk(robot, i, [t], [s], entropy, options))
            bar.update(1)
    return results


def _closed_forms(robot, closed_form, targets, seeds, entropy, options, progress) -> list[IKResult]:
    """Every target by its dispatched closed form, in this process; solve_ik for the near misses."""
    import time

    accept = configuration_filter(robot, options.get("collision", False))
    tol, method = options.get("tol", 1e-5), options.get("method", "auto")
    results = []
    with _bar(progress, len(targets)) as bar:
        for i, (dispatched, t, s) in enumerate(zip(closed_form, targets, seeds)):
            result = solve_closed_form(robot, dispatched, s, tol, method, accept, time.perf_counter())
            results.append(result if result is not None else _solve_chunk(robot, i, [t], [s], entropy, options)[0])
            bar.update(1)
    return results


def _gather(futures: dict, as_completed, n: int, progress: bool) -> list[IKResult]:
    """Results of chunk futures (future -> index of its first target) in target order."""
    out: list[IKResult | None] = [None] * n
    with _bar(progress, n) as bar:
        for future in as_completed(futures):
            a = futures[future]
            results = future.result()
            out[a:a + len(results)] = results
            bar.update(len(results))
    return out


def _on_processes(workers, robot, chunks, entropy, options, progress, n) -> list[IKResult]:
    from concurrent.futures import ProcessPoolExecutor, as_completed

    payload = _portable(robot)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(_solve_chunk_remote, payload, a, t, s, entropy, options): a for a, t, s in chunks}
        return _gather(futures, as_completed, n, progress)


def _dask_client(client):
    """(Client, created here?) from a Client or a scheduler address (closed by the caller)."""
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise InvalidSettingError("a Dask client needs the 'distributed' package: pip install ik_toolkit[distributed]") from exc
    if isinstance(client, Client):
        return client, False
    if isinstance(client, str):
        return Client(client), True
    raise InvalidSettingError(f"client must be a dask.distributed.Client or a scheduler address, got {type(client).__name__}")


def _on_dask(client, robot, chunks, entropy, options, progress, n) -> list[IKResult]:
    from distributed import as_completed

    payload = client.scatter(_portable(robot), broadcast=True)
    futures = {client.submit(_solve_chunk_remote, payload, a, t, s, entropy, options, pure=False): a for a, t, s in chunks}
    return _gather(futures, as_completed, n, progress)
