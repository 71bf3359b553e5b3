"""B-rep -> triangle mesh at an absolute chord error, vertices merged, checked by manifold3d."""
from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import CheckError

__all__ = ["tessellate", "to_manifold", "merge_vertices"]


def merge_vertices(v: np.ndarray, f: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices closer than ``tol`` (OCCT duplicates them per face), drop degenerate faces."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(v).query_pairs(tol, output_type="ndarray")
    n = len(v)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(g, directed=False)
    first = np.full(label.max() + 1, -1)
    first[label[::-1]] = np.arange(n)[::-1]
    verts = v[first]
    faces = label[f]
    ok = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return verts, faces[ok]


def to_manifold(vertices: np.ndarray, faces: np.ndarray, name: str = "mesh"):
    """manifold3d.Manifold of a mesh; raises CheckError unless status is NoError and non-empty."""
    import manifold3d as m3d

    mesh = m3d.Mesh(vert_properties=np.asarray(vertices, dtype=np.float32),
                    tri_verts=np.asarray(faces, dtype=np.uint32))
    man = m3d.Manifold(mesh)
    st = man.status()
    if st != m3d.Error.NoError:
        raise CheckError(f"{name}: mesh is not manifold (manifold3d status {st.name})", name)
    if man.is_empty() or man.volume() <= 0:
        raise CheckError(f"{name}: mesh is empty or inside out (manifold3d)", name)
    return man


def tessellate(solid: Any, chord_error: float, angular: float = 0.5, name: str | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """Mesh a solid with ``BRepMesh_IncrementalMesh(relative=False)``: absolute chord error
    ``chord_error`` mm (and ``angular`` rad). Returns (vertices (n,3) float64, faces (m,3) int64),
    outward oriented, merged, and checked by manifold3d (raises CheckError)."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.TopAbs import TopAbs_FACE, TopAbs_REVERSED
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import TopoDS

    shape = getattr(solid, "wrapped", solid)
    name = name or getattr(solid, "label", None) or "solid"
    if not chord_error > 0:
        raise CheckError(f"{name}: chord error must be > 0, got {chord_error}", name)
    mesher = BRepMesh_IncrementalMesh(shape, float(chord_error), False, float(angular), False)
    mesher.Perform()
    if not mesher.IsDone():
        raise CheckError(f"{name}: BRepMesh failed", name)
    verts, faces, base = [], [], 0
    exp = TopExp_Explorer(shape, TopAbs_FACE)
    while exp.More():
        face = TopoDS.Face(exp.Current())
        loc = TopLoc_Location()
        tri = BRep_Tool.Triangulation_s(face, loc)
        if tri is None:
            raise CheckError(f"{name}: a face has no triangulation", name)
        trsf = loc.Transformation()
        nn, nt = tri.NbNodes(), tri.NbTriangles()
        pts = np.empty((nn, 3))
        for i in range(nn):
            p = tri.Node(i + 1).Transformed(trsf)
            pts[i] = (p.X(), p.Y(), p.Z())
        t = np.empty((nt, 3), dtype=np.int64)
        for i in range(nt):
            t[i] = tri.Triangle(i + 1).Get()
        t -= 1
        if face.Orientation() == TopAbs_REVERSED:
            t = t[:, ::-1]
        verts.append(pts)
        faces.append(t + base)
        base += nn
        exp.Next()
    v = np.vstack(verts)
    f = np.vstack(faces)
    scale = max(1.0, float(np.abs(v).max()))
    v, f = merge_vertices(v, f, 1e-7 * scale)
    to_manifold(v, f, name)
    return v, f
