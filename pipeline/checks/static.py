"""Static check: every pair of parts of the plan in the build pose, every pair of their prisms, exact.

The 3D signed distance of two prisms combines the exact 2D signed distance of their materials
(:mod:`pipeline.clearance`) with the axial one (``hypot`` when both are apart, the positive one
when one is, else the larger of the two negatives).  Requirements from :class:`~.bodies._Rules`.
A negative value means the volumes intersect (their intersection volume is positive)."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

from .. import clearance as cl
from .bodies import TOL, Body, _r, _Rules, _scale, bodies_of, contacts_summary, worst_gap

__all__ = ["PairCheck", "StaticResult", "static_check"]


@dataclass
class PairCheck:
    """Result for one pair of parts: the component (prism pair) with the smallest margin."""

    a: str
    b: str
    kind: str  # designed | contact | other
    min_gap: float
    required: float
    margin: float
    component: str  # radial | axial | lateral | contact
    prisms: tuple[int, int]
    intersects: bool
    ok: bool
    measured: dict = field(default_factory=dict)  # designed pairs: radial / axial measured

    def to_json(self) -> dict:
        return {"a": self.a, "b": self.b, "kind": self.kind, "min_gap": _r(self.min_gap),
                "required": _r(self.required), "margin": _r(self.margin),
                "component": self.component, "prisms": list(self.prisms),
                "intersects": self.intersects, "ok": self.ok,
                **({"measured": {k: _r(v) for k, v in self.measured.items()}} if self.measured else {})}


@dataclass
class StaticResult:
    pairs: list[PairCheck]
    verdict: bool
    worst: PairCheck | None
    seconds: float

    @property
    def failures(self) -> list[PairCheck]:
        return [p for p in self.pairs if not p.ok]

    def to_json(self) -> dict:
        return {"verdict": "pass" if self.verdict else "fail", "pairs_checked": len(self.pairs),
                "worst": self.worst.to_json() if self.worst else None,
                "failures": [p.to_json() for p in self.failures],
                "contacts": contacts_summary([p.to_json() for p in self.pairs]),
                "pairs": [p.to_json() for p in self.pairs], "seconds": round(self.seconds, 4)}


def _prism_pair_value(a: Body, b: Body):
    v, in_hole = cl.body_sd(a.shape, a.shape.centers, a.holes, b.shape, b.shape.centers, b.holes)
    sz = cl.interval_sd(a.z0, a.z1, b.z0, b.z1)
    return float(v), bool(in_hole), sz, float(cl.combine_3d(v, sz))


def static_check(asm: Any, *, clearance: float | None = None, axial: float | None = None,
                 tol: float = TOL) -> StaticResult:
    """Exact static check of an Assembly in its pose (see the module docstring)."""
    t0 = time.perf_counter()
    rules = _Rules.of(asm, clearance, axial)
    bodies = bodies_of(asm)
    tol = tol * _scale(bodies) if tol == TOL else tol
    by_part: dict[str, list[Body]] = {}
    for b in bodies:
        by_part.setdefault(b.part, []).append(b)
    names = list(by_part)
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            best = None
            measured: dict = {}
            for a in by_part[names[i]]:
                for b in by_part[names[j]]:
                    v, in_hole, sz, g = _prism_pair_value(a, b)
                    zsep = sz >= 0
                    centre = a.shape.centers[0] if a.shape.n == 1 else b.shape.centers[0]
                    req, comp = rules.required(a, b, zsep, in_hole and not zsep, centre)
                    if zsep and v >= 0:
                        comp = "axial" if comp != "contact" else comp  # diagonal: 3D gap >= axial
                    if zsep and v < 0 and comp in ("axial",):
                        measured["axial"] = min(measured.get("axial", math.inf), g)
                    if comp == "radial" and not zsep and in_hole:
                        measured["radial"] = min(measured.get("radial", math.inf), g)
                    m = g - req
                    if best is None or m < best[0]:
                        best = (m, g, req, comp, (a.index, b.index))
            m, g, req, comp, idx = best
            inter = g < -tol
            out.append(PairCheck(names[i], names[j], rules.kind(names[i], names[j]), g, req, m,
                                 comp, idx, inter, (m >= -tol) and not inter, measured))
    worst = worst_gap(out, lambda p: p.kind, lambda p: p.margin)
    return StaticResult(out, all(p.ok for p in out), worst, time.perf_counter() - t0)

