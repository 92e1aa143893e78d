"""A recording opened in real headless Chromium: drawn, animated, offline.

Chromium comes from the test setup (``.ci/run`` installs Debian's ``chromium`` and
``chromium-driver``). Without it this test FAILS and says how to install it; set
``IKT_SKIP_BROWSER=1`` to skip it deliberately.
"""

from __future__ import annotations

import io
import json
import os
import re

import numpy as np
import pinocchio as pin
import pytest

from ik_toolkit.viz import Viewer
from ik_toolkit.viz import browser

N_FRAMES, DT = 30, 0.05


@pytest.fixture(scope="module")
def driver():
    if os.environ.get("IKT_SKIP_BROWSER") == "1":
        pytest.skip("IKT_SKIP_BROWSER=1: browser test skipped on request")
    try:
        with browser.chromium(900, 700, log_network=True) as d:
            yield d
    except browser.BrowserMissing as exc:
        pytest.fail(f"{exc}. (Set IKT_SKIP_BROWSER=1 to skip this test.)")


@pytest.fixture(scope="module")
def recording(ur5, tmp_path_factory):
    goal = ur5.random_configuration(np.random.default_rng(3), margin=0.1)
    qs = np.array([pin.interpolate(ur5.model, ur5.home, goal, s) for s in np.linspace(0, 1, N_FRAMES)])
    path = Viewer(ur5).record(qs, tmp_path_factory.mktemp("rec") / "ur5.html", dt=DT,
                              targets={"goal": ur5.frame_pose(goal, "tool0")})
    return qs, path


def pixels(driver) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(driver.get_screenshot_as_png())).convert("RGB"), dtype=float)


def set_visible(driver, path: list[str], visible: bool) -> None:
    driver.execute_script("viewer.scene_tree.find(arguments[0]).set_property('visible', arguments[1]);", path, visible)
    browser.wait_rendered(driver)


def test_recording_plays_in_chromium(driver, recording, ur5):
    qs, path = recording
    status = browser.load_recording(driver, path)
    assert status["iktReady"] == "true" and int(status["iktFrames"]) == N_FRAMES

    # The animation, as three.js holds it: one action per moving joint, N keys per track.
    keys = driver.execute_script(
        "return viewer.animator.actions.map(a => a.getClip().tracks.map(t => t.times.length));")
    assert len(keys) == 6 and all(n == N_FRAMES for tracks in keys for n in tracks)
    duration = driver.execute_script("return viewer.animator.duration;")
    assert duration == pytest.approx((N_FRAMES - 1) * DT)

    # Seeking moves each joint node where forward kinematics puts it at that frame.
    data = ur5.model.createData()
    for k in (0, N_FRAMES // 2, N_FRAMES - 1):
        browser.seek(driver, k * DT)
        shown = driver.execute_script(
            "return arguments[0].map(j => viewer.scene_tree.find(['meshcat', 'robot', 'visuals', j]).object.position.toArray());",
            list(ur5.model.names[1:]))
        pin.forwardKinematics(ur5.model, data, qs[k])
        expected = [data.oMi[j].translation for j in range(1, ur5.model.njoints)]
        assert np.allclose(shown, expected, atol=1e-6), k


def test_every_mesh_is_drawn_whole(driver, recording, ur5):
    """three.js holds every triangle of every visual mesh, each with a real material.

    (meshcat's own merge loses the multi-material parts of the UR5's Collada files; see
    ik_toolkit.viz.collada.)
    """
    _, path = recording
    browser.load_recording(driver, path)
    meshes = driver.execute_script("""
        const out = {};
        viewer.scene_tree.find(["meshcat", "robot", "visuals"]).object.traverse(o => {
            if (!o.isMesh) return;
            const g = o.geometry, materials = [].concat(o.material);
            out[o.parent.name] = [g.index ? g.index.count / 3 : g.attributes.position.count / 3,
                                  materials.every(m => m && m.isMaterial === true)];
        });
        return out;""")
    assert sorted(meshes) == sorted(g.name for g in ur5.visual_model.geometryObjects)
    for g in ur5.visual_model.geometryObjects:
        with open(g.meshPath, encoding="utf-8") as f:
            triangles = sum(int(n) for n in re.findall(r'<triangles[^>]*count="(\d+)"', f.read()))
        assert meshes[g.name] == [triangles, True], g.name


def test_robot_is_drawn(driver, recording):
    _, path = recording
    browser.load_recording(driver, path)
    browser.seek(driver, 0.0)
    set_visible(driver, ["Grid"], False)  # leave only the robot and the target over the background
    set_visible(driver, ["Axes"], False)
    with_robot = pixels(driver)
    set_visible(driver, ["meshcat", "robot"], False)
    without = pixels(driver)
    set_visible(driver, ["meshcat", "targets"], False)
    background = pixels(driver)
    set_visible(driver, ["meshcat", "robot"], True)
    robot_only = pixels(driver)

    changed = np.abs(with_robot - without).max(axis=2) > 40
    assert changed.mean() > 0.02, f"robot covers only {changed.mean():.2%} of the screenshot"
    assert with_robot.std() > 10 and background.std() < with_robot.std()  # not a blank or uniform picture
    # The robot is in view, not clipped at an edge: its pixels lie inside the frame's inner part.
    rows, cols = np.nonzero(np.abs(robot_only - background).max(axis=2) > 40)
    h, w = changed.shape
    assert rows.min() > 0.02 * h and rows.max() < 0.98 * h and cols.min() > 0.02 * w and cols.max() < 0.98 * w


def test_recording_makes_no_network_request(driver, recording):
    _, path = recording
    driver.get_log("performance")  # drop earlier entries
    browser.load_recording(driver, path)
    urls = []
    for entry in driver.get_log("performance"):
        message = json.loads(entry["message"])["message"]
        if message["method"] == "Network.requestWillBeSent":
            urls.append(message["params"]["request"]["url"])
    assert urls, "Chromium's network log is empty: the check would prove nothing"
    assert all(u.startswith(("file:", "data:", "blob:")) for u in urls), [u for u in urls if not u.startswith("file:")]


def test_screenshot_command_writes_the_picture(recording, tmp_path):
    from PIL import Image

    from ik_toolkit.cli import main

    if os.environ.get("IKT_SKIP_BROWSER") == "1":
        pytest.skip("IKT_SKIP_BROWSER=1: browser test skipped on request")
    _, path = recording
    png = tmp_path / "shot.png"
    assert main(["screenshot", str(path), str(png), "--time", "0.5", "--size", "640x480"], out=lambda *a, **k: None) == 0
    image = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    assert image.shape[1] == 640 and 300 < image.shape[0] <= 480
    assert image.std() > 10  # a picture, not a blank page
