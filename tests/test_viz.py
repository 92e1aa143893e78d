"""The viewer without a browser: what a recording holds, and the live viewer's scene."""

from __future__ import annotations

import re
from html.parser import HTMLParser

import coal
import numpy as np
import pinocchio as pin
import pytest

import ik_toolkit as ikt
from ik_toolkit.viz import Viewer, as_frames, collada
from ik_toolkit.viz.recording import decode_scene, scene_payload

# The only URLs a recording may contain: XML namespace names, which are never fetched.
NAMESPACES = {"http://www.w3.org/1999/xhtml", "http://www.collada.org/2005/11/COLLADASchema"}
# Absolute URLs, and protocol-relative ones ("//cdn.example.org/...") as they start a string or url(,
# or a CDN host anywhere ("//cdn." + a name: base64 text, which holds no dot, never matches it).
URL = re.compile(r"https?://[^\s\"'<>)]+|[\"'(=]\s*//(?:[a-z0-9-]+\.)+[a-z]{2,}[^\s\"'<>)]*|//cdn\.[a-z][^\s\"'<>)]*", re.I)


def motion(robot, n=12, seed=0):
    """n configurations from home towards a random one (geodesic interpolation)."""
    goal = robot.random_configuration(np.random.default_rng(seed), margin=0.1)
    return np.array([pin.interpolate(robot.model, robot.home, goal, s) for s in np.linspace(0, 1, n)])


def commands_of(page: str) -> list[dict]:
    return decode_scene(scene_payload(page))


def by_type(commands, kind):
    return [c for c in commands if c["type"] == kind]


class _Attributes(HTMLParser):
    def __init__(self):
        super().__init__()
        self.links = []

    def handle_starttag(self, tag, attrs):
        self.links += [(tag, k, v) for k, v in attrs if k in ("src", "href", "data", "poster", "srcset")]


def strings_in(obj):
    """Every str inside a decoded command (mesh files, resources, names)."""
    if isinstance(obj, str):
        yield obj
    elif isinstance(obj, bytes):
        yield obj.decode("latin-1")
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from strings_in(k)
            yield from strings_in(v)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            yield from strings_in(v)


@pytest.fixture(scope="module")
def ur5_page(ur5):
    qs = motion(ur5, n=12)
    target = ur5.frame_pose(qs[-1], "tool0")
    page = Viewer(ur5).html(qs, dt=0.05, targets={"goal": target})
    return qs, target, page


def test_recording_has_no_network_reference(ur5_page):
    _, _, page = ur5_page
    parser = _Attributes()
    parser.feed(page)
    assert parser.links == []  # no <script src>, <link href>, <img src>: everything is inline
    assert "<link" not in page and "@import" not in page
    found = set(URL.findall(page))
    for command in commands_of(page):
        for text in strings_in(command):
            found |= set(URL.findall(text))
    assert found <= NAMESPACES, found - NAMESPACES
    assert 'id="ikt-scene"' in page and "handle_command_bytearray" in page  # the scene and meshcat's viewer are inline


def test_recording_embeds_every_mesh(ur5, ur5_page):
    _, _, page = ur5_page
    objects = {c["path"]: c for c in by_type(commands_of(page), "set_object")}
    for g in ur5.visual_model.geometryObjects:
        path = f"/meshcat/robot/visuals/{ur5.model.names[g.parentJoint]}/{g.name}"
        assert path in objects, path
        obj = objects[path]["object"]["object"]
        assert obj["type"] == "_meshfile_object" and obj["format"] == "dae"
        with open(g.meshPath, encoding="utf-8") as f:
            assert obj["data"] == collada.split_materials(f.read())  # the whole Collada file (see collada.py)
    assert not any("/collisions/" in p for p in objects)  # collision geometry off by default


