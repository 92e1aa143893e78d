"""Headless meshcat: a window that records commands, and self-contained HTML from them.

``meshcat.Visualizer(window=RecordingWindow())`` accepts every command a live viewer
accepts but needs no server, display or browser: it keeps the scene the way the meshcat
server does (latest object, properties and transform per path, plus the animation) and
``write_html`` packs it, together with meshcat's own ``main.min.js``, into one HTML file
that opens offline. The scene is stored gzip-compressed and base64-encoded inside the
page and replayed in order through ``viewer.handle_command_bytearray``.
"""

from __future__ import annotations

import base64
import gzip
import html
import json
import re
import struct
from importlib import resources
from pathlib import Path

import meshcat
import umsgpack
from meshcat.servers.tree import SceneTree, find_node, walk


def _split(path: str) -> list[str]:
    return [p for p in path.split("/") if p]


class RecordingWindow:
    """A meshcat window without a server: it stores the scene the commands build."""

    web_url = None

    def __init__(self) -> None:
        self.tree = SceneTree()
        self.count = 0  # commands received

    def send(self, command) -> None:
        data = command.lower()
        packed = umsgpack.packb(data)
        path = _split(data.get("path", ""))
        kind = data["type"]
        self.count += 1
        # Same bookkeeping as meshcat.servers.zmqserver.ZMQWebSocketBridge.handle_zmq.
        if kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = SceneTree()
            return
        node = find_node(self.tree, path)
        if kind == "set_object":
            node.object, node.properties = packed, []
        elif kind == "set_transform":
            node.transform = packed
        elif kind == "set_property":
            node.properties.append(packed)
        elif kind == "set_animation":
            node.animation = packed
        else:
            raise ValueError(f"a recording cannot hold meshcat command '{kind}'")

    def commands(self) -> list[bytes]:
        """The msgpack commands that rebuild the scene, parents before children."""
        out = []
        for node in walk(self.tree):
            if node.object is not None:
                out.append(node.object)
            out.extend(node.properties)
            if node.transform is not None:
                out.append(node.transform)
        # Animations last: they bind to objects that must exist by then.
        out.extend(node.animation for node in walk(self.tree) if node.animation is not None)
        return out

    def close(self) -> None:
        pass


def meshcat_js() -> str:
    """meshcat's browser bundle (three.js, loaders, msgpack), as shipped in the pip package."""
    return (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text(encoding="utf-8")


def encode_scene(commands: list[bytes]) -> str:
    """Length-prefixed (uint32 little endian) msgpack commands, gzip-compressed, base64."""
    stream = b"".join(struct.pack("<I", len(c)) + c for c in commands)
    return base64.b64encode(gzip.compress(stream, compresslevel=6, mtime=0)).decode("ascii")


def decode_scene(payload: str) -> list[dict]:
    """Inverse of encode_scene, unpacked to dicts (for tests and inspection)."""
    stream = gzip.decompress(base64.b64decode(payload))
    out, offset = [], 0
    while offset < len(stream):
        (size,) = struct.unpack_from("<I", stream, offset)
        out.append(umsgpack.unpackb(stream[offset + 4:offset + 4 + size]))
        offset += 4 + size
    return out


def render_html(window: RecordingWindow, title: str = "ik_toolkit recording", autoplay: bool = True,
                look_at=(0.0, 0.0, 0.0)) -> str:
    """One self-contained HTML page holding the viewer code and the recorded scene.

    `look_at`: world point (m) the camera aims and orbits at.
    """
    template = resources.files(__package__).joinpath("player.html").read_text(encoding="utf-8")
    x, y, z = (float(c) for c in look_at)
    fields = {"TITLE": html.escape(title), "AUTOPLAY": "true" if autoplay else "false",
              "LOOK_AT": json.dumps([x, z, -y]),  # three.js is y-up
              "MESHCAT_JS": meshcat_js(), "SCENE": encode_scene(window.commands())}
    # One pass, so that nothing inside the inserted text is ever taken for a placeholder.
    return re.sub(r"\{\{([A-Z_]+)\}\}", lambda m: fields[m.group(1)], template)


def scene_payload(page: str) -> str:
    """The encoded scene inside a page written by render_html."""
    start = page.index('id="ikt-scene"')
    start = page.index(">", start) + 1
    return page[start:page.index("</script>", start)].strip()
