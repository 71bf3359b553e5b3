"""Template ``base``: the ground link, optionally wider for bed adhesion.

Like ``bar`` (two joints) or ``plate`` (three or more); one joint (a ground whose other features
are a prismatic joint's rail, laid out by the ``slide`` template): a disc: the hull of discs of radius
``(width + extra_width)/2`` about the joints, extruded ``thickness``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.parts import HullOfDiscs

from pipeline.fabrication import check_positive

KIND = "link"
__all__ = ["KIND", "Params", "Base", "make"]


@dataclass(frozen=True)
class Params:
    """Parameters of a base (mm)."""

    width: float = 10.0
    """Nominal link width (boss diameter about each joint)."""
    thickness: float = 4.0
    """Extrusion height of the link (its layer span)."""
    extra_width: float = 0.0
    """Added to the width of the ground link (more bed contact); >= 0."""

    def __post_init__(self) -> None:
        check_positive(self, ("width", "thickness"))
        if not self.extra_width >= 0:
            raise ValueError(f"extra_width: must be >= 0 (got {self.extra_width!r})")


@dataclass(frozen=True, eq=False)
class Base:
    params: Params
    joints: tuple[str, ...]
    outline: HullOfDiscs
    boss_r: dict[str, float]
    holes: tuple
    boss_d: float
    """Boss diameter, width + extra_width."""

    @property
    def thickness(self) -> float:
        return self.params.thickness

    @property
    def layer_span(self) -> tuple[float, float]:
        return (0.0, self.params.thickness)


def make(shape: dict[str, tuple[float, float]], params: Params) -> Base:
    joints = tuple(shape)
    if len(joints) < 1:
        raise ValueError("template base needs at least 1 joint")
    c = np.array([shape[j] for j in joints], dtype=float)
    d = params.width + params.extra_width
    return Base(params, joints, HullOfDiscs(c, np.full(len(c), d / 2)),
                {j: d / 2 for j in joints}, (), d)
