"""Bodies and rules: the prisms of the plan's parts, and the gap each pair of them must keep.

A :class:`Body` is one prism of one part (``profile - holes`` over ``[z0, z1]``), carried by a link
(an insert by the link of its pocket).  :class:`_Rules` holds the requirements: designed pin/bore
pairs (``Assembly.clearance_pairs``) their radial and axial clearance, designed contacts
(``Assembly.contacts``) only no intersection, every other pair ``Assembly.clearance`` in plane and
the smallest designed axial clearance across layers; none below the process minimum of
``templates/processes.yaml`` (a joint designed with zero clearance fails)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .. import clearance as cl
from .. import supports as sup

__all__ = ["TOL", "Body", "bodies_of"]

TOL = 1e-9
"""Absolute tolerance (mm) when comparing an exact gap with its requirement (rounding only)."""


@dataclass(eq=False)
class Body:
    """One prism of one part: ``shape`` (hull of discs) minus ``holes`` over ``[z0, z1]``."""

    part: str
    link: str | None
    index: int
    shape: cl.Shape
    holes: list  # [(center (2,), r)]
    z0: float
    z1: float

    @property
    def centres(self) -> np.ndarray:
        hc = [np.asarray(c, float) for c, _ in self.holes]
        return np.vstack([self.shape.centers] + [h[None] for h in hc]) if hc else self.shape.centers

    def moved(self, R: np.ndarray, t: np.ndarray) -> "Body":
        """``x -> R x + t`` (R (2,2), t (2,))."""
        return Body(self.part, self.link, self.index,
                    cl.Shape(self.shape.centers @ R.T + t, self.shape.radii),
                    [(np.asarray(c, float) @ R.T + t, r) for c, r in self.holes], self.z0, self.z1)


def _part_links(asm: Any) -> dict[str, str | None]:
    """Link carried by each part: its own, or for an insert the link of its pocket (contacts)."""
    out = {p.name: p.link for p in asm.parts}
    names = set(out)
    for c in asm.contacts:
        a, b = c.a, c.b
        if out.get(a) is None and out.get(b) is not None:
            out[a] = out[b]
        elif out.get(b) is None and out.get(a) is not None:
            out[b] = out[a]
    return {k: v for k, v in out.items() if k in names}


def bodies_of(asm: Any) -> list[Body]:
    """Every prism of every part of an Assembly (duck-typed), in bed coordinates."""
    links = _part_links(asm)
    out = []
    for p in asm.parts:
        for i, q in enumerate(p.prisms):
            holes = [(np.asarray(h.center, float), float(h.r)) for h in q.holes]
            out.append(Body(p.name, links[p.name], i, cl.as_shape(q.profile), holes,
                            float(q.z0), float(q.z1)))
    return out


def moving_bodies(asm: Any) -> list[Body]:
    """The bodies that move with the links: every part but the supports (removed after printing)."""
    support = {p.name for p in asm.parts if sup.is_support(p)}
    return [b for b in bodies_of(asm) if b.part not in support]


@dataclass
class _Rules:
    """Required gaps: designed pairs, contacts, process clearance (see module docstring)."""

    designed: dict  # frozenset(a, b) -> [ClearancePair]
    contacts: set
    clearance: float
    axial: float
    floor_radial: float = 0.0  # the process minimum: no designed gap may be below it
    floor_axial: float = 0.0
    asm: Any = None  # for the support parts' requirements (pipeline.supports)

    @classmethod
    def of(cls, asm: Any, clearance: float | None = None, axial: float | None = None) -> "_Rules":
        designed: dict = {}
        for c in asm.clearance_pairs:
            designed.setdefault(frozenset((c.a, c.b)), []).append(c)
        contacts = {frozenset((c.a, c.b)) for c in asm.contacts}
        clr = float(clearance if clearance is not None else asm.clearance)
        axs = [float(c.axial) for cs in designed.values() for c in cs if c.axial is not None]
        ax = float(axial if axial is not None else (min(axs) if axs else (asm.axial_gap or clr)))
        fr = fa = 0.0
        try:  # process minima from templates/processes.yaml (data, with sources)
            from ..fabrication import load_processes

            proc = load_processes().get(asm.process)
            if proc is not None:
                fr, fa = float(proc.radial_clearance_min), float(proc.axial_clearance_min)
        except Exception:  # noqa: BLE001 - no process data: designed values only
            pass
        return cls(designed, contacts, max(clr, fr), max(ax, fa), fr, fa, asm)

    def kind(self, a: str, b: str) -> str:
        k = frozenset((a, b))
        return "contact" if k in self.contacts else ("designed" if k in self.designed else "other")

    def required(self, a: Body, b: Body, zsep: bool, in_hole: bool, centre=None) -> tuple[float, str]:
        """(required 3D gap, component kind) for a prism pair."""
        k = frozenset((a.part, b.part))
        if k in self.contacts:
            return 0.0, "contact"
        s = sup.support_requirement(self.asm, a.part, b.part, zsep) if self.asm is not None else None
        if s is not None:  # a support: removed after printing, kept apart by the contact gap
            return s
        pairs = self.designed.get(k, [])
        if zsep:
            ax = [float(c.axial) for c in pairs if c.axial is not None]
            return max(min(ax) if ax else self.axial, self.floor_axial), "axial"
        slides = [c for c in pairs if c.kind == "slide"]
        if slides and not in_hole:  # a slider block in its rail: the slide's radial clearance
            return max(min(float(c.radial) for c in slides), self.floor_radial), "radial"
        if in_hole and pairs:
            if centre is not None and len(pairs) > 1:
                d = [np.hypot(*(np.asarray(c.center, float) - centre)) for c in pairs]
                c = pairs[int(np.argmin(d))]
            else:
                c = pairs[0]
            return max(float(c.radial), self.floor_radial), "radial"
        return self.clearance, ("radial" if in_hole else "lateral")


def _scale(bodies: Sequence[Body]) -> float:
    return max([1.0] + [float(np.abs(b.shape.centers).max()) for b in bodies])


def worst_gap(pairs, kind, margin):
    """The pair with the smallest margin among the gaps: designed contacts (an SDM insert seated in
    its pocket, gap 0 by design) are not gaps and are summarised by :func:`contacts_summary`."""
    gaps = [p for p in pairs if kind(p) != "contact"]
    return min(gaps, key=margin) if gaps else None


def contacts_summary(pairs: list[dict]) -> dict:
    """``{pairs, seated, names}`` of the designed-contact pairs (seated: none intersects or fails)."""
    cs = [p for p in pairs if p.get("kind") == "contact"]
    return {"pairs": len(cs), "seated": all(p.get("ok") and not p.get("intersects") for p in cs),
            "names": [f"{p['a']}-{p['b']}" for p in cs]}


def _r(x: float | None, nd: int = 9):
    if x is None:
        return None
    x = float(x)
    return x if not math.isfinite(x) else round(x, nd)

