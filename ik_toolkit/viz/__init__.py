"""meshcat viewer: live display, targets, obstacles, CoM, and self-contained HTML recordings."""

from .recording import RecordingWindow, render_html
from .viewer import Viewer, as_frames

__all__ = ["Viewer", "RecordingWindow", "render_html", "as_frames"]
