"""Exports, one module per format, and :func:`write_all`.

``WRITERS`` maps a format name to its writer ``(assembly, solids, meshes, files, name) -> [paths]``;
add a format by adding a module and a row. Meshes are made once, at the assembly's absolute chord
error, and shared by the mesh formats.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping

from .. import jsonio
from . import glb, manifest, step, stl, threemf
from .files import FileSet

__all__ = ["WRITERS", "write_all", "PLAN_FILE"]

Writer = Callable[..., list]

WRITERS: dict[str, Writer] = {
    "step": step.write,
    "stl": stl.write,
    "parts_stl": stl.write_parts,
    "3mf": threemf.write,
    "glb": glb.write,
}

PLAN_FILE = "plan.json"
"""The 2.5D plan (parts, layers, clearance pairs, contacts) so checks can re-run on an output."""


def write_all(
    assembly: Any,
    solids: Mapping[str, Any],
    out_dir: Path | str,
    name: str | None = None,
    extra_json: Mapping[str, Mapping] | None = None,
    formats: list[str] | None = None,
    meshes: Mapping[str, tuple] | None = None,
) -> dict:
    """Write every format of ``WRITERS`` (or ``formats``), ``plan.json``, the ``extra_json`` files
    ({'pose.json': {...}}) and ``manifest.json`` into ``out_dir``; returns the manifest. On any
    error, the files written by this call are removed again and the error is re-raised."""
    from ..cad import tessellate

    name = name or assembly.name
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = FileSet(out)
    try:
        if meshes is None:
            meshes = {p.name: tessellate(solids[p.name], assembly.chord_error, name=p.name)
                      for p in assembly.parts}
        for fmt in formats or list(WRITERS):
            WRITERS[fmt](assembly, solids, meshes, files, name)
        files.write_bytes(PLAN_FILE, (jsonio.dumps(assembly.to_json(), indent=1) + "\n").encode())
        for fname, obj in (extra_json or {}).items():
            if Path(fname).name != fname or fname == "manifest.json":
                raise ValueError(f"extra_json: {fname!r} must be a plain file name")
            files.write_bytes(fname, (jsonio.dumps(obj, indent=2) + "\n").encode())
        man = manifest.build_manifest(assembly, files, name)
        manifest.write(man, files)
        return man
    except BaseException:
        files.rollback()
        raise

