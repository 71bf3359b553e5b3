"""Joint template ``pin``: print-in-place revolute joint.

The pin (``pin_d``) and its retaining cap (``cap_d`` x ``cap_thickness``) belong to the lowest
link at the joint (the owner, solid there); every other link has a bore of diameter
``bore_d = pin_d + 2 radial_clearance``; stacked links and the cap are separated axially by
``axial_clearance``. ``None`` parameters take the process defaults (templates/processes.yaml);
``cap_d`` defaults to ``bore_d + 2 cap_overlap`` with ``cap_overlap`` the process min_wall.
"""
from __future__ import annotations

from dataclasses import dataclass

from pipeline.fabrication import check_positive

KIND = "joint"
__all__ = ["KIND", "Params", "PinJoint", "make"]


@dataclass(frozen=True)
class Params:
    """Parameters of a print-in-place pin joint (mm)."""

    pin_d: float = 5.0
    """Pin diameter."""
    radial_clearance: float = 0.3
    """Gap per side between pin and bore."""
    axial_clearance: float = 0.3
    """Gap between stacked links, and between the top link and the cap."""
    cap_d: float | None = None
    """Cap diameter (> bore diameter); default bore_d + 2 cap_overlap."""
    cap_thickness: float = 1.2
    """Cap height."""
    cap_overlap: float | None = None
    """Radial overlap of the default cap over the bore; default the process min_wall."""

    def __post_init__(self) -> None:
        check_positive(self, ("pin_d", "radial_clearance", "axial_clearance", "cap_d",
                              "cap_thickness", "cap_overlap"))


@dataclass(frozen=True)
class PinJoint:
    params: Params
    pin_r: float
    bore_r: float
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
        """Radius of the feature in the owner link (solid: the pin)."""
        return self.pin_r

    @property
    def outer_r(self) -> float:
        """Largest hole this joint cuts in a link (the bore)."""
        return self.bore_r


def make(params: Params, min_wall: float) -> PinJoint:
    bore_r = params.pin_d / 2 + params.radial_clearance
    overlap = params.cap_overlap if params.cap_overlap is not None else min_wall
    cap_d = params.cap_d if params.cap_d is not None else 2 * (bore_r + overlap)
    return PinJoint(params, params.pin_d / 2, bore_r, cap_d / 2, params.cap_thickness)
