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
import signal
import time
import uuid
from typing import Sequence

import numpy as np

from ..errors import DimensionError, InvalidSettingError, WorkersLostError, as_array, as_list, check_flag, check_int
from . import analytic
from .collision_check import configuration_filter
from .problem import IKProblem
from .solver import IKResult, LMSettings, check_budget, check_solve, scratch_robot, solve_closed_form, solve_ik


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
        chunk_size: targets per task sent to a worker, ≥ 1 (default: about 8 tasks per worker).
        progress: show a tqdm progress bar.
        rng: int seed ≥ 0 (or SeedSequence, or None for fresh entropy) from which target i
            gets its own restart stream.
        timeout: per-solve wall-time budget (s); None (default) keeps runs reproducible.
        max_iterations: per-solve iteration budget.
        **options: passed to solve_ik (tol, settings).

    Every argument and every target is checked here, before any work starts. A worker
    process that dies (killed, out of memory, a crash in native code) costs only the
    target it was solving: that result has ``success=False`` and ``failure`` says why, the
    others are kept (the chunks it held are solved again). Ctrl-C cancels the queued work
    and stops the workers at once. A Dask cluster whose workers are lost and restarted gets
    the lost chunks again; one left without workers for ``DASK_WORKER_WAIT`` s raises
    WorkersLostError.
    """
    targets = as_list(targets, "targets", "solve_ik targets (dicts frame -> pose / position, or task lists)")
    unknown = sorted(set(options) - SOLVE_OPTIONS)
    if unknown:
        raise InvalidSettingError(f"unknown option{'s' * (len(unknown) > 1)} {', '.join(unknown)} for solve_many; "
                                  f"it takes those of solve_ik: {', '.join(sorted(SOLVE_OPTIONS))}")
    settings = options.get("settings", LMSettings())
    check_solve(robot, rng, settings)
    if isinstance(rng, (np.random.Generator, np.random.BitGenerator)):
        raise InvalidSettingError("solve_many needs an int seed or a SeedSequence as rng (each target gets its own "
                                  "child stream of it), not a Generator")
    check_budget(timeout, max_iterations)
    if workers is not None:
        check_int(workers, "workers", minimum=1)
    if chunk_size is not None:
        check_int(chunk_size, "chunk_size", minimum=1)
    check_flag(progress, "progress")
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
            IKProblem(robot, t, tol, scratch=scratch, length_scale=settings.length_scale)
    if n == 0:
        return []
    entropy = np.random.SeedSequence(rng).entropy if not isinstance(rng, np.random.SeedSequence) else rng.entropy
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


#: solve_ik's options that solve_many passes on (budget and rng are its own arguments)
SOLVE_OPTIONS = frozenset({"tol", "settings", "method", "collision"})
#: seconds a Dask cluster may be without any worker before solve_many gives up
DASK_WORKER_WAIT = 30.0


def _chunk_size(n: int, parallelism: int) -> int:
    """About 8 chunks per worker: balances the load and amortises the per-task overhead."""
    return max(1, -(-n // (8 * max(1, parallelism))))


def _chunks(targets, seeds, size: int) -> list[tuple[int, list, list]]:
    return [(a, targets[a:a + size], seeds[a:a + size]) for a in range(0, len(targets), size)]


def _singles(chunks) -> list[tuple[int, list, list]]:
    """The chunks cut into one-target chunks."""
    return [(a + k, [t], [s]) for a, ts, ss in chunks for k, (t, s) in enumerate(zip(ts, ss))]


def _seeds(robot, seed, n: int) -> list[np.ndarray]:
    if seed is None:
        return [robot.home] * n
    arr = as_array(seed, "seed")
    if arr.ndim == 1:
        q = robot.check_q(arr, "seed")
        return [q] * n
    if arr.ndim != 2 or arr.shape[0] != n:
        raise DimensionError(f"seed has shape {arr.shape}: give one configuration (nq,) or one per target ({n}, nq)")
    return [robot.check_q(row, f"seed {i}") for i, row in enumerate(arr)]


def _failed(robot, seed: np.ndarray, reason: str) -> IKResult:
    """The result of a target whose solve never finished: its seed (within the limits), no success."""
    return IKResult(q=robot.clip_to_limits(np.array(seed, dtype=float)), success=False, errors={}, iterations=0,
                    restarts=0, time=0.0, failure=reason)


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


# ---------------------------------------------------------------------------- local processes
def _ignore_interrupts() -> None:
    """Worker initializer: Ctrl-C reaches the whole process group; the parent alone handles it
    (it stops the workers), so that they do not each print a KeyboardInterrupt traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop(pool) -> None:
    """Cancel the queued chunks and end the worker processes now (not after their chunks)."""
    pool.shutdown(wait=False, cancel_futures=True)
    # The executor has no public way to end running work before Python 3.14 (terminate_workers).
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.terminate()


def _on_processes(workers, robot, chunks, entropy, options, progress, n) -> list[IKResult]:
    """Chunks on a process pool. A pool broken by a dead worker loses every unfinished chunk:
    those run again in a fresh pool, as single targets; when a round finishes none of them,
    they run one at a time, which finds the target whose worker dies (reported failed)."""
    payload = _portable(robot)
    out: list[IKResult | None] = [None] * n
    with _bar(progress, n) as bar:
        while chunks:
            lost = _pool_round(workers, payload, chunks, entropy, options, out, bar)
            if not lost:
                break
            if any(len(t) > 1 for _, t, _ in lost):
                chunks = _singles(lost)
            elif len(lost) < len(chunks):
                chunks = lost
            else:
                _one_at_a_time(robot, payload, lost, entropy, options, out, bar)
                chunks = []
    return out


