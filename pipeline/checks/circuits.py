"""Branch / circuit safety and the working range of the motion.

:func:`circuit_check`: the build pose's dyad signs are read from the pose and reproduced by the
solver; the working branch (spec ``branch``) must lie on the same circuit, i.e. be reachable from
the build pose through toggles only (a Grashof crank-rocker has two separate circuits).
:func:`motion_range`: the working range (spec ``motion.range_deg``, else a full rotation if
possible, else the reachable interval) must lie within the interval reachable on that circuit."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import CheckError, KinematicsError
from .bodies import _r
from .kinematic import _Kin

__all__ = ["CircuitResult", "circuit_check", "motion_range"]


@dataclass
class CircuitResult:
    ok: bool
    build_signs: list
    build_branch: list
    working_signs: list
    working_branch: list
    grashof: str | None
    circuit: list  # sign vectors reachable from the build pose through toggles
    message: str

    def to_json(self) -> dict:
        return dict(self.__dict__)


def _reach(kin: "_Kin", signs, theta):
    try:
        return kin.L.reachable_interval(signs, kin.k, kin.full([theta])[0])
    except KinematicsError:
        return None


def circuit_check(linkage: Any, pose_bed: Mapping[str, Sequence[float]],
                  working_branch: Any = None, input_link: str | None = None) -> CircuitResult:
    """Is the working branch on the build pose's circuit? (see the module docstring).  With
    several inputs the circuit is followed along ``input_link`` (others held)."""
    L = linkage
    if L.n_dyads == 0:
        return CircuitResult(True, [], [], [], [], None, [[]], "no closed loop: one circuit")
    kin = _Kin(linkage, pose_bed, input_link)
    kin.check_pose(max(1.0, float(np.abs(kin.pos_b).max())))
    sb = [int(s) for s in kin.signs_b]
    gk = L.grashof().kind if L.grashof() is not None else None
    want = L.branch_signs_for(working_branch) if working_branch is not None else np.zeros(L.n_dyads, int)
    # the circuit: states (signs) reachable from the build through toggles
    seen = {tuple(sb)}
    queue = [(tuple(sb), kin.theta_b)]
    while queue:
        signs, th = queue.pop()
        ri = _reach(kin, np.array(signs), th)
        if ri is None or ri.full:
            continue
        for ev in ri.events:
            if ev.kind not in ("toggle", "branch-point"):
                continue
            i = [d.joint for d in L.dyads].index(ev.joint)
            new = list(signs)
            new[i] = -new[i]
            new = tuple(new)
            if new in seen:
                continue
            te = float(ev.theta[kin.k])
            # re-enter on the other branch just inside the toggle
            for eps in (1e-9, 1e-7, 1e-5, 1e-3):
                inside = te - eps if te >= th else te + eps
                if L.solve(kin.full([inside]), np.array(new)).ok[0]:
                    seen.add(new)
                    queue.append((new, inside))
                    break
    match = [s for s in seen if all(w == 0 or w == x for w, x in zip(want, s))]
    ok = bool(match)
    names_b = L.branch_names(sb)
    wnames = [("any" if w == 0 else n) for w, n in zip(want, L.branch_names(np.where(want == 0, 1, want)))]
    if ok:
        msg = "the working branch is on the build pose's circuit"
    else:
        msg = (f"build pose is on the {'/'.join(names_b)} circuit, the working branch "
               f"{'/'.join(wnames)} is on another one ({gk or 'separate circuits'}): the mechanism "
               "cannot reach its working poses without disassembly")
    return CircuitResult(ok, sb, names_b, [int(w) for w in want], wnames, gk,
                         [list(s) for s in sorted(seen)], msg)


def motion_range(mech: Any, kin: "_Kin", signs: np.ndarray) -> dict:
    """Working range of the swept input on the build circuit (other inputs held at the build pose):
    the spec's ``motion.range_deg`` (checked to be reachable without a toggle), else a full rotation
    if possible, else the reachable interval."""
    L = kin.L
    theta_b = kin.theta_b
    mo = mech.motion
    if mo is not None:
        rel = mo.relative_to
        if rel is not None and rel != L.ground:
            raise CheckError(f"motion.relative_to {rel}: only the ground link is supported", rel)
    ri = _reach(kin, signs, theta_b)
    if ri is None:
        raise CheckError("build pose does not assemble on its branch", None)
    events = []
    for e in ri.events:
        ev = {"kind": e.kind, "joint": e.joint, "links": list(e.links),
              "theta_deg": _r(math.degrees(float(e.theta[kin.k])), 6)}
        if ev not in events:
            events.append(ev)
    rng = mo.range_deg if mo is not None else None
    if rng is not None:
        lo, hi = math.radians(rng[0]), math.radians(rng[1])
        if ri.full:
            return {"lo": lo, "hi": hi, "full": hi - lo >= 2 * math.pi - 1e-12, "source": "spec",
                    "reachable": "full", "events": events}
        # shift by 2 pi k into the reachable interval
        k = math.ceil((ri.lo - lo) / (2 * math.pi) - 1e-12)
        ok = lo + 2 * math.pi * k >= ri.lo - 1e-9 and hi + 2 * math.pi * k <= ri.hi + 1e-9
        if not ok:
            where = ", ".join(f"{e['kind']} at joint {e['joint']} ({e['theta_deg']} deg)" for e in events)
            raise CheckError(
                f"working range [{rng[0]:g}, {rng[1]:g}] deg is not reachable on the build circuit "
                f"(reachable [{math.degrees(ri.lo):.3f}, {math.degrees(ri.hi):.3f}] deg; {where})",
                events)
        return {"lo": lo + 2 * math.pi * k, "hi": hi + 2 * math.pi * k, "full": False,
                "source": "spec", "reachable": [ri.lo, ri.hi], "events": events}
    if ri.full:
        return {"lo": -math.pi, "hi": math.pi, "full": True, "source": "full rotation",
                "reachable": "full", "events": []}
    return {"lo": float(ri.lo), "hi": float(ri.hi), "full": False, "source": "reachable interval",
            "reachable": [ri.lo, ri.hi], "events": events}

