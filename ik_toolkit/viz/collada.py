"""Collada files rewritten so that meshcat 0.3's viewer draws all of them.

meshcat merges the meshes of a .dae file into one geometry and collects one material per
mesh; a mesh with several materials contributes an *array*, and the merged geometry then
has an array of arrays that three.js cannot draw: those parts vanish (the UR5's visual
meshes lose most of their parts: example-robot-data issue #177, fixed upstream in
meshcat PR #170 but not in the viewer bundled with meshcat-python 0.3.2). Splitting each
multi-material mesh into one mesh per material avoids it; materials, textures and node
transforms stay as they are.
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET

NS = "http://www.collada.org/2005/11/COLLADASchema"
_PRIMITIVES = {f"{{{NS}}}{t}" for t in ("triangles", "polylist", "polygons", "trifans", "tristrips", "lines", "linestrips")}


def _q(tag: str) -> str:
    return f"{{{NS}}}{tag}"


def primitive_counts(text: str) -> list[int]:
    """Number of primitive elements (one per material) of each mesh in a Collada document."""
    root = ET.fromstring(text)
    return [sum(child.tag in _PRIMITIVES for child in mesh) for mesh in root.iter(_q("mesh"))]


def split_materials(text: str) -> str:
    """The Collada document with one mesh per material (unchanged if there is nothing to split)."""
    counts = primitive_counts(text)
    if len(counts) < 2 or max(counts) < 2:
        return text  # meshcat does not merge a single mesh, and single-material meshes merge fine
    ET.register_namespace("", NS)
    root = ET.fromstring(text)
    library = root.find(_q("library_geometries"))
    parts: dict[str, list[str]] = {}  # original geometry id -> ids of its one-material copies
    for geometry in list(library):
        mesh = geometry.find(_q("mesh"))
        primitives = [c for c in mesh if c.tag in _PRIMITIVES] if mesh is not None else []
        if len(primitives) < 2:
            continue
        position = list(library).index(geometry)
        library.remove(geometry)
        ids = []
        for k in range(len(primitives)):
            part = copy.deepcopy(geometry)
            part.set("id", f"{geometry.get('id')}-material{k}")
            part_mesh = part.find(_q("mesh"))
            for j, primitive in enumerate([c for c in part_mesh if c.tag in _PRIMITIVES]):
                if j != k:
                    part_mesh.remove(primitive)
            library.insert(position + k, part)
            ids.append(part.get("id"))
        parts[geometry.get("id")] = ids
    for parent in root.iter():
        for instance in [c for c in parent if c.tag == _q("instance_geometry")]:
            ids = parts.get((instance.get("url") or "").lstrip("#"))
            if not ids:
                continue
            at = list(parent).index(instance)
            parent.remove(instance)
            for k, part_id in enumerate(ids):
                copy_ = copy.deepcopy(instance)
                copy_.set("url", f"#{part_id}")
                parent.insert(at + k, copy_)
    return ET.tostring(root, encoding="unicode", xml_declaration=True)
