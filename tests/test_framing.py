"""Recordings frame the robot's visual geometry and the targets, over a grid sized to the scene."""

import numpy as np
import pinocchio as pin

from ik_toolkit.viz import Viewer
from ik_toolkit.viz.recording import decode_scene, scene_payload
from ik_toolkit.viz.viewer import _auto_camera, _scene_sphere

HALF_FOV = np.radians(37.5)  # meshcat's camera: 75 degrees vertically (wider horizontally)


def mesh_points(robot, q):
    """Every vertex of every visual mesh at q, in the world (an independent account of the geometry)."""
    model = robot.visual_model
    data = model.createData()
    robot.update(q)
    pin.updateGeometryPlacements(robot.model, robot.data, model, data)
    out = []
    for k, g in enumerate(model.geometryObjects):
        shape = g.geometry
        if hasattr(shape, "num_vertices") and shape.num_vertices:
            V = np.array([shape.vertex(i) for i in range(0, shape.num_vertices, 7)])
            M = data.oMg[k]
            out.append(V @ M.rotation.T + M.translation)
    return np.vstack(out)


def in_view(camera, points) -> np.ndarray:
    look, eye = camera
    axis = (look - eye) / np.linalg.norm(look - eye)
    rays = points - eye
    return np.arccos(np.clip(rays @ axis / np.linalg.norm(rays, axis=1), -1, 1)) < HALF_FOV


def test_the_camera_sees_every_mesh_and_target(talos, ur5):
    # Talos with raised arms (the dual-arm recording cropped its head) and a target far out in front
    q = talos.configuration({"arm_left_2_joint": 1.2, "arm_right_2_joint": -1.2, "arm_left_1_joint": -0.6})
    target = pin.SE3(np.eye(3), np.array([1.2, -0.6, 1.4]))
    viewer = Viewer(talos)
    points = np.array([target.translation])
    center, radius = _scene_sphere(viewer._state, talos.visual_model, q[None, :], points)
    camera = _auto_camera(center, radius)
    assert in_view(camera, mesh_points(talos, q)).all()
    assert in_view(camera, points).all()
    # and it is not framed from far away: the scene fills the view (radius within 1.3x the meshes' own)
    meshes = mesh_points(talos, q)
    assert radius <= 1.3 * 0.5 * np.linalg.norm(np.ptp(np.vstack((meshes, points)), axis=0))
    frames = np.array([ur5.home, ur5.configuration({"shoulder_lift_joint": -0.3, "elbow_joint": 0.2})])
    center, radius = _scene_sphere(Viewer(ur5)._state, ur5.visual_model, frames, np.zeros((0, 3)))
    camera = _auto_camera(center, radius)
    for q in frames:
        assert in_view(camera, mesh_points(ur5, q)).all()


def test_the_grid_is_sized_to_the_scene(ur5):
    page = Viewer(ur5).html(np.array([ur5.home, ur5.home]), dt=0.1)
    commands = decode_scene(scene_payload(page))
    hidden = [c for c in commands if c["type"] == "set_property" and c["path"].endswith("/Grid") and c["property"] == "visible"]
    assert hidden and hidden[-1]["value"] is False  # meshcat's 20 m grid is off
    (grid,) = [c for c in commands if c["type"] == "set_object" and c["path"].endswith("ground/grid")]
    geometry = grid["object"]["geometries"][0]["data"]["attributes"]["position"]
    xyz = np.frombuffer(geometry["array"].data, dtype=np.float32).reshape(-1, 3)
    meshes = mesh_points(ur5, ur5.home)
    span = np.ptp(meshes, axis=0).max()
    assert np.all(xyz[:, 2] == 0.0)
    assert np.ptp(xyz[:, 0]) <= 3 * span and np.ptp(xyz[:, 1]) <= 3 * span  # ~2x the robot, not 20 m
    assert xyz[:, 0].min() < meshes[:, 0].min() and xyz[:, 0].max() > meshes[:, 0].max()  # under all of it
