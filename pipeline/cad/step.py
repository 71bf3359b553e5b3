"""STEP writing with build123d's XDE writer (names and colours kept, millimetres)."""
from __future__ import annotations

from typing import Any, Sequence

__all__ = ["write_step"]


def write_step(solids: Sequence[Any], label: str, path: str) -> None:
    """Write ``solids`` as one assembly named ``label`` to ``path`` (a fixed timestamp: reproducible)."""
    from build123d import Compound, Unit, export_step

    kids = list(solids)
    root = Compound(label=label, children=kids)
    try:
        export_step(root, str(path), unit=Unit.MM, timestamp="2000-01-01T00:00:00")
    finally:
        root.children = []  # detach: the solids stay usable on their own
        for k in kids:
            k.parent = None
