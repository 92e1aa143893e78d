"""Files are replaced atomically, and read back without pickles, with errors naming the file.

A write that fails part-way (a file-size limit, Ctrl-C, an error in the writer) must leave
the previous file exactly as it was and no temporary file behind.
"""

import os
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest

import ik_toolkit as ikt
from ik_toolkit import files
from ik_toolkit.global_ik import ReachabilityMap

resource = pytest.importorskip("resource")  # POSIX: RLIMIT_FSIZE


def small_trajectory(n=3, nq=6):
    times = np.arange(n) * 0.1
    return ikt.Trajectory(times, np.zeros((n, nq)) + np.arange(n)[:, None], np.zeros((n, nq)),
                          errors={"T": {"position": np.linspace(1.0, 0.0, n)}}, info={"robot": "ur5", "task": "T"})


def same_trajectory(a, b):
    for name in ("times", "q", "v"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.info == b.info and a.errors.keys() == b.errors.keys()


def run_limited(code: str, limit_bytes: int) -> subprocess.CompletedProcess:
    """Run `code` in a fresh interpreter whose files may not grow past `limit_bytes` (RLIMIT_FSIZE)."""
    prelude = textwrap.dedent(f"""
        import resource, signal
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit then fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, ({limit_bytes}, {limit_bytes}))
    """)
    return subprocess.run([sys.executable, "-c", prelude + textwrap.dedent(code)], capture_output=True, text=True, timeout=600)


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".part"))


def test_a_save_cut_short_by_the_file_size_limit_keeps_the_previous_file(tmp_path):
    path = tmp_path / "motion.npz"
    good = small_trajectory()
    good.save(path)
    before = path.read_bytes()
    assert len(before) < 64_000
    # 20 000 samples x 50 coordinates: several MB, far past a 64 kB limit
    done = run_limited(f"""
        import numpy as np, ik_toolkit as ikt
        n = 20000
        ikt.Trajectory(np.arange(n) * 0.01, np.random.default_rng(0).normal(size=(n, 50)), np.zeros((n, 50))).save({str(path)!r})
    """, 64_000)
    assert done.returncode != 0 and "File too large" in done.stderr, done.stderr[-2000:]
    assert path.read_bytes() == before
    same_trajectory(ikt.Trajectory.load(path), good)
    assert leftovers(tmp_path) == []


def test_a_recording_cut_short_by_the_file_size_limit_keeps_the_previous_one(tmp_path):
    path = tmp_path / "reach.html"
    path.write_text("<html>the good recording</html>")
    done = run_limited(f"""
        import ik_toolkit as ikt
        from ik_toolkit.viz import Viewer
        ur5 = ikt.load_robot("ur5")
        Viewer(ur5).record(ur5.home, {str(path)!r})  # about 4 MB: the meshes
    """, 1_000_000)
    assert done.returncode != 0 and "File too large" in done.stderr, done.stderr[-2000:]
    assert path.read_text() == "<html>the good recording</html>"
    assert leftovers(tmp_path) == []


def test_the_same_save_without_the_limit_writes_the_file(tmp_path):
    """The control of the two tests above: the writes they cut short succeed without the limit."""
    path = tmp_path / "motion.npz"
    small_trajectory().save(path)
    n = 20000
    big = ikt.Trajectory(np.arange(n) * 0.01, np.random.default_rng(0).normal(size=(n, 50)), np.zeros((n, 50)))
    big.save(path)
    assert path.stat().st_size > 64_000
    same_trajectory(ikt.Trajectory.load(path), big)


@pytest.mark.parametrize("interruption", [KeyboardInterrupt, OSError(28, "No space left on device")])
def test_a_writer_interrupted_mid_way_keeps_the_previous_file(tmp_path, monkeypatch, interruption):
    path = tmp_path / "reach.npz"
    good = ReachabilityMap("tool0", np.zeros((2, 3)), np.zeros((0, 3, 3)), np.array([[True], [False]]), "ur5")
    good.save(path)
    before = path.read_bytes()

    def half_then_fail(f, **arrays):  # writes part of an archive, then the interruption
        f.write(before[: len(before) // 2])
        raise interruption

    monkeypatch.setattr(np, "savez_compressed", half_then_fail)
    with pytest.raises(type(interruption) if isinstance(interruption, Exception) else interruption):
        ReachabilityMap("tool0", np.ones((5, 3)), np.zeros((0, 3, 3)), np.ones((5, 1), bool), "ur5").save(path)
    assert path.read_bytes() == before and leftovers(tmp_path) == []
    monkeypatch.undo()
    loaded = ReachabilityMap.load(path)
    np.testing.assert_array_equal(loaded.reachable, good.reachable)


def test_files_get_the_permissions_of_a_plain_open(tmp_path):
    umask = os.umask(0)
    os.umask(umask)
    path = files.write_bytes(tmp_path / "a" / "b.bin", b"data")  # missing folders are made
    assert path.read_bytes() == b"data"
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


def test_a_damaged_file_names_the_file_and_the_problem(tmp_path):
    path = tmp_path / "motion.npz"
    small_trajectory().save(path)
    path.write_bytes(path.read_bytes()[:200])  # truncated
    with pytest.raises(ikt.FileFormatError, match=r"motion\.npz is not a Trajectory.*damaged or truncated"):
        ikt.Trajectory.load(path)
    path.write_text("not an archive")
    with pytest.raises(ikt.FileFormatError, match=r"motion\.npz is not a Trajectory.*not an \.npz \(zip\) archive"):
        ikt.Trajectory.load(path)
    with pytest.raises(FileNotFoundError, match="elsewhere.npz"):
        ikt.Trajectory.load(tmp_path / "elsewhere.npz")
    with pytest.raises(ikt.InvalidSettingError, match="file name"):
        ikt.Trajectory.load(None)


def test_pickled_content_is_never_loaded_and_said_so(tmp_path):
    path = tmp_path / "motion.npz"
    np.savez(path, meta=np.array([{"info": {}}], dtype=object), times=np.zeros(1))
    with pytest.raises(ikt.FileFormatError) as err:
        ikt.Trajectory.load(path)
    assert "motion.npz" in str(err.value) and "pickled Python objects" in str(err.value)
    assert "allow_pickle" not in str(err.value)
    with pytest.raises(ikt.FileFormatError, match="pickled"):
        ReachabilityMap.load(path)


def test_a_file_of_another_kind_names_what_is_missing(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, times=np.zeros(2))
    with pytest.raises(ikt.FileFormatError, match=r"other\.npz is not a Trajectory.*no entry 'meta'"):
        ikt.Trajectory.load(path)
    small_trajectory().save(path)
    with pytest.raises(ikt.FileFormatError, match=r"other\.npz is not a ReachabilityMap.*no entry 'frame'"):
        ReachabilityMap.load(path)
    with zipfile.ZipFile(path) as archive:  # a well-formed archive whose q array is damaged
        entries = {name: archive.read(name) for name in archive.namelist()}
    entries["q.npy"] = b"\x93NUMPY garbage"
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in entries.items():
            archive.writestr(name, data)
    with pytest.raises(ikt.FileFormatError, match=r"other\.npz is not a Trajectory"):
        ikt.Trajectory.load(path)


def test_info_that_is_not_json_is_refused_before_the_file_is_touched(tmp_path):
    path = tmp_path / "motion.npz"
    small_trajectory().save(path)
    before = path.read_bytes()
    bad = small_trajectory()
    bad.info["callback"] = object()
    with pytest.raises(ikt.InvalidSettingError, match="JSON"):
        bad.save(path)
    assert path.read_bytes() == before and leftovers(tmp_path) == []
