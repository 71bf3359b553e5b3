"""``<name>.glb``: binary glTF 2.0 for viewers, one named, coloured node per part.

Vertices stay in bed coordinates (mm, Z up); a root node named ``bed_z_up`` turns them into glTF's
Y-up frame and scales to metres, so viewers show the mechanism lying on the bed at true size.
Written directly (JSON + one binary buffer, deterministic) to keep trimesh out of the build path.
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from .. import jsonio
from .files import FileSet

__all__ = ["write", "glb_bytes"]

_FLOAT, _UINT = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
# rotation -90 deg about X (Z up -> Y up) and mm -> m, column-major 4x4
_ROOT = [0.001, 0, 0, 0, 0, 0, -0.001, 0, 0, 0.001, 0, 0, 0, 0, 0, 1]


def glb_bytes(objects: list[tuple[str, tuple, np.ndarray, np.ndarray]]) -> bytes:
    """objects: (name, rgba, vertices (n,3), faces (m,3))."""
    blob = bytearray()
    views, accessors, meshes, nodes, materials = [], [], [], [], []

    def add(data: bytes, target: int) -> int:
        while len(blob) % 4:
            blob.append(0)
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data), "target": target})
        blob.extend(data)
        return len(views) - 1

    for k, (name, rgba, v, f) in enumerate(objects):
        v32 = np.ascontiguousarray(v, dtype="<f4")
        f32 = np.ascontiguousarray(f, dtype="<u4")
        pv = add(v32.tobytes(), _ARRAY_BUFFER)
        accessors.append({"bufferView": pv, "componentType": _FLOAT, "count": len(v32), "type": "VEC3",
                          "min": v32.min(axis=0).tolist(), "max": v32.max(axis=0).tolist()})
        iv = add(f32.tobytes(), _ELEMENT_ARRAY_BUFFER)
        accessors.append({"bufferView": iv, "componentType": _UINT, "count": int(f32.size),
                          "type": "SCALAR"})
        materials.append({"name": name, "pbrMetallicRoughness": {
            "baseColorFactor": [float(x) for x in rgba], "metallicFactor": 0.0, "roughnessFactor": 0.8}})
        meshes.append({"name": name, "primitives": [
            {"attributes": {"POSITION": 2 * k}, "indices": 2 * k + 1, "material": k}]})
        nodes.append({"name": name, "mesh": k})
    nodes.append({"name": "bed_z_up", "matrix": _ROOT, "children": list(range(len(objects)))})
    while len(blob) % 4:
        blob.append(0)
    doc = {
        "asset": {"version": "2.0", "generator": "pipeline.export.glb"},
        "scene": 0,
        "scenes": [{"nodes": [len(nodes) - 1]}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(blob)}],
    }
    js = jsonio.dumps(doc, indent=None, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
            + struct.pack("<I4s", len(blob), b"BIN\x00") + bytes(blob))


def write(assembly, solids, meshes, files: FileSet, name: str) -> list[Path]:
    objs = [(p.name, p.color, *meshes[p.name]) for p in assembly.parts]
    return [files.write_bytes(f"{name}.glb", glb_bytes(objs))]
