"""Template ``bar``: a binary link with rounded ends.

One joint (a prismatic joint's slider block: the block itself is laid out by the ``slide`` joint
template): a disc of radius ``width/2``, the boss carrying the block's pin.

Outline: the hull of two discs of radius ``width/2`` centred on the two joints (stadium shape),
extruded ``thickness`` (its layer span is ``(0, thickness)`` above the layer base). Built in the
link's local frame from the link's joint coordinates.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.parts import Disc, HullOfDiscs

from pipeline.fabrication import check_positive

KIND = "link"
__all__ = ["KIND", "Params", "Bar", "make"]


@dataclass(frozen=True)
class Params:
    """Parameters of a bar (mm)."""

    width: float = 10.0
    """Width of the bar; the rounded ends have radius width/2 about the joints."""
    thickness: float = 4.0
    """Extrusion height of the link (its layer span)."""

    def __post_init__(self) -> None:
        check_positive(self, ("width", "thickness"))


@dataclass(frozen=True, eq=False)
class Bar:
    params: Params
    joints: tuple[str, ...]
    outline: HullOfDiscs
    """Outline in the local frame."""
    boss_r: dict[str, float]
    """Material radius around each joint (bores must leave min_wall inside it)."""
    holes: tuple[Disc, ...]
    """Lightening holes in the local frame (none for a bar)."""
    length: float
    """Distance between the joints."""

    @property
    def thickness(self) -> float:
        return self.params.thickness

    @property
    def layer_span(self) -> tuple[float, float]:
        return (0.0, self.params.thickness)

    def area(self) -> float:
        """Analytic outline area: pi r^2 + 2 r L."""
        r = self.params.width / 2
        return math.pi * r * r + 2 * r * self.length


def make(shape: dict[str, tuple[float, float]], params: Params) -> Bar:
    joints = tuple(shape)
    if len(joints) not in (1, 2):
        raise ValueError(f"template bar needs 1 or 2 joints, link has {len(joints)} (use plate)")
    c = np.array([shape[j] for j in joints], dtype=float)
    r = params.width / 2
    return Bar(
        params=params,
        joints=joints,
        outline=HullOfDiscs(c, np.full(len(c), r)),
        boss_r={j: r for j in joints},
        holes=(),
        length=float(np.hypot(*(c[-1] - c[0]))),
    )
