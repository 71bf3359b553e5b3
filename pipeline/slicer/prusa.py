"""PrusaSlicer's command line on a 3MF, as the file is: ``--export-gcode --dont-arrange`` (the bed
position is part of the design), every setting from the 3MF itself, output into a temporary directory.
The slicer comes from Debian's ``prusa-slicer`` package (``make slicer``)."""
from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

from ..errors import PipelineError

__all__ = ["PACKAGE", "EXECUTABLE", "SlicerError", "SlicerMissing", "find_slicer", "require_slicer",
           "slicer_version", "slice_3mf"]

PACKAGE = "prusa-slicer"
"""The Debian package that provides the slicer."""
EXECUTABLE = "prusa-slicer"


class SlicerError(PipelineError):
    """The slicer failed on a file (its message names the file and the slicer's last lines)."""

    exit_code = 1


class SlicerMissing(PipelineError):
    """No slicer on PATH."""


def find_slicer() -> str | None:
    return shutil.which(EXECUTABLE)


def require_slicer() -> str:
    exe = find_slicer()
    if exe is None:
        raise SlicerMissing(f"{EXECUTABLE} not found on PATH: install the Debian package {PACKAGE} "
                            "(make slicer)", EXECUTABLE)
    return exe


def slicer_version(exe: str | None = None) -> str:
    """E.g. 'PrusaSlicer-2.5.0+UNKNOWN' (the first line of its --help that names it)."""
    exe = exe or require_slicer()
    p = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60)
    for line in p.stdout.splitlines():
        if line.startswith("PrusaSlicer") or line.startswith("Slic3r"):
            return line.split()[0]
    return "unknown"


def slice_3mf(path: Path | str, out_dir: Path | str | None = None, timeout: float = 600.0) -> Path:
    """Slice ``path`` into ``<out_dir>/<stem>.gcode`` (a new temporary directory when None) and return
    the G-code's path. Raises :class:`SlicerError` when the slicer fails or times out."""
    exe = require_slicer()
    path = Path(path)
    if not path.is_file():
        raise PipelineError(f"{path}: no such 3MF", str(path))
    out = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="slice."))
    out.mkdir(parents=True, exist_ok=True)
    gcode = out / f"{path.stem}.gcode"
    cmd = [exe, "--export-gcode", "--dont-arrange", "--loglevel", "1", "--datadir", str(out / "datadir"),
           "--output", str(gcode), str(path.resolve())]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=out)
    except subprocess.TimeoutExpired as err:
        raise SlicerError(f"{path}: {EXECUTABLE} did not finish in {timeout:g} s", str(path)) from err
    if p.returncode != 0 or not gcode.is_file():
        tail = " | ".join((p.stderr or p.stdout).strip().splitlines()[-3:])
        raise SlicerError(f"{path}: {EXECUTABLE} failed (exit {p.returncode}): {tail}", str(path))
    text_out = p.stdout
    if "Nothing to print" in text_out:
        raise SlicerError(f"{path}: {EXECUTABLE}: nothing to print (outside the print volume?)", str(path))
    return gcode
