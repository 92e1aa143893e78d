"""Viewer: a robot, its targets, obstacles and centre of mass in meshcat, live or recorded.

The viewer keeps a description of the scene (robot, target triads, obstacles, CoM and
support polygon, which geometry is shown) and draws it on any meshcat node:

- live: ``display(q)``, ``follow(q)`` (rate-limited, call it every control step) and
  ``play(trajectory)`` drive a meshcat server started on first use (``url()``,
  ``open()``, ``jupyter_cell()`` to look at it);
- recorded: ``record(trajectory, "file.html")`` draws the same scene into a
  :class:`~ik_toolkit.viz.recording.RecordingWindow` plus a meshcat animation and writes
  one self-contained HTML file. No server, display or browser is involved.

Scene layout (meshcat paths under ``/meshcat``): ``robot/visuals/<joint>/<geometry>`` and
``robot/collisions/<joint>/<geometry>``, where only the ``<joint>`` nodes move (rigid
transforms, so they animate exactly); ``robot/com``, ``robot/com_ground``,
``robot/support``; ``targets/<name>``; ``obstacles/<name>``; ``ground/grid`` (meshcat's own 20 m grid is hidden);
``paths/<name>`` (polylines and segments: a planned path of a frame, a planner's tree, see ``show_plan``).
"""

from __future__ import annotations

import html
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import meshcat
import numpy as np
import pinocchio as pin
import meshcat.geometry as mg
from meshcat.animation import Animation, AnimationClip, AnimationTrack

from ..errors import (DimensionError, InvalidSettingError, NonFiniteError, as_array, as_vector, check_flag, check_int, check_name,
                      check_positive)
from ..files import as_path, write_bytes
from ..robot import Robot
from . import shapes
from .recording import RecordingWindow, render_html

COLLISION_COLOR = (1.0, 0.55, 0.1, 0.55)
OBSTACLE_COLOR = (0.85, 0.2, 0.2, 0.6)
COM_COLOR = 0xF5C400
SUPPORT_COLOR = 0x2E9E44
REFERENCE_COLOR = 0x7A3DB8
PLAN_COLOR = 0x1F6FD1
TREE_COLOR = 0x9AA7B8
DEFAULT_DT = 0.04  # s per frame when a plain array of configurations is given