def test_recording_holds_the_whole_animation(ur5, ur5_page):
    qs, target, page = ur5_page
    commands = commands_of(page)
    (animation,) = by_type(commands, "set_animation")
    assert commands[-1] is animation  # after the objects it animates
    clips = {a["path"]: a["clip"] for a in animation["animations"]}
    joints = sorted({ur5.model.names[g.parentJoint] for g in ur5.visual_model.geometryObjects} - {"universe"})
    assert sorted(clips) == [f"/meshcat/robot/visuals/{j}" for j in joints] and len(joints) == 6
    data = ur5.model.createData()
    for path, clip in clips.items():
        jid = ur5.model.getJointId(path.rsplit("/", 1)[1])
        tracks = {t["name"]: t for t in clip["tracks"]}
        assert sorted(tracks) == [".position", ".quaternion"]
        for name in tracks:
            keys = tracks[name]["keys"]
            assert len(keys) == len(qs)
            assert np.allclose([k["time"] for k in keys], 0.05 * np.arange(len(qs)))
        for k, q in enumerate(qs):
            pin.forwardKinematics(ur5.model, data, q)
            M = data.oMi[jid]
            assert np.allclose(tracks[".position"]["keys"][k]["value"], M.translation, atol=1e-12)
            x, y, z, w = tracks[".quaternion"]["keys"][k]["value"]
            assert np.allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), M.rotation, atol=1e-9)
    transforms = {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in by_type(commands, "set_transform")}
    assert np.allclose(transforms["/meshcat/targets/goal"], target.homogeneous)
    assert len(by_type(commands, "set_object")) == 7 + 4 + 1  # 7 meshes, triad (3 axes + origin), the ground grid


def test_mirrored_meshes_keep_their_scale_outside_the_animation(talos):
    """Talos has meshes with scale (1, -1, 1): animated nodes must stay rigid."""
    page = Viewer(talos).html(talos.home, dt=0.1)
    transforms = {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in by_type(commands_of(page), "set_transform")}
    mirrored = [g for g in talos.visual_model.geometryObjects if np.prod(g.meshScale) < 0]
    assert mirrored
    data = talos.model.createData()
    pin.forwardKinematics(talos.model, data, talos.home)
    for g in mirrored:
        joint = f"/meshcat/robot/visuals/{talos.model.names[g.parentJoint]}"
        T_joint, T_geom = transforms[joint], transforms[f"{joint}/{g.name}"]
        assert np.allclose(T_joint[:3, :3] @ T_joint[:3, :3].T, np.eye(3), atol=1e-12)  # rigid
        assert np.isclose(np.linalg.det(T_geom[:3, :3]), -1.0)  # the mirror is here
        expected = (data.oMi[g.parentJoint] * g.placement).homogeneous @ np.diag([*g.meshScale, 1])
        assert np.allclose(T_joint @ T_geom, expected, atol=1e-12)


def test_collisions_com_and_support_polygon():
    arm = ikt.Robot.from_dh([(1, 0, 0, 0), (1.5, 0, 0, 0), (0.5, 0, 0, 0)])
    support = np.array([[-0.3, -0.3, 0.0], [0.3, -0.3, 0.0], [0.0, 0.0, 0.0], [0.3, 0.3, 0.0], [-0.3, 0.3, 0.0]])
    qs = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.1], [0.6, -0.4, 0.2]])
    page = Viewer(arm, collisions=True, com=True, support=support).html(qs, dt=0.1)
    commands = commands_of(page)
    objects = {c["path"]: c["object"] for c in by_type(commands, "set_object")}
    assert any("/robot/collisions/" in p for p in objects)
    fill = objects["/meshcat/robot/support/fill"]["geometries"][0]["data"]["attributes"]["position"]["array"]
    hull = np.frombuffer(fill.data if hasattr(fill, "data") else fill, dtype=np.float32).reshape(-1, 3)
    # The inner point (0, 0) is not on the hull; the four corners are, 2 mm above the ground.
    corners = support[[0, 1, 3, 4], :2]
    assert len(hull) == 4 and all(np.abs(hull[:, :2] - c).sum(axis=1).min() < 1e-6 for c in corners)
    assert np.allclose(hull[:, 2], 0.002)
    # the same polygon given as an ik_toolkit.SupportPolygon (2-D vertices, at z = 0)
    other = commands_of(Viewer(arm, com=True, support=ikt.SupportPolygon(support[:, :2])).html(qs[0]))
    fill2 = {c["path"]: c["object"] for c in by_type(other, "set_object")}["/meshcat/robot/support/fill"]
    array = fill2["geometries"][0]["data"]["attributes"]["position"]["array"]
    assert np.array_equal(np.frombuffer(array.data if hasattr(array, "data") else array, dtype=np.float32).reshape(-1, 3), hull)
    (animation,) = by_type(commands, "set_animation")
    clips = {a["path"]: a["clip"] for a in animation["animations"]}
    com_track = {t["name"]: t for t in clips["/meshcat/robot/com"]["tracks"]}[".position"]["keys"]
    for k, q in enumerate(qs):
        arm.update(q)
        assert np.allclose(com_track[k]["value"], arm.com(), atol=1e-12)
    ground = {t["name"]: t for t in clips["/meshcat/robot/com_ground"]["tracks"]}[".position"]["keys"]
    assert np.allclose(ground[-1]["value"], [*arm.com()[:2], 0.0])


