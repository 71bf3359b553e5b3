"""``<name>.step``: the assembly, one named, coloured solid per part (build123d XDE writer, mm)."""
from __future__ import annotations

from pathlib import Path

from .files import FileSet

__all__ = ["write"]


def write(assembly, solids, meshes, files: FileSet, name: str) -> list[Path]:
    from build123d import Compound, Unit, export_step

    kids = [solids[p.name] for p in assembly.parts]
    root = Compound(label=name, children=kids)
    rel = f"{name}.step"
    tmp = files.tmp(rel)
    try:
        export_step(root, str(tmp), unit=Unit.MM, timestamp="2000-01-01T00:00:00")
    finally:
        root.children = []  # detach: the solids stay usable on their own
        for k in kids:
            k.parent = None
    return [files.commit(rel, tmp)]