def _pool_round(workers, payload, chunks, entropy, options, out, bar) -> list:
    """Run `chunks` on a fresh pool, results into `out`; returns the chunks lost to a broken pool."""
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(max_workers=min(workers, len(chunks)), initializer=_ignore_interrupts)
    lost = []
    try:
        futures = {pool.submit(_solve_chunk_remote, payload, a, t, s, entropy, options): (a, t, s) for a, t, s in chunks}
        for future in as_completed(futures):
            a, t, s = futures[future]
            try:
                results = future.result()
            except BrokenProcessPool:
                lost.append((a, t, s))
                continue
            out[a:a + len(results)] = results
            bar.update(len(results))
    except BaseException:  # Ctrl-C, or an error in a solve: stop everything before raising
        _stop(pool)
        raise
    pool.shutdown(wait=True)
    return sorted(lost, key=lambda chunk: chunk[0])


def _one_at_a_time(robot, payload, singles, entropy, options, out, bar) -> None:
    """Single targets, one at a time on one worker: a target whose worker dies is reported failed."""
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    pool = None
    try:
        for a, t, s in singles:
            pool = pool or ProcessPoolExecutor(max_workers=1, initializer=_ignore_interrupts)
            future = pool.submit(_solve_chunk_remote, payload, a, t, s, entropy, options)
            processes = list((getattr(pool, "_processes", None) or {}).values())  # to read the exit code
            try:
                out[a] = future.result()[0]
            except BrokenProcessPool:
                out[a] = _failed(robot, s[0], f"the worker process solving target {a} {_death(processes)}")
                pool.shutdown(wait=False)
                pool = None
            bar.update(1)
    except BaseException:
        if pool is not None:
            _stop(pool)
        raise
    if pool is not None:
        pool.shutdown(wait=True)


def _death(processes) -> str:
    """How a pool's worker ended: "died with exit code 3", "was killed by signal SIGKILL"."""
    for process in processes:
        process.join(timeout=5.0)  # (a dead process is reaped at once; a loaded machine may take a while)
        code = process.exitcode
        if code is not None and code < 0:
            return f"was killed by signal {signal.Signals(-code).name}"
        if code:
            return f"died with exit code {code}"
    return "died"


# ---------------------------------------------------------------------------- Dask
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
    """Chunks on a Dask cluster. The robot is scattered to the workers; if they are all lost
    (killed and restarted by their nannies) the scattered copy goes with them and the chunks
    that needed it are cancelled: they are sent again with a new copy, a few times at most.
    A chunk whose workers keep dying (Dask's KilledWorker) is reported failed, target by target;
    Dask also counts the deaths against the chunks queued on those workers, so with few allowed
    failures (``distributed.scheduler.allowed-failures``, default 3) an innocent chunk can be
    reported failed with it."""
    out: list[IKResult | None] = [None] * n
    with _bar(progress, n) as bar:
        for _ in range(DASK_RESUBMITS + 1):
            chunks = _dask_round(client, robot, chunks, entropy, options, out, bar)
            if not chunks:
                return out
    done = sum(r is not None for r in out)
    raise WorkersLostError(f"the Dask workers kept losing the robot model (all workers lost {DASK_RESUBMITS + 1} times); "
                           f"{done} of {n} targets were solved, the rest never ran")


#: times the chunks lost with all of a cluster's workers are sent again
DASK_RESUBMITS = 3


def _dask_round(client, robot, chunks, entropy, options, out, bar) -> list:
    """Run `chunks` on the cluster, results into `out`; returns the chunks cancelled because their
    workers (and the scattered robot) were lost."""
    from concurrent.futures import CancelledError

    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    _wait_for_workers(client, sum(r is not None for r in out), len(out))
    payload = client.scatter(_portable(robot), broadcast=True)
    futures = {client.submit(_solve_chunk_remote, payload, a, t, s, entropy, options, pure=False): (a, t, s)
               for a, t, s in chunks}
    lost = []
    try:
        ready = as_completed(futures)
        while not ready.is_empty():
            done = ready.next_batch(block=False)
            if not done:  # polled, so that a cluster left without workers is noticed
                time.sleep(0.05)
                _wait_for_workers(client, sum(r is not None for r in out), len(out))
                continue
            for future in done:
                a, t, s = futures[future]
                try:
                    results = future.result()
                except KilledWorker as exc:
                    results = [_failed(robot, seed, f"the Dask workers solving target {a + k} kept dying ({exc})")
                               for k, seed in enumerate(s)]
                except CancelledError:
                    lost.append((a, t, s))
                    continue
                out[a:a + len(results)] = results
                bar.update(len(results))
    except BaseException:
        client.cancel(list(futures))
        raise
    return sorted(lost, key=lambda chunk: chunk[0])


def _wait_for_workers(client, done: int, n: int) -> None:
    """Return once the cluster has a worker; WorkersLostError after DASK_WORKER_WAIT s without one."""
    if client.nthreads():
        return
    try:
        client.wait_for_workers(1, timeout=DASK_WORKER_WAIT)
    except TimeoutError:
        address = getattr(getattr(client, "scheduler", None), "address", "?")
        raise WorkersLostError(f"the Dask cluster at {address} has had no worker for "
                               f"{DASK_WORKER_WAIT:g} s (all lost or none started); {done} of {n} targets were solved, "
                               "the rest never ran") from None
