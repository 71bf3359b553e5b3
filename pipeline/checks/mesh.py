"""Mesh check: independent confirmation of the exact checks with manifold3d volumes.

The intersection volume of every pair (boolean ``^``) is zero within ``chord_error * area``
(designed contacts) or 1e-6 mm^3 (others), and ``min_gap >= required - 2 chord_error`` for every
non-contact pair (each of the two meshes lies within the chord error of its exact surface).
:func:`plan_meshes` meshes the plan itself (an independent path from the plan to meshes)."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np

from .. import clearance as cl
from .bodies import _r

__all__ = ["MeshResult", "mesh_check", "plan_meshes"]


@dataclass
class MeshResult:
    pairs: list[dict]
    verdict: bool
    chord_error: float
    seconds: float
    statuses: dict

    def to_json(self) -> dict:
        return {"verdict": "pass" if self.verdict else "fail", "chord_error": self.chord_error,
                "pairs": self.pairs, "statuses": self.statuses, "seconds": round(self.seconds, 4)}


def _as_manifold(obj: Any):
    import manifold3d as m3

    if isinstance(obj, m3.Manifold):
        return obj
    if hasattr(obj, "vertices") and hasattr(obj, "faces"):  # trimesh
        obj = (obj.vertices, obj.faces)
    verts, faces = obj
    v = np.ascontiguousarray(np.asarray(verts, dtype=np.float64))
    f = np.ascontiguousarray(np.asarray(faces, dtype=np.uint32))
    # merge duplicated vertices (per-face tessellations), as manifold needs shared vertices
    key = np.round(v / 1e-9).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    v = np.ascontiguousarray(v[first])
    f = np.ascontiguousarray(inv.reshape(-1)[f].astype(np.uint32))
    return m3.Manifold(m3.Mesh64(vert_properties=v, tri_verts=f))


def mesh_check(meshes: Mapping[str, Any], chord_error: float, required: float | Mapping,
               contacts: Iterable = (), *, search: float | None = None) -> MeshResult:
    """Independent mesh confirmation with manifold3d volumes and gaps (see module docstring).

    ``required``: one gap for every pair, or ``{frozenset((a, b)): gap}`` with ``"default"``;
    ``contacts``: pairs exempt from the gap (not from intersection), as ``(a, b)`` or
    :class:`pipeline.parts.Contact`."""
    t0 = time.perf_counter()
    man = {k: _as_manifold(v) for k, v in meshes.items()}
    statuses = {k: str(m.status()) for k, m in man.items()}
    bad = [k for k, m in man.items() if m.is_empty() or "NoError" not in str(m.status())]
    cset = {frozenset(c) if isinstance(c, (tuple, list, frozenset, set))
            else frozenset((c.a, c.b)) for c in contacts}
    names = list(man)
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            a, b = names[i], names[j]
            key = frozenset((a, b))
            if isinstance(required, Mapping):
                req = float(required.get(key, required.get("default", 0.0)))
            else:
                req = float(required)
            contact = key in cset
            inter = man[a] ^ man[b]
            vol = 0.0 if inter.is_empty() else float(inter.volume())
            if contact:
                vol_tol = chord_error * min(man[a].surface_area(), man[b].surface_area())
            else:
                vol_tol = 1e-6
            sl = search if search is not None else max(1.0, 4 * req)
            gap = float(man[a].min_gap(man[b], sl)) if vol <= vol_tol else 0.0
            need = 0.0 if contact else req - 2 * chord_error
            ok = vol <= vol_tol and (contact or gap >= need - 1e-9)
            out.append({"a": a, "b": b, "contact": contact, "intersection_volume": _r(vol),
                        "volume_tolerance": _r(vol_tol), "min_gap": _r(gap),
                        "required": _r(req), "accept_gap": _r(need), "ok": bool(ok)})
    verdict = not bad and all(p["ok"] for p in out)
    return MeshResult(out, verdict, float(chord_error), time.perf_counter() - t0, statuses)


def _polygon(shape: cl.Shape, chord: float) -> np.ndarray:
    """CCW polygon inscribed in a hull of discs, chord error <= ``chord`` on every arc."""
    pts = []
    for c, r in zip(shape.centers, shape.radii):
        n = max(8, int(math.ceil(math.pi / math.acos(max(-1.0, 1.0 - chord / r)))))
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        pts.append(c + r * np.stack([np.cos(t), np.sin(t)], -1))
    pts = np.vstack(pts)
    if shape.n == 1:
        return pts
    from scipy.spatial import ConvexHull

    return pts[ConvexHull(pts).vertices]


def plan_meshes(asm: Any, chord_error: float) -> dict:
    """Meshes of the plan's parts with manifold3d (extruded polygons, inscribed within
    ``chord_error``): an independent path from the plan to meshes, used by tests and as a fallback."""
    import manifold3d as m3

    out = {}
    for p in asm.parts:
        solids = []
        for q in p.prisms:
            shape = cl.as_shape(q.profile)
            cs = m3.CrossSection([_polygon(shape, chord_error)])
            for h in q.holes:
                hs = cl.as_shape(h)
                cs = cs - m3.CrossSection([_polygon(hs, chord_error)])
            solids.append(m3.Manifold.extrude(cs, float(q.z1 - q.z0)).translate((0, 0, float(q.z0))))
        out[p.name] = m3.Manifold.batch_boolean(solids, m3.OpType.Add) if len(solids) > 1 else solids[0]
    return out

