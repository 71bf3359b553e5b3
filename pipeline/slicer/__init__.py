"""The slicer in the loop: what the design assumes of a slicer (:mod:`.settings`, written into the
3MF), PrusaSlicer's command line (:mod:`.prusa`), G-code read back (:mod:`.gcode`) and checked against
the plan (:mod:`.roundtrip`). Numpy/scipy only; the slicer is an external program."""
from __future__ import annotations

__all__ = ["settings", "prusa", "gcode", "roundtrip"]
