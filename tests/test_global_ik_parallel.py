"""solve_many (serial, local processes, a local Dask cluster) and reachability maps."""

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt


def ur5_targets(ur5, n, seed=0):
    rng = np.random.default_rng(seed)
    return [{"tool0": ur5.frame_pose(ur5.random_configuration(rng), "tool0")} for _ in range(n)]


def same_results(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.q, y.q)
        assert (x.success, x.iterations, x.restarts, x.errors) == (y.success, y.iterations, y.restarts, y.errors)


@pytest.fixture(scope="module")
def serial(ur5):
    targets = ur5_targets(ur5, 60)
    # One unreachable target: it uses its whole budget and must come back as a failure.
    targets[17] = {"tool0": pin.SE3(np.eye(3), np.array([2.0, 2.0, 0.0]))}
    return targets, ikt.solve_many(ur5, targets, workers=1, progress=False)


def test_serial_matches_solve_ik(ur5, serial):
    targets, results = serial
    assert [r.success for r in results].count(False) == 1 and not results[17].success
    # Target i draws its restarts from child i of SeedSequence(rng): solve_ik with that stream agrees.
    for i in (0, 17, 42):
        single = ikt.solve_ik(ur5, targets[i], timeout=None, max_iterations=500,
                              rng=np.random.SeedSequence(np.random.SeedSequence(0).entropy, spawn_key=(i,)))
        np.testing.assert_array_equal(single.q, results[i].q)
    for t, r in zip(targets, results):
        if r.success:
            M = ur5.frame_pose(r.q, "tool0")
            err = np.concatenate((M.translation - t["tool0"].translation, pin.log3(M.rotation @ t["tool0"].rotation.T)))
            assert np.max(np.abs(err)) <= 1e-5


def test_processes_match_serial(ur5, serial):
    targets, results = serial
    same_results(ikt.solve_many(ur5, targets, workers=2, chunk_size=7, progress=False), results)


def test_task_lists_in_processes(panda):
    """Task stacks (hand goal + posture preference) travel to the workers too."""
    rng = np.random.default_rng(2)
    jobs = [[ikt.FrameTask("panda_hand_tcp", panda.frame_pose(panda.random_configuration(rng), "panda_hand_tcp")),
             ikt.PostureTask(panda.home, priority=1)] for _ in range(4)]
    serial = ikt.solve_many(panda, jobs, workers=1, progress=False)
    assert all(r.success for r in serial)
    same_results(ikt.solve_many(panda, jobs, workers=2, chunk_size=1, progress=False), serial)


def test_dask_local_cluster_matches_serial(ur5, serial):
    import distributed  # the 'distributed' extra, installed by the 'test' extra
    targets, results = serial
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None, processes=True) as cluster:
        with distributed.Client(cluster) as client:
            same_results(ikt.solve_many(ur5, targets, client=client, progress=False), results)
        # A scheduler address works too (the client is opened and closed by solve_many).
        same_results(ikt.solve_many(ur5, targets[:10], client=cluster.scheduler_address, progress=False), results[:10])


def test_per_target_seeds_and_bad_input(ur5):
    targets = ur5_targets(ur5, 3, seed=1)
    seeds = np.array([ur5.home, ur5.neutral(), ur5.home])
    results = ikt.solve_many(ur5, targets, seed=seeds, workers=1, progress=False)
    assert all(r.success for r in results)
    with pytest.raises(ikt.DimensionError):
        ikt.solve_many(ur5, targets, seed=seeds[:2], progress=False)
    with pytest.raises(ikt.UnknownNameError):
        ikt.solve_many(ur5, targets + [{"tool9": targets[0]["tool0"]}], progress=False)
    with pytest.raises(ikt.InvalidSettingError):
        ikt.solve_many(ur5, targets, workers=0)
    with pytest.raises(ikt.InvalidSettingError):
        ikt.solve_many(ur5, targets, client=42)
    assert ikt.solve_many(ur5, [], progress=False) == []


def test_reachability_map(ur5, tmp_path):
    """Position-only map along a ray: reachable up to the UR5's reach (about 0.95 m), not beyond."""
    positions = np.array([[x, 0.2, 0.3] for x in np.arange(-1.4, 1.41, 0.2)])
    reach = ikt.reachability_map(ur5, "tool0", positions, workers=1, progress=False, max_iterations=300)
    distance = np.linalg.norm(positions - [0.0, 0.0, 0.089159], axis=1)  # from the shoulder
    assert np.all(reach.fraction[distance < 0.8] == 1.0)
    assert np.all(reach.fraction[distance > 1.1] == 0.0)
    path = reach.save(tmp_path / "ur5_reach")
    loaded = ikt.ReachabilityMap.load(path)
    np.testing.assert_array_equal(loaded.reachable, reach.reachable)
    np.testing.assert_array_equal(loaded.positions, reach.positions)
    assert loaded.frame == "tool0" and loaded.robot == "ur5"
    pytest.importorskip("matplotlib")
    reach.plot(tmp_path / "ur5_reach.png")
    assert (tmp_path / "ur5_reach.png").stat().st_size > 1000


