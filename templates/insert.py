"""Joint template ``insert``: SDM joint from a prefabricated shaft and bushing.

The lowest link at the joint (the owner) gets a pocket of ``shaft_d`` holding the shaft (zero-gap
contact); every other link gets a pocket of ``bushing_od`` over ``bushing_len`` (default: its
whole thickness, centred) and a bore of ``shaft_d + 2 radial_clearance`` elsewhere. The bushing's
own bore is ``shaft_d + 2 radial_clearance``. With ``head`` the shaft carries a head of ``cap_d``
x ``cap_thickness`` one ``axial_clearance`` above the top link (a shoulder pin) to retain the stack.
Shaft and bushings are separate solids (kind ``insert``).
"""
from __future__ import annotations

from dataclasses import dataclass

from pipeline.fabrication import check_positive

KIND = "joint"
__all__ = ["KIND", "Params", "InsertJoint", "make"]


@dataclass(frozen=True)
class Params:
    """Parameters of an SDM insert joint (mm)."""

    shaft_d: float = 3.0
    """Prefabricated shaft diameter."""
    bushing_od: float = 6.0
    """Prefabricated bushing outer diameter (its pocket diameter)."""
    bushing_len: float | None = None
    """Bushing length, at most the link thickness; default the link thickness."""
    radial_clearance: float = 0.05
    """Running gap per side between shaft and bushing (and shaft and link bore)."""
    axial_clearance: float = 0.2
    """Gap between stacked links, and between the top link and the shaft head."""
    head: bool = True
    """Shaft with a retaining head above the stack."""
    cap_d: float | None = None
    """Head diameter; default bushing_od."""
    cap_thickness: float = 1.0
    """Head height."""

    def __post_init__(self) -> None:
        check_positive(self, ("shaft_d", "bushing_od", "bushing_len", "radial_clearance",
                              "axial_clearance", "cap_d", "cap_thickness"))
        if not isinstance(self.head, bool):
            raise ValueError(f"head: must be true or false (got {self.head!r})")


@dataclass(frozen=True)
class InsertJoint:
    params: Params
    shaft_r: float
    bore_r: float
    bushing_r: float
    bushing_len: float | None
    head: bool
    cap_r: float
    cap_thickness: float

    @property
    def bore_d(self) -> float:
        return 2 * self.bore_r

    @property
    def cap_d(self) -> float:
        return 2 * self.cap_r

    @property
    def owner_r(self) -> float:
        return self.shaft_r

    @property
    def outer_r(self) -> float:
        return self.bushing_r


def make(params: Params, min_wall: float) -> InsertJoint:
    cap_d = params.cap_d if params.cap_d is not None else params.bushing_od
    return InsertJoint(
        params,
        shaft_r=params.shaft_d / 2,
        bore_r=params.shaft_d / 2 + params.radial_clearance,
        bushing_r=params.bushing_od / 2,
        bushing_len=params.bushing_len,
        head=params.head,
        cap_r=cap_d / 2,
        cap_thickness=params.cap_thickness,
    )
