"""The only place that imports build123d / OCP, always lazily (inside functions).

- :func:`build_solids` (``solids.py``): plan (:class:`pipeline.parts.Assembly`) -> one named,
  coloured, valid build123d ``Solid`` per part.
- :func:`tessellate` (``mesh.py``): solid -> (vertices, faces) at an absolute chord error, merged,
  checked by manifold3d.
- :func:`write_step` (``step.py``): solids -> a named, coloured STEP assembly.
- :func:`brep_distance`, :func:`brep_volume`, :func:`brep_common_volume` (``measure.py``): exact B-rep measurements for checks.
- :func:`read_step_solids`, :func:`pair_measures`, :func:`check_step_file` (``step_check.py``): any STEP
  file's solids (names, volumes, bounding boxes) and every pair's common volume and distance.
"""
from __future__ import annotations

from typing import Any

__all__ = [
    "build_solids", "tessellate", "brep_distance", "brep_volume", "brep_common_volume", "is_valid",
    "import_step_parts", "write_step", "read_step_solids", "pair_measures", "check_step_file",
]

_WHERE = {
    "build_solids": "solids",
    "is_valid": "solids",
    "tessellate": "mesh",
    "brep_distance": "measure",
    "brep_volume": "measure",
    "brep_common_volume": "measure",
    "import_step_parts": "measure",
    "write_step": "step",
    "read_step_solids": "step_check",
    "pair_measures": "step_check",
    "check_step_file": "step_check",
}


def __getattr__(name: str) -> Any:  # PEP 562: submodules load only when used
    if name in _WHERE:
        import importlib

        mod = importlib.import_module(f"{__name__}.{_WHERE[name]}")
        return getattr(mod, name)
    raise AttributeError(name)