def test_reachability_with_orientations(ur5):
    from ik_toolkit.global_ik import grid, random_rotations

    positions = grid([0.3, -0.1, 0.2], [1.1, 0.1, 0.2], 0.4)
    assert positions.shape == (3, 3)  # x = 0.3, 0.7, 1.1
    rotations = random_rotations(5, rng=3)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", rotations, rotations), np.broadcast_to(np.eye(3), (5, 3, 3)), atol=1e-12)
    reach = ikt.reachability_map(ur5, "tool0", positions, orientations=rotations, workers=1, progress=False)
    assert reach.reachable.shape == (3, 5)
    # Entry (i, j) is solve_ik on pose (R_j, p_i), target number i * 5 + j of solve_many.
    entropy = np.random.SeedSequence(0).entropy
    for i in range(3):
        for j in range(5):
            single = ikt.solve_ik(ur5, {"tool0": pin.SE3(rotations[j], positions[i])}, timeout=None, max_iterations=500,
                                  rng=np.random.SeedSequence(entropy, spawn_key=(i * 5 + j,)))
            assert single.success == reach.reachable[i, j]
    np.testing.assert_array_equal(reach.fraction[positions[:, 0] < 0.5], 1.0)
    np.testing.assert_array_equal(reach.fraction[positions[:, 0] > 1.0], 0.0)  # beyond the reach
    with pytest.raises(ikt.DimensionError):
        ikt.reachability_map(ur5, "tool0", positions[:, :2])
    with pytest.raises(ikt.UnknownNameError):
        ikt.reachability_map(ur5, "tool", positions)


# ---------------------------------------------------------------------------- workers that die, Ctrl-C, lost clusters
class DiesInWorkers(ikt.FrameTask):
    """A goal whose evaluation ends the process it runs in, unless that is the test's own process
    (the targets are checked there first): a worker crashing in native code, or killed."""

    def __init__(self, frame, target, parent: int):
        super().__init__(frame, target, name="dies")
        self.parent = parent

    def _compute(self, robot):
        if os.getpid() != self.parent:
            os._exit(3)
        return super()._compute(robot)


def test_a_dead_worker_costs_only_its_own_target(ur5, serial):
    targets, results = serial
    jobs = list(targets[:30])
    jobs[13] = [DiesInWorkers("tool0", targets[13]["tool0"], os.getpid())]
    out = ikt.solve_many(ur5, jobs, workers=2, chunk_size=5, progress=False)
    assert len(out) == 30 and [i for i, r in enumerate(out) if r.failure] == [13]
    # (the exit code is in the reason when the pool still held the dead process to read it from)
    assert not out[13].success and "target 13" in out[13].failure
    assert "exit code 3" in out[13].failure or out[13].failure.endswith(" died"), out[13].failure
    assert ur5.within_limits(out[13].q)
    # every other target: exactly the result it gets when nothing dies (its own restart stream)
    same_results([r for i, r in enumerate(out) if i != 13], [r for i, r in enumerate(results[:30]) if i != 13])
    assert all(r.failure is None for r in results)


CTRL_C_CHILD = """
import os, time, numpy as np, pinocchio as pin
import ik_toolkit as ikt

class Marked(ikt.FrameTask):  # one line in the marks file per solve that starts (in a worker)
    def _bind(self, robot):
        with open(os.environ["MARKS"], "a") as f:
            f.write("x\\n")
        time.sleep(0.02)  # (a solve that fails fast must not let the 400 all start before the interrupt)
        super()._bind(robot)

panda = ikt.load_robot("panda")
far = pin.SE3(np.eye(3), np.array([3.0, 0.0, 0.5]))  # out of reach: each solve spends its whole budget
jobs = [[Marked("panda_hand_tcp", far, name=f"hand{i}")] for i in range(400)]
try:
    ikt.solve_many(panda, jobs, workers=2, chunk_size=1, max_iterations=2000, progress=False)
    print("finished")
except KeyboardInterrupt:
    print("interrupted")
"""


def test_ctrl_c_cancels_the_queued_work_and_stops_the_workers(tmp_path):
    marks = tmp_path / "marks"
    child = subprocess.Popen([sys.executable, "-c", CTRL_C_CHILD], env=dict(os.environ, MARKS=str(marks)),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        while not marks.exists() or marks.read_text().count("x") < 3:  # the workers are solving
            assert child.poll() is None, child.stderr.read()
            time.sleep(0.05)
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=120)
    finally:
        if child.poll() is None:
            child.kill()
    assert out.strip() == "interrupted", err[-2000:]
    started = marks.read_text().count("x")
    time.sleep(1.0)
    assert marks.read_text().count("x") == started  # no worker goes on after the interrupt
    assert started < 400  # the queued solves never started


def test_a_cluster_whose_workers_all_die_still_returns_every_result(ur5, serial):
    import distributed

    targets, results = serial
    jobs = targets * 10  # 600 solves: the workers die while some are still queued
    expected = ikt.solve_many(ur5, jobs, workers=1, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None, processes=True) as cluster:
        with distributed.Client(cluster) as client:
            pids = list(client.run(os.getpid).values())
            done = threading.Event()

            def kill_all_workers():  # their nannies start new ones, without the scattered robot
                time.sleep(0.5)
                for pid in pids:
                    os.kill(pid, signal.SIGKILL)
                done.set()

            threading.Thread(target=kill_all_workers, daemon=True).start()
            out = ikt.solve_many(ur5, jobs, client=client, chunk_size=2, progress=False)
            assert done.wait(10)
    same_results(out, expected)


def test_a_cluster_without_workers_is_a_clear_error(ur5, serial, monkeypatch):
    import distributed

    from ik_toolkit.global_ik import parallel

    targets, _ = serial
    monkeypatch.setattr(parallel, "DASK_WORKER_WAIT", 1.0)
    with distributed.LocalCluster(n_workers=0, dashboard_address=None, processes=True) as cluster:
        with distributed.Client(cluster) as client:
            with pytest.raises(ikt.WorkersLostError, match="no worker for 1 s.*0 of 5 targets"):
                ikt.solve_many(ur5, targets[:5], client=client, progress=False)

