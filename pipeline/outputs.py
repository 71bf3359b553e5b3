"""Reading a built output directory (``out/<name>/``): its JSON files, its spec and its plan.

The stages that read a build after it was written (the report, the SDM hand-off) share these
helpers, so that none of them borrows another's. Missing or unreadable JSON reads as None; a spec
that cannot be found raises :class:`~pipeline.errors.PipelineError`."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from .errors import PipelineError

__all__ = ["read_json", "load_output_spec", "load_output_plan"]


def read_json(p: Path) -> dict | None:
    """The JSON object in ``p``, or None when the file is missing or not JSON."""
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def load_output_spec(d: Path, pose: dict, manifest: dict | None) -> tuple[Any, Path]:
    """``(Mechanism, path)`` of the spec a build in ``d`` came from: its copy ``spec.yaml``, else the
    path recorded in ``manifest.json`` / ``pose.json`` (as given, then relative to ``d``), else
    ``models/<name>.yaml`` here or beside the output folder."""
    from .spec import load_spec

    cands = [d / "spec.yaml"]
    for obj in (manifest or {}, pose):
        sp = obj.get("spec") or obj.get("spec_path")
        if isinstance(sp, Mapping):
            sp = sp.get("path")
        if sp:
            cands += [Path(sp), d / sp]
    name = pose.get("mechanism") or d.name
    cands += [Path("models") / f"{name}.yaml", d.resolve().parent.parent / "models" / f"{name}.yaml"]
    for c in cands:
        if c.is_file():
            return load_spec(c), c
    raise PipelineError(f"{d}: cannot find the spec (tried {', '.join(map(str, cands))})")


def load_output_plan(d: Path):
    """``(Assembly, file name)`` of the plan the build wrote (``plan.json``, else the older
    ``assembly.json``), or ``(None, None)`` when there is none that reads."""
    from .parts import Assembly

    for f in ("plan.json", "assembly.json"):
        js = read_json(d / f)
        if js:
            try:
                return Assembly.from_json(js), f
            except (KeyError, TypeError, ValueError):
                continue
    return None, None
