"""Small accessors for the fabrication stage, which also accepts plain data: tests and tools give
``resolve`` a mechanism whose ``fabrication`` section is a mapping (or None). Every other stage
reads the typed :class:`~pipeline.mechanism.Mechanism` and :class:`~pipeline.parts.Assembly`
attributes directly."""
from __future__ import annotations

from typing import Any, Mapping

__all__ = ["get", "spec_file", "joint_links"]


def get(obj: Any, key: str, default: Any = None) -> Any:
    """``obj[key]`` for mappings, ``obj.key`` otherwise; ``default`` when absent or ``obj`` is None."""
    if obj is None:
        return default
    if isinstance(obj, Mapping):
        return obj.get(key, default)
    return getattr(obj, key, default)


def spec_file(mech: Any) -> str:
    """The spec file a mechanism came from, for error messages (its name when it has no file)."""
    return str(getattr(mech, "source", None) or getattr(mech, "name", None) or "<spec>")


def joint_links(mech: Any) -> dict[str, list[str]]:
    """Joint -> the links meeting there, in spec order."""
    return {j: [l for l, ln in mech.links.items() if j in ln.joints] for j in mech.joint_names}
