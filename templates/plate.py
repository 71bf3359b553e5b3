"""Template ``plate``: a link of three or more joints, the hull of the joint bosses.

Outline: the hull of discs of radius ``width/2`` about every joint, extruded ``thickness``.
Optional lightening: one round hole at the centroid of the joints, as large as leaves
``lightening_wall`` to the outline and to every boss (skipped below ``min_lightening_d``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.parts import Disc, HullOfDiscs

from pipeline.fabrication import check_positive

KIND = "link"
__all__ = ["KIND", "Params", "Plate", "make"]


@dataclass(frozen=True)
class Params:
    """Parameters of a plate (mm)."""

    width: float = 10.0
    """Boss diameter about each joint (and the width of the plate's edges)."""
    thickness: float = 4.0
    """Extrusion height of the link (its layer span)."""
    lightening: bool = False
    """Cut a lightening hole at the joints' centroid."""
    lightening_wall: float = 2.0
    """Material left between the lightening hole and the outline or any boss."""
    min_lightening_d: float = 3.0
    """No hole when the largest possible one is smaller than this."""

    def __post_init__(self) -> None:
        check_positive(self, ("width", "thickness", "lightening_wall", "min_lightening_d"))
        if not isinstance(self.lightening, bool):
            raise ValueError(f"lightening: must be true or false (got {self.lightening!r})")


@dataclass(frozen=True, eq=False)
class Plate:
    params: Params
    joints: tuple[str, ...]
    outline: HullOfDiscs
    boss_r: dict[str, float]
    holes: tuple[Disc, ...]
    """Lightening hole (0 or 1) in the local frame."""

    @property
    def thickness(self) -> float:
        return self.params.thickness

    @property
    def layer_span(self) -> tuple[float, float]:
        return (0.0, self.params.thickness)


def _inset_radius(outline: HullOfDiscs, p: np.ndarray) -> float:
    """Distance from an interior point p to the outline boundary (segments and arcs)."""
    best = np.inf
    for e in outline.elements():
        if e[0] == "line":
            a, b = np.array(e[1]), np.array(e[2])
            t = b - a
            s = min(1.0, max(0.0, float((p - a) @ t) / float(t @ t)))
            best = min(best, float(np.hypot(*(p - (a + s * t)))))
        elif e[0] == "arc":
            c, r, a0, a1 = np.array(e[1]), e[2], e[3], e[4]
            ang = np.arctan2(*(p - c)[::-1])
            while ang < a0:
                ang += 2 * np.pi
            if ang <= a1:
                best = min(best, abs(r - float(np.hypot(*(p - c)))))
            else:
                for q in (a0, a1):
                    best = min(best, float(np.hypot(*(p - c - r * np.array([np.cos(q), np.sin(q)])))))
        else:
            best = min(best, abs(e[2] - float(np.hypot(*(p - np.array(e[1]))))))
    return best


def make(shape: dict[str, tuple[float, float]], params: Params) -> Plate:
    joints = tuple(shape)
    if len(joints) < 2:
        raise ValueError("template plate needs at least 2 joints")
    c = np.array([shape[j] for j in joints], dtype=float)
    r = params.width / 2
    outline = HullOfDiscs(c, np.full(len(c), r))
    holes: tuple[Disc, ...] = ()
    if params.lightening and len(c) >= 3:
        g = c.mean(axis=0)
        rmax = min(_inset_radius(outline, g),
                   float(np.min(np.hypot(*(c - g).T))) - r) - params.lightening_wall
        if 2 * rmax >= params.min_lightening_d:
            holes = (Disc((g[0], g[1]), rmax),)
    return Plate(params, joints, outline, {j: r for j in joints}, holes)
