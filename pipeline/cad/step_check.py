"""Re-reading any STEP file for checks (OCCT): its solids with their names, exact volumes and
bounding boxes, and every pair's common volume (boolean) and minimum distance (BRepExtrema).

Used by ``pipeline check DIR`` (our STEP against the plan, :mod:`pipeline.verify`) and by
``pipeline check FILE.step --clearance C`` (any assembly: :func:`check_step_file`).

Tolerances (passed in; the defaults are documented here): ``tol`` (mm, default :data:`STEP_TOL`)
covers the STEP file's decimal rounding and OCCT's own precision (1e-7 mm); a pair overlaps when its
common volume exceeds ``tol`` times the smaller solid's surface area (a layer thinner than ``tol``
over its whole surface is rounding, anything more is material in two places), and its gap is too
small when the minimum distance is below ``clearance - tol``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from ..errors import CheckError, PipelineError
from .measure import brep_common_volume, brep_distance, brep_volume

__all__ = ["STEP_TOL", "StepSolid", "read_step_solids", "pair_measures", "check_step_file"]

STEP_TOL = 1e-6
"""Default length tolerance (mm) when comparing a STEP's exact geometry (rounding only)."""


@dataclass
class StepSolid:
    """One solid of a STEP file, placed: ``bbox`` is (xmin, ymin, zmin, xmax, ymax, zmax)."""

    name: str
    shape: Any  # TopoDS_Solid, located
    volume: float
    area: float
    bbox: tuple[float, float, float, float, float, float]

    def to_json(self) -> dict:
        return {"name": self.name, "volume": round(self.volume, 6), "surface_area": round(self.area, 6),
                "bbox": [round(v, 6) for v in self.bbox]}


def _area(shape) -> float:
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    sp = GProp_GProps()
    BRepGProp.SurfaceProperties_s(shape, sp)
    return float(sp.Mass())


def _bbox(shape) -> tuple:
    from OCP.Bnd import Bnd_Box
    from OCP.BRepBndLib import BRepBndLib

    box = Bnd_Box()
    BRepBndLib.AddOptimal_s(shape, box, False, False)  # exact geometry, no tolerance enlargement
    lo, hi = box.CornerMin(), box.CornerMax()
    return (lo.X(), lo.Y(), lo.Z(), hi.X(), hi.Y(), hi.Z())


def _solids_of(shape) -> list:
    from OCP.TopAbs import TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    out, exp = [], TopExp_Explorer(shape, TopAbs_SOLID)
    while exp.More():
        out.append(TopoDS.Solid(exp.Current()))
        exp.Next()
    return out


def read_step_solids(path: str | Path) -> list[StepSolid]:
    """Every solid of a STEP file, in the file's order, named by its label (``label#k`` when one
    labelled node holds several solids, ``solid<k>`` when unlabelled). Raises PipelineError (exit 2)
    when the file cannot be read or holds no solid."""
    from build123d import import_step

    p = Path(path)
    if not p.is_file():
        raise PipelineError(f"{p}: no such STEP file", str(p))
    with open(p, "rb") as fh:
        head = fh.read(64).lstrip(b"\xef\xbb\xbf \t\r\n")
    if not head.startswith(b"ISO-10303-21;"):
        raise PipelineError(f"{p}: not a STEP file (no ISO-10303-21 header)", str(p))
    try:
        root = import_step(str(p))
        leaves, stack = [], [root]
        while stack:
            node = stack.pop(0)
            kids = list(getattr(node, "children", ()) or ())
            if kids:
                stack[:0] = kids
            elif not node.is_null:
                leaves.append((node, _solids_of(node.wrapped)))
    except Exception as e:  # noqa: BLE001 - the reader raises many types on foreign or junk files
        raise PipelineError(f"{p}: not a readable STEP file ({type(e).__name__}: {e})"[:300], str(p)) from e
    out: list[StepSolid] = []
    for leaf, solids in leaves:
        for k, s in enumerate(solids):
            label = getattr(leaf, "label", "") or ""
            name = (label if len(solids) == 1 else f"{label}#{k}") if label else f"solid{len(out)}"
            out.append(StepSolid(name, s, brep_volume(s), _area(s), _bbox(s)))
    if not out:
        raise PipelineError(f"{p}: the STEP file holds no solid", str(p))
    return out


def pair_measures(solids: Sequence[StepSolid], tol: float = STEP_TOL) -> list[dict]:
    """Every pair of solids: common volume (boolean), its tolerance, ``overlap`` (the common volume above
    it), and minimum distance (0 when they touch or overlap)."""
    out = []
    for i in range(len(solids)):
        for j in range(i + 1, len(solids)):
            a, b = solids[i], solids[j]
            try:
                common, dist = max(0.0, brep_common_volume(a.shape, b.shape)), brep_distance(a.shape, b.shape)
            except RuntimeError as e:  # the kernel could not measure this pair: not a pass
                raise CheckError(f"{a.name}-{b.name}: {e}", (a.name, b.name)) from e
            vtol = tol * min(a.area, b.area)
            out.append({"a": a.name, "b": b.name, "common_volume": round(common, 9), "volume_tolerance": vtol,
                        "overlap": common > vtol, "min_distance": round(dist, 9)})
    return out


def check_step_file(path: str | Path, clearance: float, tol: float = STEP_TOL) -> dict:
    """``pipeline check FILE.step --clearance C``: every pair of solids of any STEP assembly
    intersected and measured; a pair fails when it overlaps or its gap is below ``clearance``."""
    if not (clearance >= 0.0):
        raise PipelineError(f"--clearance: must be >= 0 mm (got {clearance})", clearance)
    solids = read_step_solids(path)
    pairs = pair_measures(solids, tol)
    for p in pairs:
        p["ok"] = not p["overlap"] and p["min_distance"] >= clearance - tol
    return {"file": str(path), "units": "mm", "clearance": clearance, "tolerance": tol,
            "solids": [s.to_json() for s in solids], "pairs": pairs,
            "verdict": "pass" if all(p["ok"] for p in pairs) else "fail"}