def test_trajectory_object_and_thinning(ur5):
    """A Trajectory gives its own times; frames closer than 1/max_fps are dropped."""
    from types import SimpleNamespace

    qs = motion(ur5, n=101)
    traj = SimpleNamespace(times=np.linspace(1.0, 2.0, 101), q=qs)  # duck-typed ik_toolkit.Trajectory
    q_out, t_out = as_frames(ur5, traj)
    assert np.allclose(t_out, np.linspace(0.0, 1.0, 101)) and np.array_equal(q_out, qs)
    page = Viewer(ur5).html(traj, max_fps=20)
    (animation,) = by_type(commands_of(page), "set_animation")
    keys = animation["animations"][0]["clip"]["tracks"][0]["keys"]
    times = np.array([k["time"] for k in keys])
    assert len(times) == 21 and np.allclose(times, np.linspace(0, 1, 21))


def test_obstacles_of_the_robot_are_drawn(ur5):
    if not hasattr(ur5, "add_obstacle"):
        pytest.fail("Robot.add_obstacle is missing (collision avoidance feature)")
    robot = ikt.load_robot("ur5")
    placement = pin.SE3(np.eye(3), np.array([0.4, 0.1, 0.3]))
    robot.add_obstacle("crate", coal.Box(0.2, 0.3, 0.4), placement)
    commands = commands_of(Viewer(robot).html(robot.home))
    objects = {c["path"]: c["object"] for c in by_type(commands, "set_object")}
    box = objects["/meshcat/obstacles/crate"]["geometries"][0]
    assert box["type"] == "BoxGeometry" and np.allclose([box["width"], box["height"], box["depth"]], [0.2, 0.3, 0.4])
    transforms = {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in by_type(commands, "set_transform")}
    assert np.allclose(transforms["/meshcat/obstacles/crate"], placement.homogeneous)


def test_bad_input_is_refused_with_a_message(ur5, tmp_path):
    viewer = Viewer(ur5)
    with pytest.raises(ikt.DimensionError, match=r"expected \(N, 6\)"):
        viewer.html(np.zeros((3, 5)))
    with pytest.raises(ikt.NonFiniteError, match="frame 1"):
        viewer.html(np.array([ur5.home, np.full(6, np.nan)]))
    with pytest.raises(ikt.InvalidSettingError, match="dt"):
        viewer.html(np.zeros((3, 6)), dt=-0.1)
    with pytest.raises(ikt.InvalidSettingError, match="SE3"):
        viewer.show_target("goal", np.eye(4))
    with pytest.raises(ikt.InvalidSettingError, match="Robot"):
        Viewer("ur5")
    with pytest.raises(ikt.DimensionError, match="support polygon"):
        Viewer(ur5, com=True, support=np.zeros((2, 3))).html(ur5.home)
    with pytest.raises(ikt.DimensionError, match="support polygon"):
        Viewer(ur5, com=True, support=np.zeros((4, 4))).html(ur5.home)
    assert not list(tmp_path.iterdir())


