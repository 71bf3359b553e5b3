"""Plan -> B-rep: each prism extruded with its holes, a part's prisms fused into one solid.

OCP is imported inside the functions; the solids are wrapped as build123d ``Solid`` with
``label`` (the part name) and ``color``. Every part is built from scratch, so each solid owns its
own TShape (``.moved()`` copies would share one and lose their names in STEP).
"""
from __future__ import annotations

from typing import Any

from ..errors import CheckError
from ..parts import Assembly, Disc, Part, Prism

__all__ = ["build_solids", "build_part", "is_valid"]


def _circle_edge(c, r, z, a0=None, a1=None):
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge
    from OCP.GC import GC_MakeArcOfCircle
    from OCP.gp import gp_Ax2, gp_Circ, gp_Dir, gp_Pnt

    circ = gp_Circ(gp_Ax2(gp_Pnt(c[0], c[1], z), gp_Dir(0, 0, 1)), r)
    if a0 is None:
        return BRepBuilderAPI_MakeEdge(circ).Edge()
    arc = GC_MakeArcOfCircle(circ, a0, a1, True).Value()
    return BRepBuilderAPI_MakeEdge(arc).Edge()


def _profile_wire(profile, z):
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge, BRepBuilderAPI_MakeWire
    from OCP.gp import gp_Pnt

    mk = BRepBuilderAPI_MakeWire()
    if isinstance(profile, Disc):
        mk.Add(_circle_edge(profile.center, profile.r, z))
        return mk.Wire()
    for e in profile.elements():
        if e[0] == "circle":
            mk.Add(_circle_edge(e[1], e[2], z))
        elif e[0] == "line":
            (x0, y0), (x1, y1) = e[1], e[2]
            mk.Add(BRepBuilderAPI_MakeEdge(gp_Pnt(x0, y0, z), gp_Pnt(x1, y1, z)).Edge())
        else:
            mk.Add(_circle_edge(e[1], e[2], z, e[3], e[4]))
    if not mk.IsDone():
        raise CheckError(f"profile wire failed at z={z}")
    return mk.Wire()


def _prism_solid(pr: Prism):
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace, BRepBuilderAPI_MakeWire
    from OCP.BRepPrimAPI import BRepPrimAPI_MakePrism
    from OCP.gp import gp_Vec
    from OCP.TopoDS import TopoDS

    fm = BRepBuilderAPI_MakeFace(_profile_wire(pr.profile, pr.z0), True)
    for h in pr.holes:
        w = BRepBuilderAPI_MakeWire(_circle_edge(h.center, h.r, pr.z0)).Wire()
        fm.Add(TopoDS.Wire(w.Reversed()))
    if not fm.IsDone():
        raise CheckError("prism face failed")
    return BRepPrimAPI_MakePrism(fm.Face(), gp_Vec(0, 0, pr.z1 - pr.z0)).Shape()


def is_valid(shape: Any) -> bool:
    """OCCT's BRepCheck_Analyzer on a TopoDS_Shape or build123d shape."""
    from OCP.BRepCheck import BRepCheck_Analyzer

    return bool(BRepCheck_Analyzer(getattr(shape, "wrapped", shape)).IsValid())


def build_part(part: Part):
    """One part -> a single valid TopoDS_Solid (prisms fused, coplanar faces unified)."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Fuse
    from OCP.ShapeUpgrade import ShapeUpgrade_UnifySameDomain
    from OCP.TopAbs import TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS
    from OCP.collections import List_TopoDS_Shape as TopTools_ListOfShape

    solids = [_prism_solid(p) for p in part.prisms]
    shape = solids[0]
    if len(solids) > 1:
        args, tools = TopTools_ListOfShape(), TopTools_ListOfShape()
        args.Append(solids[0])
        for s in solids[1:]:
            tools.Append(s)
        fuse = BRepAlgoAPI_Fuse()
        fuse.SetArguments(args)
        fuse.SetTools(tools)
        fuse.Build()
        if not fuse.IsDone():
            raise CheckError(f"part {part.name}: fusing its prisms failed", part.name)
        unify = ShapeUpgrade_UnifySameDomain(fuse.Shape(), True, True, True)
        unify.Build()
        shape = unify.Shape()
    found = []
    exp = TopExp_Explorer(shape, TopAbs_SOLID)
    while exp.More():
        found.append(TopoDS.Solid(exp.Current()))
        exp.Next()
    if len(found) != 1:
        raise CheckError(f"part {part.name}: expected one solid, got {len(found)}", part.name)
    solid = found[0]
    if not is_valid(solid):
        raise CheckError(f"part {part.name}: solid fails BRepCheck_Analyzer", part.name)
    return solid


def build_solids(assembly: Assembly) -> dict[str, Any]:
    """Part name -> build123d ``Solid`` (own copy, ``label`` = name, ``color`` from the plan)."""
    from build123d import Color, Solid

    out = {}
    for part in assembly.parts:
        s = Solid(build_part(part))
        s.label = part.name
        s.color = Color(*part.color)
        out[part.name] = s
    return out
