"""``<name>.stl`` (every part as placed) and ``parts/<part>.stl`` (each alone, in place): binary STL, mm."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .files import FileSet

__all__ = ["write", "write_parts", "stl_bytes"]

_TRI = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])


def stl_bytes(vertices: np.ndarray, faces: np.ndarray, header: str = "") -> bytes:
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)
    rec = np.zeros(len(tri), dtype=_TRI)
    rec["n"] = n
    rec["v"] = tri
    head = header.encode("ascii", "replace")[:80].ljust(80, b" ")
    return head + np.uint32(len(tri)).tobytes() + rec.tobytes()


def write(assembly, solids, meshes, files: FileSet, name: str) -> list[Path]:
    vs, fs, base = [], [], 0
    for p in assembly.parts:
        v, f = meshes[p.name]
        vs.append(v)
        fs.append(f + base)
        base += len(v)
    data = stl_bytes(np.vstack(vs), np.vstack(fs), f"{name} assembly, mm, as placed")
    return [files.write_bytes(f"{name}.stl", data)]


def write_parts(assembly, solids, meshes, files: FileSet, name: str) -> list[Path]:
    out = []
    for p in assembly.parts:
        v, f = meshes[p.name]
        out.append(files.write_bytes(f"parts/{p.name}.stl", stl_bytes(v, f, f"{name}/{p.name}, mm")))
    return out
