"""Every JSON file the pipeline writes goes through :func:`dumps`: one encoder, one number format.

Floats are written with ``SIGNIFICANT`` (15) significant digits: every value stays exact to 5e-15
of itself (far below any tolerance the pipeline reports), and the noise that binary arithmetic on
spec values leaves in the last one or two digits goes (``29.999999999999996`` is written ``30.0``,
``11.399999999999999`` as ``11.4``). A difference of two close numbers carries the noise of its
operands, not of itself: :func:`difference` rounds it on the operands' grid
(``50 - 49.9775`` is ``0.0225``, not ``0.022500000000000853``). numpy values become plain numbers.

Run times do not belong in the reproducible files: :func:`pop_timings` takes them out of a
result, and :func:`add_timings` collects them in ``timings.json`` (``TIMINGS_FILE``), the one file
of an output directory that differs between two builds of the same spec.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Callable, Mapping

__all__ = ["SIGNIFICANT", "RELATIVE", "difference", "TIMINGS_FILE", "SLICE_FILE", "clean", "dumps", "write_json", "pop_timings", "add_timings"]

SIGNIFICANT = 15
RELATIVE = 0.5 * 10.0 ** (1 - SIGNIFICANT)
"""The largest relative change :func:`clean` makes to a float (5e-15)."""
TIMINGS_FILE = "timings.json"
SLICE_FILE = "slice.json"  # the slicer round trip's figures (pipeline.slicer.roundtrip)
_TIME_KEYS = ("seconds", "slicer_seconds")


def _float(x: float) -> float:
    if not math.isfinite(x) or x == 0.0:
        return x
    return float(f"{x:.{SIGNIFICANT}g}")


def difference(a: float, b: float) -> float:
    """``a - b`` rounded to ``SIGNIFICANT`` digits of the larger operand (its honest precision)."""
    a, b = float(a), float(b)
    d = a - b
    big = max(abs(a), abs(b))
    if not math.isfinite(d) or big == 0.0:
        return d
    return _float(round(d, SIGNIFICANT - 1 - math.floor(math.log10(big))))


def clean(obj: Any, default: Callable[[Any], Any] | None = None) -> Any:
    """A copy of ``obj`` with floats rounded to ``SIGNIFICANT`` digits and numpy values made plain;
    ``default`` converts any other object (else TypeError)."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, (str, int)):
        return obj
    if isinstance(obj, float):
        return _float(obj)
    if isinstance(obj, Mapping):
        return {k if isinstance(k, str) else str(k): clean(v, default) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v, default) for v in obj]
    tolist = getattr(obj, "tolist", None)  # numpy arrays and scalars
    if callable(tolist):
        return clean(tolist(), default)
    if isinstance(obj, Path):
        return str(obj)
    if default is not None:
        return clean(default(obj))
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def dumps(obj: Any, indent: int | None = 1, default: Callable[[Any], Any] | None = None, **kw) -> str:
    """JSON text of ``obj`` through :func:`clean` (``kw`` as for :func:`json.dumps`)."""
    return json.dumps(clean(obj, default), indent=indent, **kw)


def write_json(path: Path | str, obj: Any, indent: int | None = 1, **kw) -> Path:
    """Write ``obj`` to ``path`` atomically (a temporary name beside it, then a rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(dumps(obj, indent=indent, **kw) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def pop_timings(obj: Any, _prefix: str = "") -> dict[str, float]:
    """Remove every run-time entry (key ``seconds``) from the nested dicts of ``obj`` in place;
    return them as ``{dotted.path: seconds}``."""
    out: dict[str, float] = {}
    if isinstance(obj, dict):
        for k in list(obj):
            path = f"{_prefix}{k}"
            if k in _TIME_KEYS and isinstance(obj[k], (int, float)):
                out[path] = float(obj.pop(k))
            else:
                out.update(pop_timings(obj[k], path + "."))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.update(pop_timings(v, f"{_prefix}{i}."))
    return out


def add_timings(out_dir: Path | str, section: str, timings: Mapping[str, float]) -> Path:
    """Merge ``timings`` into ``out_dir/timings.json`` under ``section`` (replacing that section)."""
    path = Path(out_dir) / TIMINGS_FILE
    doc: dict = {}
    if path.is_file():
        try:
            doc = json.loads(path.read_text())
        except ValueError:
            doc = {}
    doc.setdefault("note", "run times in seconds; the only file that differs between two builds of one spec")
    doc[section] = dict(timings)
    return write_json(path, doc)
