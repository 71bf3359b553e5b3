"""``<name>.step``: the assembly, one named, coloured solid per part (the kernel call is in pipeline.cad)."""
from __future__ import annotations

from pathlib import Path

from .files import FileSet

__all__ = ["write"]


def write(assembly, solids, meshes, files: FileSet, name: str) -> list[Path]:
    from ..cad import write_step

    rel = f"{name}.step"
    tmp = files.tmp(rel)
    write_step([solids[p.name] for p in assembly.parts], name, str(tmp))
    return [files.commit(rel, tmp)]
