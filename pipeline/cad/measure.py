"""Exact B-rep measurements (OCCT) for checks and tests."""
from __future__ import annotations

from typing import Any

__all__ = ["brep_distance", "brep_volume", "brep_common_volume", "import_step_parts"]


def brep_distance(a: Any, b: Any) -> float:
    """Minimum distance between two shapes (BRepExtrema_DistShapeShape; 0 when they touch)."""
    from OCP.BRepExtrema import BRepExtrema_DistShapeShape

    d = BRepExtrema_DistShapeShape(getattr(a, "wrapped", a), getattr(b, "wrapped", b))
    d.Perform()
    if not d.IsDone():
        raise RuntimeError("BRepExtrema_DistShapeShape failed")
    return float(d.Value())


def brep_volume(a: Any) -> float:
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(getattr(a, "wrapped", a), props)
    return float(props.Mass())


def import_step_parts(path) -> dict[str, Any]:
    """Re-import a STEP assembly: label -> build123d shape (leaf solids)."""
    from build123d import import_step

    root = import_step(str(path))
    out: dict[str, Any] = {}
    stack = [root]
    while stack:
        node = stack.pop()
        kids = list(getattr(node, "children", ()) or ())
        if kids:
            stack.extend(kids)
        elif node.label:
            out.setdefault(node.label, node)
    return out


def brep_common_volume(a: Any, b: Any) -> float:
    """Volume of the boolean intersection of two shapes (0 when disjoint or only touching)."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Common

    op = BRepAlgoAPI_Common(getattr(a, "wrapped", a), getattr(b, "wrapped", b))
    op.Build()
    if not op.IsDone():
        raise RuntimeError("BRepAlgoAPI_Common failed")
    return brep_volume(op.Shape())
