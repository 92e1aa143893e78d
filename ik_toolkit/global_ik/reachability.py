"""Reachability maps: which fraction of sampled orientations a frame reaches at each position.

For every position p of a grid and every orientation R_j of a sample, the pose (R_j, p)
is solved with :func:`solve_many` (position only when no orientation is given); the map
stores the success matrix and its per-position mean. Saved as ``.npz``, plotted with
matplotlib (extra ``plot``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import DimensionError, InvalidSettingError, as_array, as_vector, check_int, check_positive, check_rng
from ..files import as_path, reading_npz, replacing
from . import analytic
from .parallel import solve_many


#: the most positions grid() makes (each one is at least one IK solve)
MAX_GRID_POINTS = 10_000_000


def grid(lower, upper, resolution: float) -> np.ndarray:
    """Positions (P, 3) of a regular grid over the box [lower, upper] (m), spacing `resolution` (m)."""
    lower, upper = as_vector(lower, 3, "grid lower"), as_vector(upper, 3, "grid upper")
    if np.any(upper < lower):
        raise InvalidSettingError(f"grid upper {upper} must be >= lower {lower}")
    resolution = check_positive(resolution, "grid resolution (m)")
    count = np.prod(np.floor((upper - lower) / resolution + 1e-9) + 1)
    if count > MAX_GRID_POINTS:
        raise InvalidSettingError(f"a grid of {count:.3g} points (resolution {resolution:g} m over {upper - lower} m) is more "
                                  f"than {MAX_GRID_POINTS:.0e}: use a coarser resolution")
    axes = [np.arange(lo, hi + 1e-9, resolution) for lo, hi in zip(lower, upper)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def random_rotations(count: int, rng=0) -> np.ndarray:
    """`count` rotations (count, 3, 3) uniform on SO(3) (normalised Gaussian quaternions)."""
    count = check_int(count, "count", minimum=1)
    quats = np.random.default_rng(check_rng(rng)).normal(size=(count, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    return np.array([pin.Quaternion(*q).matrix() for q in quats])  # Quaternion(w, x, y, z)


@dataclass
class ReachabilityMap:
    """Success of IK over positions × orientations.

    Attributes:
        frame: the frame that was placed.
        positions: (P, 3) positions in the world (m).
        orientations: (O, 3, 3) target rotations; O = 0 for a position-only map.
        reachable: (P, max(O, 1)) bool, solve success of each pose.
        robot: robot name.
    """

    frame: str
    positions: np.ndarray
    orientations: np.ndarray
    reachable: np.ndarray
    robot: str = ""

    @property
    def fraction(self) -> np.ndarray:
        """(P,) fraction of the orientations reached at each position."""
        return self.reachable.mean(axis=1)

    def save(self, path: str | Path) -> Path:
        """Write a compressed ``.npz`` (suffix added if missing), atomically (see ik_toolkit.files)."""
        path = as_path(path).with_suffix(".npz")
        with replacing(path) as f:
            np.savez_compressed(f, frame=self.frame, positions=self.positions, orientations=self.orientations,
                                reachable=self.reachable, robot=self.robot)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "ReachabilityMap":
        """Read a file written by :meth:`save` (never unpickles; FileFormatError names a bad file)."""
        with reading_npz(path, "a ReachabilityMap written by ReachabilityMap.save") as data:
            return cls(str(data["frame"]), data["positions"], data["orientations"], data["reachable"], str(data["robot"]))

    def plot(self, path: str | Path | None = None, ax=None):
        """3-D scatter of the positions coloured by reachable fraction; saved to `path` if given.

        Returns the matplotlib Figure.
        """
        import matplotlib

        if path is not None and ax is None:
            matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        if ax is None:
            fig = plt.figure(figsize=(6, 5))
            ax = fig.add_subplot(projection="3d")
        fig = ax.figure
        frac = self.fraction
        shown = frac > 0
        points = ax.scatter(*self.positions[shown].T, c=frac[shown], cmap="viridis", vmin=0.0, vmax=1.0, s=12)
        ax.scatter(*self.positions[~shown].T, c="lightgrey", s=2, alpha=0.3)
        fig.colorbar(points, ax=ax, shrink=0.7, pad=0.12, label="reachable fraction of orientations" if len(self.orientations) else "reachable")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title(f"{self.robot} {self.frame}: {frac.mean():.0%} of {self.reachable.size} poses reachable")
        if path is not None:
            path = as_path(path)
            with replacing(path) as f:
                fig.savefig(f, format=path.suffix.lstrip(".") or "png", dpi=120, bbox_inches="tight")
        return fig


def reachability_map(robot, frame: str, positions, orientations=None, **solve_options) -> ReachabilityMap:
    """IK success of `frame` at `positions` (P, 3) for each of `orientations`.

    Args:
        robot: the Robot.
        frame: frame name.
        positions: (P, 3) world positions (m), e.g. from :func:`grid`.
        orientations: None (position-only targets), an int (that many uniform random
            rotations, seeded by ``rng``), or an (O, 3, 3) array of rotations.
        **solve_options: passed to :func:`solve_many` (workers, client, seed, rng,
            max_iterations, tol, progress, method ...). Poses of a frame with a complete
            closed form (``AnalyticIK.complete``: 6 joints) default to ``method="analytic"``.
    """
    robot.frame_id(frame)
    positions = as_array(positions, "positions")
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise DimensionError(f"positions has shape {positions.shape}, expected (P, 3)")
    if not np.all(np.isfinite(positions)):
        raise InvalidSettingError("positions contain NaN or inf")
    if orientations is None:
        rotations = np.zeros((0, 3, 3))
        targets = [{frame: p} for p in positions]
    else:
        if isinstance(orientations, (int, np.integer)):
            check_int(orientations, "orientations", minimum=1)
            rotations = random_rotations(int(orientations), solve_options.get("rng", 0))
        else:
            rotations = as_array(orientations, "orientations")
            if rotations.ndim != 3 or rotations.shape[1:] != (3, 3):
                raise DimensionError(f"orientations has shape {rotations.shape}, expected (O, 3, 3)")
        targets = [{frame: pin.SE3(R, p)} for p in positions for R in rotations]
        solver = analytic.find(robot, frame)
        if not isinstance(solver, str) and solver.complete:
            # The closed form alone: a map has many poses just out of reach, which the descent
            # would be handed as near misses (analytic.NEAR_MISS) and spend its budget on.
            solve_options.setdefault("method", "analytic")
    results = solve_many(robot, targets, **solve_options)
    reachable = np.array([r.success for r in results], dtype=bool).reshape(len(positions), max(len(rotations), 1))
    return ReachabilityMap(frame, positions, rotations, reachable, robot.name)
