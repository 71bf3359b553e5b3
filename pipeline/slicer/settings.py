"""What the design assumes of the slicer, from the plan and the process data (``processes.yaml``):
layer heights (the first included), line width, perimeters, no generated supports (designed supports
are bodies of the plan), a closing radius that cannot close a designed gap, the bed. Written into the
3MF as PrusaSlicer config keys so that opening and slicing it reproduces the design unchanged."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from ..errors import FabricationError

__all__ = ["SliceSettings", "slice_settings", "PRUSA_DEFAULT_CLOSING_RADIUS"]

PRUSA_DEFAULT_CLOSING_RADIUS = 0.049
"""PrusaSlicer's default ``slice_closing_radius`` (mm): slicing closes gaps under about twice it."""


@dataclass(frozen=True)
class SliceSettings:
    """Slicer settings of one plan (millimetres)."""

    process: str
    layer_height: float
    first_layer_height: float
    extrusion_width: float | None
    """Line width (FDM); None for processes without one."""
    perimeters: int
    """Perimeter loops: enough lines for the process's minimum wall."""
    max_bridge_mm: float | None
    """Longest span printed over nothing; None where the process supports every overhang."""
    closing_radius: float
    """``slice_closing_radius``: a quarter of the smallest designed gap, at most the default."""
    bed: tuple[float, float] | None
    max_height: float

    def prusa_config(self) -> dict[str, str]:
        """PrusaSlicer keys and values (``Metadata/Slic3r_PE.config``), sorted by key."""
        w = f"{self.extrusion_width:g}" if self.extrusion_width else "0"
        cfg = {
            "printer_technology": "FFF",
            "layer_height": f"{self.layer_height:g}",
            "first_layer_height": f"{self.first_layer_height:g}",
            "support_material": "0",
            "support_material_auto": "0",
            "raft_layers": "0",
            "perimeters": str(self.perimeters),
            "slice_closing_radius": f"{self.closing_radius:g}",
            "thick_bridges": "0",  # a bridge as thick as the nozzle would hang into a one-layer gap
            "xy_size_compensation": "0",
            "elefant_foot_compensation": "0",
            "brim_width": "0",
            "complete_objects": "0",
            "max_print_height": f"{self.max_height:g}",
        }
        for k in ("extrusion_width", "first_layer_extrusion_width", "perimeter_extrusion_width",
                  "external_perimeter_extrusion_width", "infill_extrusion_width",
                  "solid_infill_extrusion_width", "top_infill_extrusion_width"):
            cfg[k] = w
        if self.bed is not None:
            bx, by = self.bed
            cfg["bed_shape"] = f"0x0,{bx:g}x0,{bx:g}x{by:g},0x{by:g}"
        return dict(sorted(cfg.items()))

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def slice_settings(asm: Any, templates_dirs: Iterable[Path] = ()) -> SliceSettings:
    """Settings of the plan ``asm`` (an :class:`pipeline.parts.Assembly`): its own layer height and
    bed where it carries them, the rest from its process's data."""
    from ..fabrication import load_processes

    procs = load_processes(templates_dirs)
    if asm.process not in procs:
        raise FabricationError(next(iter(procs.values())).file if procs else "processes.yaml",
                               f"processes.{asm.process}", "no such process", obj=asm)
    p = procs[asm.process]

    def num(key, default=None):
        v = getattr(p, key)
        v = default if v is None else v
        if v is None:
            return None
        if not v > 0:
            raise FabricationError(p.file, f"processes.{asm.process}.{key}", f"must be a number > 0 (got {v!r})",
                                   obj=p)
        return float(v)

    grid = getattr(asm, "grid", None)  # the layer grid every face of the plan lies on
    if grid is not None:
        layer, first = grid.layer_height, grid.first_layer_height
    else:
        layer = float(asm.layer_height) if getattr(asm, "layer_height", None) else num("layer_height")
        first = num("first_layer_height") or layer
    width = num("extrusion_width")
    perimeters = max(1, math.ceil(num("min_wall") / width - 1e-9)) if width else 1
    gaps = [c.radial for c in asm.clearance_pairs if c.radial > 0] + ([asm.clearance] if asm.clearance > 0 else [])
    closing = min(PRUSA_DEFAULT_CLOSING_RADIUS, 0.25 * min(gaps)) if gaps else PRUSA_DEFAULT_CLOSING_RADIUS
    bed = getattr(asm, "bed", None)
    return SliceSettings(
        process=asm.process,
        layer_height=layer,
        first_layer_height=first,
        extrusion_width=width,
        perimeters=perimeters,
        max_bridge_mm=num("max_bridge_mm"),
        closing_radius=round(closing, 6),
        bed=None if bed is None else (float(bed[0]), float(bed[1])),
        max_height=num("max_height"),
    )