def test_live_viewer_follows_the_configuration():
    """A real meshcat server: display, follow and play place every moving joint where forward
    kinematics says; obstacles added or moved while live are drawn where they are."""
    import base64

    import umsgpack

    robot = ikt.load_robot("ur5")  # its own: obstacles are added below

    def server_transforms(viewer):
        scene = viewer.live.static_html()  # the server's copy of the scene
        blobs = re.findall(r"fetch\(\"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)\"\)", scene)
        commands = [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]
        return {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in commands if c["type"] == "set_transform"}

    def assert_shows(viewer, q):
        transforms = server_transforms(viewer)
        data = robot.model.createData()
        pin.forwardKinematics(robot.model, data, q)
        for j in range(1, robot.model.njoints):
            assert np.allclose(transforms[f"/meshcat/robot/visuals/{robot.model.names[j]}"], data.oMi[j].homogeneous)
        return transforms

    viewer = Viewer(robot)
    try:
        qs = motion(robot, n=8)
        viewer.display(qs[3])
        assert_shows(viewer, qs[3])
        assert viewer.follow(qs[5], fps=1e-3) is True  # first call draws
        assert viewer.follow(qs[6], fps=1e-3) is False  # the next one, within 1000 s, is skipped
        assert_shows(viewer, qs[5])
        viewer.show_target("goal", robot.frame_pose(qs[7], "tool0"))
        viewer.play(qs, dt=0.002)
        transforms = assert_shows(viewer, qs[-1])
        assert np.allclose(transforms["/meshcat/targets/goal"], robot.frame_pose(qs[7], "tool0").homogeneous)
        robot.add_obstacle("ball", coal.Sphere(0.1), pin.SE3(np.eye(3), np.array([0.5, 0.0, 0.2])))
        viewer.display(qs[0])
        robot.move_obstacle("ball", pin.SE3(np.eye(3), np.array([0.5, 0.3, 0.2])))
        viewer.display(qs[0])
        assert np.allclose(server_transforms(viewer)["/meshcat/obstacles/ball"][:3, 3], [0.5, 0.3, 0.2])
    finally:
        viewer.close()


def test_collada_split_keeps_every_triangle_and_material(ur5):
    def triangles_by_material(text):
        out = {}
        for material, count in re.findall(r'<triangles[^>]*material="([^"]+)"[^>]*count="(\d+)"', text):
            out[material] = out.get(material, 0) + int(count)
        return out

    split_any = False
    for g in ur5.visual_model.geometryObjects:
        with open(g.meshPath, encoding="utf-8") as f:
            text = f.read()
        out = collada.split_materials(text)
        if out is text:
            continue
        split_any = True
        assert max(collada.primitive_counts(text)) > 1 and collada.primitive_counts(out) == [1] * sum(collada.primitive_counts(text))
        assert triangles_by_material(out) == triangles_by_material(text)
        # every mesh part is instanced, with the material bindings of the original node
        assert len(re.findall(r"<instance_geometry", out)) == sum(collada.primitive_counts(text))
    assert split_any  # the UR5's meshes do need it


def test_trajectory_targets_become_a_moving_triad(ur5):
    """A tracked Trajectory carries the poses it was asked to reach: drawn as a triad on its path."""
    start = ur5.frame_pose(ur5.home, "tool0")
    times = np.linspace(0.0, 0.5, 26)
    poses = [pin.SE3(start.rotation, start.translation + [0.0, 0.2 * t, 0.0]) for t in times]
    traj = ikt.track(ur5, ur5.home, "tool0", ikt.PosePath(times, poses))
    commands = commands_of(Viewer(ur5).html(traj))
    objects = {c["path"]: c["object"] for c in by_type(commands, "set_object")}
    line = objects["/meshcat/targets/path"]["geometries"][0]["data"]["attributes"]["position"]["array"]
    drawn = np.frombuffer(line.data if hasattr(line, "data") else line, dtype=np.float32).reshape(-1, 3)
    assert np.allclose(drawn, [P.translation for P in poses], atol=1e-6)
    (animation,) = by_type(commands, "set_animation")
    clip = {a["path"]: a["clip"] for a in animation["animations"]}["/meshcat/targets/reference"]
    keys = {t["name"]: t["keys"] for t in clip["tracks"]}[".position"]
    assert np.allclose([k["time"] for k in keys], times) and np.allclose([k["value"] for k in keys], drawn, atol=1e-6)


def test_inline_output_embeds_the_recording(ur5):
    """For Jupyter without a server: an iframe whose srcdoc is the whole page."""
    import html

    out = Viewer(ur5).inline(height=300)
    assert out.data.startswith('<div style="height: 300px') and out.data.count("<iframe") == 1
    start = out.data.index('srcdoc="') + len('srcdoc="')
    page = html.unescape(out.data[start:out.data.index('"', start)])
    commands = commands_of(page)
    assert len(by_type(commands, "set_object")) == len(ur5.visual_model.geometryObjects) + 1  # and the ground grid
    assert not by_type(commands, "set_animation")  # one configuration: nothing to animate
