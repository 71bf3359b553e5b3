"""``manifest.json``: every file with its sha256 and size, the chord error, package versions and the
spec hash."""
from __future__ import annotations

import json
import platform
from importlib import metadata
from pathlib import Path

from .. import jsonio
from .files import FileSet, sha256

__all__ = ["SCHEMA", "SCHEMA_VERSION", "PACKAGES", "UNHASHED", "versions", "listed", "build_manifest",
           "write", "read", "refresh"]

#: Names a manifest this pipeline wrote (only such an output may be replaced by a later build).
SCHEMA = "planar-mechanism-build"
SCHEMA_VERSION = 1

PACKAGES = ("pipeline", "build123d", "cadquery-ocp-novtk", "manifold3d", "trimesh", "numpy", "scipy")


UNHASHED = {jsonio.TIMINGS_FILE: "run times; differs between two builds of one spec",
            jsonio.SLICE_FILE: "PrusaSlicer's G-code read back: the slicer's output varies a little from run to run "
                          "(checks.json keeps the verdict)"}
"""Files of an output directory the manifest names but does not hash (they are not reproducible)."""


def listed(root: Path) -> list[Path]:
    """The files a finished output's manifest lists with their sha256: every file under ``root``
    except ``manifest.json`` itself, the ``UNHASHED`` ones, temporary files and hidden ones (the build's
    marker, :data:`pipeline.outdir.MARKER`)."""
    root = Path(root)
    return sorted(p for p in root.rglob("*") if p.is_file() and p.name != "manifest.json"
                  and p.relative_to(root).as_posix() not in UNHASHED
                  and not p.name.endswith((".tmp", ".part")) and not p.name.startswith("."))  # build marker


def versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = None
    return out


def build_manifest(assembly, files: FileSet, name: str) -> dict:
    entries = {}
    for p in sorted(files.written):
        rel = p.relative_to(files.root).as_posix()
        entries[rel] = {"sha256": sha256(p), "bytes": p.stat().st_size}
    return {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "name": name,
        "units": "mm",
        "process": assembly.process,
        "chord_error_mm": assembly.chord_error,
        "spec_hash": assembly.spec_hash,
        "spec": getattr(assembly, "source", None),
        "parts": [p.name for p in assembly.parts],
        "layers": dict(assembly.layers),
        "height_mm": assembly.height,
        "versions": versions(),
        "files": entries,
        "reproducible": "every file in 'files' is byte-identical for the same spec and versions",
        "unhashed": {k: v for k, v in UNHASHED.items() if (files.root / k).is_file()},
    }


def write(manifest: dict, files: FileSet) -> Path:
    return files.write_bytes("manifest.json", (jsonio.dumps(manifest, indent=2) + "\n").encode())


def read(out_dir: Path | str) -> dict | None:
    """``manifest.json`` of an output (None when there is none); PipelineError (exit 2) when it is not
    a JSON object with a ``files`` object."""
    from ..errors import PipelineError

    path = Path(out_dir) / "manifest.json"
    if not path.is_file():
        return None
    try:
        man = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise PipelineError(f"{path}: cannot read as JSON ({e})", str(path)) from e
    if not isinstance(man, dict) or not isinstance(man.get("files"), dict):
        raise PipelineError(f"{path}: files: missing or not an object", str(path))
    return man


def refresh(out_dir: Path | str, rels) -> dict | None:
    """Re-hash the files ``rels`` (paths relative to ``out_dir``) that a command rewrote, so
    ``manifest.json`` stays true for them; every other entry is left as it was (a file changed by
    someone else stays detectable). No manifest: nothing to keep true, None."""
    root = Path(out_dir)
    man = read(root)
    if man is None:
        return None
    entries = man["files"]
    for rel in rels:
        f = root / rel
        if rel in UNHASHED:  # named, not hashed
            if f.is_file():
                man.setdefault("unhashed", {})[rel] = UNHASHED[rel]
        elif f.is_file():
            entries[rel] = {"sha256": sha256(f), "bytes": f.stat().st_size}
    man["files"] = dict(sorted(entries.items()))
    write(man, FileSet(root))
    return man