def as_frames(robot: Robot, trajectory, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Configurations (N x nq) and times (N, s) from a trajectory.

    Accepts anything with ``times`` and ``q`` attributes (``ik_toolkit.Trajectory``), an
    array or list of configurations (spaced by `dt`, default 0.04 s), or one configuration.
    """
    if hasattr(trajectory, "times") and hasattr(trajectory, "q"):
        qs = as_array(trajectory.q, "trajectory q")
        times = as_array(trajectory.times, "trajectory times")
        if dt is not None:
            raise InvalidSettingError("dt is given by the trajectory's times; do not pass dt as well")
    else:
        qs = as_array(trajectory, "trajectory")
        if qs.ndim == 1:
            qs = qs[None, :]
        step = DEFAULT_DT if dt is None else check_positive(dt, "dt")
        times = step * np.arange(len(qs))
    if qs.ndim != 2 or qs.shape[1] != robot.nq or len(qs) == 0:
        raise DimensionError(f"trajectory has shape {qs.shape}, expected (N, {robot.nq}) configurations of robot '{robot.name}'")
    if times.shape != (len(qs),):
        raise DimensionError(f"trajectory has {len(qs)} configurations but {times.size} times")
    if not np.isfinite(times).all() or np.any(np.diff(times) <= 0):
        raise NonFiniteError("trajectory times must be finite and strictly increasing")
    return np.array([robot.check_q(q, f"trajectory frame {k}") for k, q in enumerate(qs)]), times - times[0]


class Viewer:
    """Show `robot` in meshcat.

    Args:
        robot: the Robot (its model is shared, its data is not touched).
        visuals: draw the visual meshes.
        collisions: draw the collision geometry (translucent orange).
        com: draw the centre of mass (yellow sphere and its ground projection).
        support: support polygon to draw at the ground: world points (k x 3, or k x 2 at
            z = 0, m), an object with such ``vertices``, or a callable ``q -> points``
            (e.g. :func:`ik_toolkit.demos.sole_corners`); their convex hull in x-y is drawn.
        zmq_url: connect to a running ``meshcat-server`` instead of starting one.
    """

    def __init__(self, robot: Robot, *, visuals: bool = True, collisions: bool = False, com: bool = False,
                 support: np.ndarray | Callable[[np.ndarray], np.ndarray] | None = None,
                 zmq_url: str | None = None) -> None:
        if not isinstance(robot, Robot):
            raise InvalidSettingError(f"Viewer needs an ik_toolkit Robot, got {type(robot).__name__}")
        for what, flag in (("visuals", visuals), ("collisions", collisions), ("com", com)):
            check_flag(flag, what)
        _check_support(support)
        self.robot = robot
        self._state = robot.copy()  # own Pinocchio data: displaying never disturbs a solver
        self._groups = {"visuals": visuals, "collisions": collisions}
        self._com = com
        self._support = support
        self._targets: dict[str, tuple[pin.SE3, float]] = {}
        self._paths: dict[str, tuple[np.ndarray, np.ndarray | None, int]] = {}  # name -> (points, ends, color)
        self._drawn_obstacles: tuple[str, ...] | None = None
        self._camera: tuple[np.ndarray, np.ndarray] | None = None
        self._zmq_url = zmq_url
        self._live: meshcat.Visualizer | None = None
        self._q = robot.home
        self._last_follow = -np.inf
        self._joints: list[int] | None = None
        self._sent: dict[str, np.ndarray] = {}  # live: node -> last transform sent

    # ------------------------------------------------------------------ live viewer
    @property
    def live(self) -> meshcat.Visualizer:
        """The live meshcat visualizer (a server is started, or connected to, on first use)."""
        if self._live is None:
            vis = meshcat.Visualizer(zmq_url=self._zmq_url)
            vis.delete()  # a reused server may hold an older scene
            self._sent.clear()
            self._draw_scene(vis, self._q[None, :], live=True)
            self._live = vis
            self._show(self._q)
        return self._live

    def url(self) -> str:
        """Address of the live viewer, to open in a browser."""
        return self.live.url()

    def open(self) -> "Viewer":
        """Open the live viewer in the default browser."""
        self.live.open()
        return self

    def jupyter_cell(self, height: int = 400):
        """The live viewer as a Jupyter cell output (make it the cell's last expression)."""
        return self.live.jupyter_cell(height=height)

    def inline(self, trajectory=None, height: int = 420, **options):
        """A recording (default: the current configuration) as a Jupyter cell output.

        Self-contained like :meth:`record` (no server; it survives in a saved notebook, at
        the size of a recording); `options` as for :meth:`html`.
        """
        from IPython.display import HTML

        check_int(height, "height (px)", minimum=1)
        page = self.html(self._q if trajectory is None else trajectory, **options)
        return HTML(f'<div style="height: {int(height)}px; width: 100%">'
                    f'<iframe srcdoc="{html.escape(page, quote=True)}" style="width: 100%; height: 100%; border: none">'
                    '</iframe></div>')

    def close(self) -> None:
        """Stop the meshcat server this viewer started (a later live call starts a new one)."""
        process = getattr(self._live.window, "server_proc", None) if self._live is not None else None
        if process is not None:
            process.kill()
            process.wait()
        self._live = None

    def display(self, q) -> None:
        """Show configuration `q` in the live viewer."""
        self._q = self.robot.check_q(q)
        if self._live is None:
            self.live  # starts the viewer, drawn at self._q
        self._show(self._q)

    def follow(self, q, fps: float = 30.0) -> bool:
        """``display(q)`` at most `fps` times per second; call it every control step.

        Returns True when the frame was drawn.
        """
        now = time.perf_counter()
        if now - self._last_follow < 1.0 / check_positive(fps, "fps"):
            return False
        self._last_follow = now
        self.display(q)
        return True

    def play(self, trajectory, dt: float | None = None, speed: float = 1.0) -> None:
        """Play a trajectory in the live viewer in real time (scaled by `speed`)."""
        qs, times = as_frames(self.robot, trajectory, dt)
        check_positive(speed, "speed")
        if self._live is None:
            self.live  # start the server before the clock
        start = time.perf_counter()
        for q, t in zip(qs, times):
            wait = start + t / speed - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            self._q = q
            self._show(q)

    # ------------------------------------------------------------------ scene content
    def show_collisions(self, on: bool = True) -> None:
        """Show or hide the collision geometry."""
        self._set_group("collisions", on)

    def show_visuals(self, on: bool = True) -> None:
        """Show or hide the visual meshes."""
        self._set_group("visuals", on)

    def show_com(self, on: bool = True, support=None) -> None:
        """Show or hide the centre of mass; optionally set the support polygon (see class doc)."""
        check_flag(on, "on")
        _check_support(support)
        self._com = on
        if support is not None:
            self._support = support
        if self._live is not None:
            self._draw_com(self._live, self._q)
            self._sent.clear()
            self._show(self._q)

    def show_target(self, name: str, pose: pin.SE3, scale: float = 0.1) -> None:
        """Draw (or move) a target frame as a triad of axes `scale` m long."""
        self.show_targets({name: pose}, scale)

    def show_targets(self, poses: Mapping[str, pin.SE3] | Sequence[pin.SE3], scale: float = 0.1) -> None:
        """Draw several targets; a sequence is named ``target_0``, ``target_1``, ..."""
        if poses is None or not isinstance(poses, (Mapping, Sequence)):
            raise InvalidSettingError(f"targets must be a sequence of SE3 or a dict name -> SE3, got {type(poses).__name__}")
        targets = _named_targets(poses, scale)
        before = dict(self._targets)
        self._targets.update(targets)
        if self._live is not None:
            for name, (pose, size) in targets.items():
                if name in before and before[name][1] == size:  # a moving target: only its pose is sent
                    self._live[f"targets/{name}"].set_transform(pose.homogeneous)
                else:
                    _draw_target(self._live, name, pose, size)

    def clear_targets(self) -> None:
        self._targets.clear()
        if self._live is not None:
            self._live["targets"].delete()

    def show_path(self, name: str, points, color: int = PLAN_COLOR, ends=None) -> None:
        """Draw a polyline through `points` (k x 3, world m), or segments points[i] → ends[i]."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        ends = None if ends is None else np.asarray(ends, dtype=float).reshape(-1, 3)
        if not np.all(np.isfinite(points)) or (ends is not None and (ends.shape != points.shape or not np.all(np.isfinite(ends)))):
            raise NonFiniteError(f"path '{name}' needs finite (k x 3) points (and as many ends)")
        self._paths[str(name)] = (points, ends, int(color))
        if self._live is not None:
            _draw_path(self._live, str(name), *self._paths[str(name)])

    def show_plan(self, plan, frame: str, tree: bool = False, step: float = 0.02) -> None:
        """Draw a planned motion: the path `frame` follows, its goal frames and, optionally, the tree.

        Args:
            plan: an ``ik_toolkit.planning.PlanResult`` (its ``path``, ``goals`` and ``tree``).
            frame: the frame whose path is drawn (the tool).
            tree: also draw the planner's graph (``plan(..., tree=True)``), as the straight
                segments between the frame's positions at its nodes.
            step: the joint path is sampled every `step` rad to draw the frame's (curved) path.
        """
        fid = self._state.frame_id(frame)
        position = lambda q: self._state.frame_pose(q, fid).translation
        points = []
        for k, q in enumerate(plan.path):
            if k:
                previous = plan.path[k - 1]
                n = max(1, int(np.ceil(np.max(np.abs(self._state.difference(previous, q))) / step)))
                points += [position(pin.interpolate(self.robot.model, previous, q, i / n)) for i in range(1, n + 1)]
            else:
                points.append(position(q))
        if points:
            self.show_path("plan", points, PLAN_COLOR)
        self.show_targets({f"goal_{k}": self._state.frame_pose(q, fid) for k, q in enumerate(plan.goals)}, 0.08)
        if tree and plan.tree is not None and len(plan.tree[1]):
            nodes = np.array([position(q) for q in plan.tree[0]])
            edges = plan.tree[1]
            self.show_path("tree", nodes[edges[:, 0]], TREE_COLOR, ends=nodes[edges[:, 1]])

    def clear_paths(self) -> None:
        self._paths.clear()
        if self._live is not None:
            self._live["paths"].delete()

    def set_camera(self, target, position) -> None:
        """Look at `target` from `position` (world, m); the user can still orbit around target."""
        target, position = as_vector(target, 3, "camera target"), as_vector(position, 3, "camera position")
        self._camera = (target, position)
        if self._live is not None:
            _place_camera(self._live, target, position)

    # ------------------------------------------------------------------ recording
    def html(self, trajectory, dt: float | None = None, targets=None, title: str | None = None,
             autoplay: bool = True, max_fps: float = 60.0) -> str:
        """The self-contained HTML page of a recording (see :meth:`record`)."""
        if title is not None and not isinstance(title, str):
            raise InvalidSettingError(f"title must be a string, got {type(title).__name__}")
        check_flag(autoplay, "autoplay")
        qs, times = as_frames(self.robot, trajectory, dt)
        reference = _reference_poses(trajectory, len(qs))
        keep = _thin(times, 1.0 / check_positive(max_fps, "max_fps"))
        qs, times = qs[keep], times[keep]
        extra = _named_targets(targets, 0.1) if targets is not None else {}
        window = RecordingWindow()
        vis = meshcat.Visualizer(window=window)
        framed = list(extra.values())
        if reference is not None:  # the path of the moving reference triad (at most 40 of its poses)
            framed += [(pin.SE3(M), 0.08) for M in reference[keep][:: max(1, len(keep) // 40)]]
        look_at = self._draw_scene(vis, qs, live=False, extra_targets=framed)
        for name, (pose, size) in extra.items():
            _draw_target(vis, name, pose, size)
        frames = [self._poses(q) for q in qs]
        if reference is not None:  # the poses a tracked task was asked to reach: a moving triad on its path
            shapes.triad(vis["targets/reference"], 0.08)
            shapes.path(vis["targets/path"], reference[:, :3, 3], REFERENCE_COLOR)
            for frame, M in zip(frames, reference[keep]):
                frame["targets/reference"] = M
        for node, M in frames[0].items():
            vis[node].set_transform(M)
        if len(qs) > 1:
            vis.set_animation(_animation(vis, frames, times), play=autoplay)
        return render_html(window, title or f"ik_toolkit: {self.robot.name}", autoplay=autoplay, look_at=look_at)

    def record(self, trajectory, path: str | Path, dt: float | None = None, targets=None,
               title: str | None = None, autoplay: bool = True, max_fps: float = 60.0) -> Path:
        """Write a trajectory as one self-contained HTML file (play button, time slider).

        Args:
            trajectory: see :func:`as_frames` (a Trajectory, configurations, or one q).
            path: the .html file to write.
            dt: time between configurations when `trajectory` is an array (s).
            targets: target poses to draw in this recording, besides those of show_target
                (sequence or name -> SE3).
            max_fps: frames closer together than 1/max_fps s are dropped (the last is kept).

        The file holds meshcat's viewer code, every mesh and the animation: it opens offline
        and makes no network request. Size (measured): the scene alone is 4.0 MB for the UR5,
        6.3 MB for the Panda, 5.4 MB for Talos (0.85 MB of viewer code, the rest the meshes,
        gzip-compressed and base64-encoded); each frame adds ~75 bytes per moving joint
        (compressed), e.g. 0.7 kB per Panda frame, 2.8 kB per Talos frame.
        """
        path = as_path(path)
        page = self.html(trajectory, dt=dt, targets=targets, title=title, autoplay=autoplay, max_fps=max_fps)
        return write_bytes(path, page.encode("utf-8"))  # a temporary file renamed: an interrupted write keeps the old file

    # ------------------------------------------------------------------ drawing
    def _moving_joints(self) -> list[int]:
        """Joints that carry geometry (their nodes are the only robot nodes that move)."""
        if self._joints is None:
            used = {g.parentJoint for gm in self._group_models().values() for g in gm.geometryObjects}
            self._joints = sorted(j for j in used if j > 0)
        return self._joints

    def _group_models(self) -> dict[str, pin.GeometryModel]:
        return {"visuals": self.robot.visual_model, "collisions": self.robot.collision_model}

    def _draw_scene(self, vis: meshcat.Visualizer, frames: np.ndarray, live: bool, extra_targets=()) -> np.ndarray:
        """Everything static, for the motion `frames` (the first one places the support polygon);
        `extra_targets`: (pose, scale) of targets drawn besides the viewer's, framed too.

        Returns the point the camera looks at.
        """
        vis["/Background"].set_property("top_color", [0.98, 0.98, 0.98])
        vis["/Background"].set_property("bottom_color", [0.78, 0.80, 0.84])
        names = self.robot.model.names
        for group, model in self._group_models().items():
            if not (live or self._groups[group]):
                continue  # recordings hold only what is shown
            color = COLLISION_COLOR if group == "collisions" else None
            for g in model.geometryObjects:
                node = f"robot/{group}/{names[g.parentJoint]}/{g.name}"
                shapes.load_geometry(vis, node, g, color)
                vis[node].set_transform(shapes.static_transform(g))
            vis[f"robot/{group}"].set_property("visible", self._groups[group])
        drawn = self._draw_obstacles(vis)
        if live:
            self._drawn_obstacles = drawn
        for name, (pose, scale) in self._targets.items():
            _draw_target(vis, name, pose, scale)
        for name, path in self._paths.items():
            _draw_path(vis, name, *path)
        self._draw_com(vis, frames[0])
        points = [pose.translation + scale * d for pose, scale in list(self._targets.values()) + list(extra_targets)
                  for d in (np.zeros(3), *np.eye(3))]  # the target triads: origin and axis tips
        points += [ob.placement.translation for ob in (getattr(self.robot, "obstacles", None) or ())]
        center, radius = _scene_sphere(self._state, self._framing_model(), frames, np.array(points).reshape(-1, 3))
        _draw_grid(vis, center, radius)
        camera = self._camera or _auto_camera(center, radius)
        _place_camera(vis, *camera)
        return camera[0]

    def _framing_model(self) -> pin.GeometryModel:
        """The geometry shown (visuals unless only the collision geometry is), whose extent the camera frames."""
        return self.robot.collision_model if self._groups["collisions"] and not self._groups["visuals"] else self.robot.visual_model

    def _draw_obstacles(self, vis: meshcat.Visualizer) -> tuple[str, ...]:
        """The robot's obstacles (``robot.obstacles``), red and translucent; returns their names."""
        vis["obstacles"].delete()
        obstacles = list(getattr(self.robot, "obstacles", None) or ())
        for ob in obstacles:
            node = f"obstacles/{ob.name}"
            shapes.load_geometry(vis, node, pin.GeometryObject(ob.name, 0, pin.SE3.Identity(), ob.geometry), OBSTACLE_COLOR)
            vis[node].set_transform(ob.placement.homogeneous)
        return tuple(ob.name for ob in obstacles)

    def _draw_com(self, vis: meshcat.Visualizer, q: np.ndarray) -> None:
        for node in ("com", "com_ground", "support"):
            vis[f"robot/{node}"].delete()
        if not self._com:
            return
        shapes.marker(vis["robot/com"], 0.035, COM_COLOR)
        shapes.disc(vis["robot/com_ground"], 0.03, COM_COLOR)
        if self._support is not None:
            shapes.support_polygon(vis["robot/support"], self._support_points(q), SUPPORT_COLOR)

    def _support_points(self, q: np.ndarray) -> np.ndarray:
        """The support polygon's points at q, (k, 3) world m; 2-D points lie at z = 0."""
        return _support_array(self._support(q) if callable(self._support) else self._support)

    def _set_group(self, group: str, on: bool) -> None:
        self._groups[group] = check_flag(on, f"show_{group}(on)")
        if self._live is not None:
            self._live[f"robot/{group}"].set_property("visible", bool(on))
            self._sent.clear()
            self._show(self._q)

    def _poses(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Node path -> 4x4 world transform of everything that moves with q."""
        self._state.update(q)
        names = self.robot.model.names
        out = {}
        for j in self._moving_joints():
            M = self._state.data.oMi[j].homogeneous
            for group, shown in self._groups.items():
                if shown:
                    out[f"robot/{group}/{names[j]}"] = M
        if self._com:
            com = self._state.com()
            out["robot/com"] = _translation(com)
            out["robot/com_ground"] = _translation([com[0], com[1], _ground(self._support_points(q)) if self._support is not None else 0.0])
        return out

    def _show(self, q: np.ndarray) -> None:
        """Move the live scene to q (the live viewer must exist)."""
        vis = self._live
        # Each transform is a round trip to the server, so unchanged ones are not re-sent.
        for node, M in self._poses(q).items():
            if not np.array_equal(self._sent.get(node), M):
                vis[node].set_transform(M)
                self._sent[node] = M
        # Obstacles may have been added, removed or moved since the last frame.
        obstacles = list(getattr(self.robot, "obstacles", None) or ())
        if tuple(ob.name for ob in obstacles) != self._drawn_obstacles:
            self._drawn_obstacles = self._draw_obstacles(vis)
        for ob in obstacles:
            vis[f"obstacles/{ob.name}"].set_transform(ob.placement.homogeneous)
        if self._com and callable(self._support):
            shapes.support_polygon(vis["robot/support"], self._support_points(q), SUPPORT_COLOR)


def _support_array(points) -> np.ndarray:
    """Support polygon points (k, 3) world m from (k, 2) (at z = 0), (k, 3) or a SupportPolygon."""
    pts = as_array(getattr(points, "vertices", points), "support polygon")  # also a SupportPolygon
    if pts.ndim == 2 and pts.shape[1] == 2:
        pts = np.column_stack([pts, np.zeros(len(pts))])
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 3 or not np.isfinite(pts).all():
        raise DimensionError(f"support polygon needs k >= 3 finite points of shape (k, 2) or (k, 3), got {pts.shape}")
    return pts


def _check_support(support) -> None:
    """A support polygon setting: None, a callable (checked when drawn) or points, checked now."""
    if support is not None and not callable(support):
        _support_array(support)


def _named_targets(poses, scale: float) -> dict[str, tuple[pin.SE3, float]]:
    """name -> (pose, scale), validated; a sequence is named target_0, target_1, ..."""
    items = poses.items() if isinstance(poses, Mapping) else ((f"target_{k}", p) for k, p in enumerate(poses))
    out = {}
    for name, pose in items:
        if not isinstance(pose, pin.SE3):
            raise InvalidSettingError(f"target '{name}' must be a pinocchio.SE3, got {type(pose).__name__}")
        out[check_name(name, "target name")] = (pin.SE3(pose), check_positive(scale, "target scale"))
    return out


def _draw_path(vis: meshcat.Visualizer, name: str, points: np.ndarray, ends: np.ndarray | None, color: int) -> None:
    if ends is None:
        shapes.path(vis[f"paths/{name}"], points, color)
    else:
        shapes.segments(vis[f"paths/{name}"], points, ends, color)


def _draw_target(vis: meshcat.Visualizer, name: str, pose: pin.SE3, scale: float) -> None:
    shapes.triad(vis[f"targets/{name}"], scale)
    vis[f"targets/{name}"].set_transform(pose.homogeneous)


def _translation(p) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _ground(points: np.ndarray) -> float:
    return float(np.min(points[:, 2]))


def _thin(times: np.ndarray, min_gap: float) -> np.ndarray:
    """Indices of frames at least `min_gap` apart, always keeping the first and the last."""
    keep, last = [0], times[0]
    for k in range(1, len(times)):
        if times[k] - last >= min_gap - 1e-12:
            keep.append(k)
            last = times[k]
    if keep[-1] != len(times) - 1:
        keep.append(len(times) - 1)
    return np.array(keep)


def _scene_sphere(state: Robot, geometry: pin.GeometryModel, frames: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and radius (m) of a sphere holding the shown geometry over the motion and `points` (k, 3).

    Each geometry's box (its local AABB, placed at up to 20 frames of the motion) counts with its
    8 corners; geometry without a box (none loaded) counts with the joint origins.
    """
    picks = frames[np.linspace(0, len(frames) - 1, min(len(frames), 20)).astype(int)]
    boxes = []
    for g in geometry.geometryObjects:
        shape = g.geometry
        try:  # (computeLocalAABB fills coal's cached box of the shape; the geometry itself is unchanged)
            shape.computeLocalAABB()
            lo, hi = shape.aabb_local.min_, shape.aabb_local.max_
        except (AttributeError, RuntimeError):
            continue
        if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi >= lo) and np.max(hi - lo) < 1e3:
            corners = np.array([[(lo, hi)[(k >> a) & 1][a] for a in range(3)] for k in range(8)])
            boxes.append((g, corners))
    data = geometry.createData()
    pts = [points]
    for q in picks:
        state.update(q)
        if boxes:
            pin.updateGeometryPlacements(state.model, state.data, geometry, data)
            for g, corners in boxes:
                M = data.oMg[geometry.getGeometryId(g.name)]
                pts.append(corners @ M.rotation.T + M.translation)
        else:
            pts.append(np.array([state.data.oMi[j].translation for j in range(1, state.model.njoints)]).reshape(-1, 3))
    pts = np.vstack(pts)
    if not len(pts):
        return np.zeros(3), 0.5
    center = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    return center, max(float(np.sqrt(np.max(np.sum((pts - center) ** 2, axis=1)))), 0.05)


def _auto_camera(center: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Look at the sphere (centre, radius in m) from the front-right, ~30 degrees above."""
    direction = np.array([1.0, 0.6, 0.65])
    # meshcat's camera has a 75 degree vertical field of view: at r / sin(37.5°) = 1.64 r the sphere fits.
    return center, center + 1.7 * radius * direction / np.linalg.norm(direction)


def _draw_grid(vis: meshcat.Visualizer, center: np.ndarray, radius: float) -> None:
    """A ground grid (z = 0) under the scene, about twice its size, instead of meshcat's 20 m one
    (whose far lines fan out across headless renders)."""
    vis["/Grid"].set_property("visible", False)
    cell = 0.1 if radius < 1.0 else 0.25
    n = int(np.ceil(1.2 * radius / cell))
    cx, cy = (np.round(center[:2] / cell) * cell).tolist()
    ticks = np.arange(-n, n + 1) * cell
    half = n * cell
    segments = []
    for t in ticks:
        segments += [[cx + t, cy - half, 0.0], [cx + t, cy + half, 0.0], [cx - half, cy + t, 0.0], [cx + half, cy + t, 0.0]]
    vis["ground/grid"].set_object(mg.LineSegments(mg.PointsGeometry(np.array(segments, dtype=np.float32).T),
                                                  mg.LineBasicMaterial(color=0xB4B8C0)))


def _place_camera(vis: meshcat.Visualizer, target: np.ndarray, position: np.ndarray) -> None:
    """Put the camera at `position` (world, m).

    meshcat 0.3's orbit controls always look at the world origin (meshcat-python issue
    #133), so the camera rig stays at the origin and the camera is placed in y-up
    coordinates; recordings then aim the controls at `target` (see player.html).
    """
    vis["/Cameras/default"].set_transform(np.eye(4))
    x, y, z = (float(c) for c in position)
    vis["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])


def _reference_poses(trajectory, n: int) -> np.ndarray | None:
    """The (n, 4, 4) target poses a Trajectory carries (``trajectory.targets``), if any."""
    poses = getattr(trajectory, "targets", None)
    if poses is None:
        return None
    poses = np.asarray(poses, dtype=float)
    if poses.shape != (n, 4, 4):
        raise DimensionError(f"trajectory targets have shape {poses.shape}, expected ({n}, 4, 4)")
    return poses


def _animation(vis: meshcat.Visualizer, frames: list[dict[str, np.ndarray]], times: np.ndarray) -> Animation:
    """A meshcat animation: one key per frame (times in s) on every node of the frames' rigid transforms."""
    t = [float(x) for x in times]
    clips = {}
    for node in frames[0]:
        position = [list(map(float, f[node][:3, 3])) for f in frames]
        quaternion = [list(map(float, pin.Quaternion(f[node][:3, :3]).coeffs())) for f in frames]  # x y z w, as three.js
        clips[vis[node].path] = AnimationClip(tracks={
            "position": AnimationTrack("position", "vector3", list(t), position),
            "quaternion": AnimationTrack("quaternion", "quaternion", list(t), quaternion),
        }, fps=1)  # key times are in seconds
    return Animation(clips=clips)
