"""Proof that it prints and moves: static, swept and mesh clearance checks, branch safety.

What is certified, and how (millimetres, radians internally, degrees in JSON):

* **Static check** (:func:`static_check`): every pair of parts of the plan (``pipeline.parts``), every
  pair of their prisms, exact.  A prism is ``profile - holes`` extruded over ``[z0, z1]``; the 3D
  signed distance of two prisms combines the exact 2D signed distance of their materials
  (:mod:`pipeline.clearance`) with the axial one (``hypot`` when both are apart, the positive one
  when one is, else the larger of the two negatives).  Requirements: designed pin/bore pairs
  (``Assembly.clearance_pairs``) keep their radial clearance in the bore and their axial clearance
  between stacked pieces, and nothing closer; designed contacts (inserts in pockets,
  ``Assembly.contacts``) only must not intersect; every other pair keeps ``Assembly.clearance``
  in plane and the smallest designed axial clearance across layers.  No requirement is below the
  process minimum of ``templates/processes.yaml`` (a joint designed with zero clearance fails).
  A negative value means the volumes intersect (their intersection volume is positive).
* **Swept check** (:func:`swept_check`): parts move rigidly with their links (pins and caps are
  prisms of their owner link; an insert moves with the link of its pocket) through the working
  range of the input, on the build's branch (the dyad signs are held; a toggle or branch point in
  the range is an error, reported).  The range is covered by intervals; at each interval's midpoint
  the gap ``g`` of every pair is exact, and over the whole interval every profile point of a part
  moves, relative to the other part, by at most ``delta`` computed from the kinematics'
  conservative enclosures (:meth:`Linkage.intervals`): per link, ``delta <= |box of a joint seen
  from its midpoint position| + r * |angle range|`` with ``r`` the largest distance from that joint
  to the part's disc centres (a hull of discs moves, as a set, no more than its centres), and for
  two links sharing a joint ``delta <= r * (|dphi_a| + |dphi_b|)`` about it.  The signed distance
  is 1-Lipschitz in such displacements, so ``g - delta`` is a lower bound over the interval.
  Intervals are bisected where the bound is below the requirement and the midpoint gap is not,
  down to ``min_step``.  The result is a certified lower bound of the gap of every pair over the
  whole range (``certified_min_gap``), the minimum sampled gap with its input angle, and the first
  violating configuration in the direction of the motion (bisection between the last clear sample
  and the first violating one).
* **Branch / circuit safety** (:func:`circuit_check`): the build pose's dyad signs are read from the
  pose and reproduced by the solver; the working branch (spec ``branch``) must lie on the same
  circuit, i.e. be reachable from the build pose through toggles only (a Grashof crank-rocker has
  two separate circuits); the working range must lie within the interval reachable on it.
* **Motion-aware layers** (:func:`swept_conflicts`, :func:`swept_columns`,
  :func:`motion_aware_layers`): link outlines swept on one plane; pairs that come within
  clearance anywhere in the motion (or cannot be certified apart) conflict, and links crossing a
  pin/cap disc anywhere in the motion block its column; ``layers.assign_layers`` colours the graph.
* Several inputs (a five-bar): the spec's ``motion.input`` is swept, the other inputs are held at
  the build pose (the certificate covers that path, not the whole 2D workspace).  Mobility 0:
  nothing moves, the static check is the whole proof.
* **Layers and supports**: ``static.as_sliced`` gives each designed axial gap as a slicer's layers
  produce it (:func:`pipeline.layergrid.as_sliced_gaps`); ``supports`` verifies that no bottom face
  is left over air beyond the process's limits with the plan's supports in place
  (:func:`pipeline.supports.support_check`). Supports (parts of kind ``support``) move with no link:
  they are not swept; in the pose they keep the contact gap axially and the clearance in plan.
* **Mesh check** (:func:`mesh_check`): independent confirmation with manifold3d volumes: the
  intersection volume of every pair (boolean ``^``) is zero within ``chord_error * area`` (designed
  contacts) or 1e-6 mm^3 (others), and ``min_gap >= required - 2 chord_error`` for every
  non-contact pair (each of the two meshes lies within the chord error of its exact surface).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ._access import get as _get
from .parts import rigid_fit
from . import clearance as cl
from .errors import CheckError, KinematicsError, PipelineError
from .layergrid import as_sliced_gaps
from . import supports as sup

__all__ = [
    "Body",
    "PairCheck",
    "StaticResult",
    "SweptResult",
    "CircuitResult",
    "MeshResult",
    "bodies_of",
    "static_check",
    "swept_check",
    "circuit_check",
    "motion_range",
    "mesh_check",
    "plan_meshes",
    "swept_conflicts",
    "swept_columns",
    "motion_aware_layers",
    "checks_json",
    "write_checks",
    "run_checks",
    "benchmark",
    "check_assembly",
]

TOL = 1e-9
"""Absolute tolerance (mm) when comparing an exact gap with its requirement (rounding only)."""


# ================================================================================ bodies and rules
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
    for c in _get(asm, "contacts", []) or []:
        a, b = _get(c, "a"), _get(c, "b")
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
        for c in _get(asm, "clearance_pairs", []) or []:
            designed.setdefault(frozenset((_get(c, "a"), _get(c, "b"))), []).append(c)
        contacts = {frozenset((_get(c, "a"), _get(c, "b"))) for c in _get(asm, "contacts", []) or []}
        clr = float(clearance if clearance is not None else _get(asm, "clearance", 0.0) or 0.0)
        axs = [float(_get(c, "axial")) for cs in designed.values() for c in cs
               if _get(c, "axial") is not None]
        ax = float(axial if axial is not None else (min(axs) if axs else
                                                    (_get(asm, "axial_gap", 0.0) or clr)))
        fr = fa = 0.0
        try:  # process minima from templates/processes.yaml (data, with sources)
            from .fabrication import load_processes

            proc = load_processes().get(_get(asm, "process"))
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
            ax = [float(_get(c, "axial")) for c in pairs if _get(c, "axial") is not None]
            return max(min(ax) if ax else self.axial, self.floor_axial), "axial"
        if in_hole and pairs:
            if centre is not None and len(pairs) > 1:
                d = [np.hypot(*(np.asarray(_get(c, "center"), float) - centre)) for c in pairs]
                c = pairs[int(np.argmin(d))]
            else:
                c = pairs[0]
            return max(float(_get(c, "radial")), self.floor_radial), "radial"
        return self.clearance, ("radial" if in_hole else "lateral")


def _scale(bodies: Sequence[Body]) -> float:
    return max([1.0] + [float(np.abs(b.shape.centers).max()) for b in bodies])


# ==================================================================================== static check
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


def _r(x: float | None, nd: int = 9):
    if x is None:
        return None
    x = float(x)
    return x if not math.isfinite(x) else round(x, nd)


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
    support = {p.name for p in asm.parts if sup.is_support(p)}
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if names[i] in support and names[j] in support:
                continue  # supports may touch each other: all of them are removed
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
                    # the smallest margin; on a tie (radial and axial both exactly as designed)
                    # the smaller gap, so min_gap is the pair's closest approach
                    if best is None or m < best[0] - tol or (m <= best[0] + tol and g < best[1]):
                        best = (m, g, req, comp, (a.index, b.index))
            m, g, req, comp, idx = best
            inter = g < -tol
            out.append(PairCheck(names[i], names[j], rules.kind(names[i], names[j]), g, req, m,
                                 comp, idx, inter, (m >= -tol) and not inter, measured))
    worst = min(out, key=lambda p: p.margin) if out else None
    return StaticResult(out, all(p.ok for p in out), worst, time.perf_counter() - t0)


# ================================================================================== kinematic model
class _Kin:
    """The linkage seen from the build pose, in the ground frame."""

    def __init__(self, linkage: Any, pose_bed: Mapping[str, Sequence[float]], input_link: str | None = None):
        self.L = linkage
        if linkage.n_inputs < 1:
            raise CheckError(f"the mechanism has no input (mobility {linkage.mobility}): nothing moves",
                             linkage.n_inputs)
        names = [i.link for i in linkage.inputs]
        if input_link is not None and input_link not in names:
            raise CheckError(f"motion.input {input_link} is not an input of the linkage "
                             f"({', '.join(names)})", input_link)
        self.k = names.index(input_link) if input_link is not None else 0
        g = linkage.ground
        gj = list(linkage.shape[g])
        self.R, self.t = rigid_fit(np.array([linkage.shape[g][j] for j in gj]),
                                 np.array([pose_bed[j] for j in gj], float))
        bed = np.array([pose_bed[j] for j in linkage.joints], float)
        self.pos_b = (bed - self.t) @ self.R  # ground frame
        ang = linkage.link_angles(self.pos_b[None])[0]
        self.theta_vec = np.array([ang[linkage.lidx[i.link]] for i in linkage.inputs], float)
        self.theta_b = float(self.theta_vec[self.k])  # the swept input; the others are held
        self.signs_b = linkage.branch_of(self.pos_b[None])[0]
        self.ref = {l: linkage.jidx[next(iter(linkage.shape[l]))] for l in linkage.link_names}
        self.link_joints = {l: [linkage.jidx[j] for j in linkage.shape[l]] for l in linkage.link_names}

    def check_pose(self, scale: float) -> float:
        """Residual of the solver at the build input and signs against the pose (mm)."""
        if np.any(self.signs_b == 0):
            i = int(np.argmax(self.signs_b == 0))
            d = self.L.dyads[i]
            raise CheckError(f"build pose is at a toggle of the dyad at joint {d.joint} "
                             f"(links {d.link_a}, {d.link_b}): a branch point", [d.link_a, d.link_b])
        sol = self.L.solve(self.full([self.theta_b]), self.signs_b)
        if not sol.ok[0]:
            raise CheckError("build pose does not assemble on its own branch", None)
        res = float(np.abs(sol.pos[0] - self.pos_b).max())
        if res > 1e-6 * scale:
            raise CheckError(f"build pose is not a configuration of the linkage (error {res:.3g} mm)",
                             res)
        return res

    def full(self, t) -> np.ndarray:
        """Inputs (K, m): the swept one at ``t`` (K,), the others held at the build pose."""
        t = np.atleast_1d(np.asarray(t, float))
        th = np.repeat(self.theta_vec[None], len(t), 0)
        th[:, self.k] = t
        return th

    def to_ground(self, bodies: Sequence[Body]) -> list[Body]:
        return [b.moved(self.R.T, -self.R.T @ self.t) for b in bodies]


@dataclass
class _Mover:
    """Precomputed data of one body for the sweep."""

    body: Body
    li: int  # link index in the linkage
    ref: int  # reference joint index
    rad: dict  # joint index -> radius of the body's centres about it (build pose)


def _movers(kin: _Kin, bodies: Sequence[Body]) -> list[_Mover]:
    out = []
    for b in bodies:
        if b.link is None:
            raise CheckError(f"part {b.part} belongs to no link (an insert without a pocket contact)",
                             b.part)
        li = kin.L.lidx[b.link]
        rad = {j: cl.set_radius(b.centres, kin.pos_b[j]) for j in kin.link_joints[b.link]}
        out.append(_Mover(b, li, kin.ref[b.link], rad))
    return out


def _place(kin: _Kin, mv: _Mover, pos: np.ndarray, dang: np.ndarray):
    """Centres (K,n,2) and holes [(K,2), r] of a body at configurations (pos (K,J,2), dang (K,NL))."""
    piv = kin.pos_b[mv.ref]
    tgt = pos[:, mv.ref]
    c = cl.rigid(mv.body.shape.centers, dang[:, mv.li], piv, tgt)
    holes = [(cl.rigid(np.asarray(hc)[None], dang[:, mv.li], piv, tgt)[:, 0], hr)
             for hc, hr in mv.body.holes]
    return c, holes


@dataclass
class _SPair:
    a: int  # mover index
    b: int
    part_a: str
    part_b: str
    required: float  # 3D
    req_xy: float  # in-plane requirement used in the sweep
    component: str
    shared: list  # shared joint indices of the two links
    same_link: bool


# ===================================================================================== motion range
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
    mo = _get(mech, "motion")
    if mo is not None:
        rel = _get(mo, "relative_to")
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
    rng = _get(mo, "range_deg") if mo is not None else None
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


# ===================================================================================== swept check
@dataclass
class SweptResult:
    range_deg: tuple[float, float]
    full: bool
    source: str
    branch: list
    branch_names: list
    pairs: list[dict]
    verdict: bool
    worst: dict | None
    n_samples: int
    n_intervals: int
    step_deg: tuple[float, float]
    events: list
    seconds: float
    static_certified: int

    @property
    def failures(self) -> list[dict]:
        return [p for p in self.pairs if not p["ok"]]

    def to_json(self) -> dict:
        return {"verdict": "pass" if self.verdict else "fail",
                "range_deg": [_r(x, 6) for x in self.range_deg], "full_rotation": self.full,
                "range_source": self.source, "branch": self.branch, "branch_names": self.branch_names,
                "samples": self.n_samples, "intervals": self.n_intervals,
                "resolution_deg": {"min_step": _r(self.step_deg[0], 9),
                                   "max_step": _r(self.step_deg[1], 9)},
                "events": self.events, "worst": self.worst, "failures": self.failures,
                "pairs": self.pairs, "pairs_constant_or_axial": self.static_certified,
                "seconds": round(self.seconds, 4)}


def _farthest(lo, hi, x):
    """Largest distance from points x (K,2) to the corners of boxes [lo, hi] (K,2)."""
    d = np.maximum(np.abs(lo - x), np.abs(hi - x))
    return np.hypot(d[..., 0], d[..., 1])


class _Sweeper:
    """Certified sweep of a set of bodies (ground frame) over an input interval."""

    def __init__(self, kin: _Kin, movers: list[_Mover], pairs: list[_SPair], signs: np.ndarray,
                 tol: float):
        self.kin, self.mv, self.pairs, self.signs, self.tol = kin, movers, pairs, signs, tol
        self.ang_b = kin.L.solve(kin.full([kin.theta_b]), signs).ang[0]
        self.samples = 0

    def _solve(self, theta: np.ndarray):
        sol = self.kin.L.solve(self.kin.full(theta), self.signs)
        if not np.all(sol.ok):
            k = int(np.argmin(sol.ok))
            raise CheckError(f"the linkage does not assemble at input {math.degrees(theta[k]):.4f} deg "
                             "inside the working range (toggle on the branch)", float(theta[k]))
        self.samples += len(theta)
        return sol

    def _gaps(self, sol, which=None):
        dang = sol.ang - self.ang_b[None]
        idx = range(len(self.pairs)) if which is None else which
        need = sorted({i for p in idx for i in (self.pairs[p].a, self.pairs[p].b)})
        placed = {i: _place(self.kin, self.mv[i], sol.pos, dang) for i in need}
        g = np.empty((len(idx), sol.pos.shape[0]))
        for r, p in enumerate(idx):
            sp = self.pairs[p]
            (ca, ha), (cb, hb) = placed[sp.a], placed[sp.b]
            g[r], _ = cl.body_sd(self.mv[sp.a].body.shape, ca, ha, self.mv[sp.b].body.shape, cb, hb)
        return g

    def gaps(self, theta: np.ndarray, which=None) -> np.ndarray:
        """Exact gaps (len(which), K) of the chosen pairs at inputs theta (K,)."""
        return self._gaps(self._solve(np.atleast_1d(theta)), which)

    def onset(self, p: int, a: float, b: float, iters: int = 48) -> float:
        """Bisection for the first input in [a, b] where pair p's gap drops below its requirement,
        given g(a) >= req > g(b)."""
        req = self.pairs[p].req_xy - self.tol
        for _ in range(iters):
            mid = 0.5 * (a + b)
            if self.gaps(np.array([mid]), [p])[0, 0] < req:
                b = mid
            else:
                a = mid
        return b

    def evaluate(self, lo: np.ndarray, hi: np.ndarray):
        """Midpoint gaps g (P,N) and displacement bounds delta (P,N) of intervals [lo, hi]."""
        L = self.kin.L
        m = 0.5 * (lo + hi)
        sol = self._solve(m)
        g = self._gaps(sol)
        enc = L.intervals(self.kin.full(lo), self.kin.full(hi), self.signs)
        # angle excursion per link from the midpoint over the interval
        a = sol.ang
        c = 0.5 * (enc.ang_lo + enc.ang_hi)
        a = a + 2 * np.pi * np.round((c - a) / (2 * np.pi))
        dphi = np.maximum(enc.ang_hi - a, a - enc.ang_lo)
        dphi = np.where((enc.ang_hi - enc.ang_lo) >= 2 * np.pi - 1e-12, np.inf, np.maximum(dphi, 0))
        jbox = _farthest(enc.pos_lo, enc.pos_hi, sol.pos)  # (N, J)
        jbox = np.where(np.isfinite(jbox), jbox, np.inf)
        dbody = []
        for mv in self.mv:
            d = np.full(len(m), np.inf)
            for j, r in mv.rad.items():
                d = np.minimum(d, jbox[:, j] + r * dphi[:, mv.li])
            dbody.append(d)
        delta = np.empty_like(g)
        for p, sp in enumerate(self.pairs):
            A, B = self.mv[sp.a], self.mv[sp.b]
            if sp.same_link:
                delta[p] = 0.0
                continue
            d = dbody[sp.a] + dbody[sp.b]
            for j in sp.shared:
                r = min(A.rad[j], B.rad[j])
                d = np.minimum(d, r * (dphi[:, A.li] + dphi[:, B.li]))
            delta[p] = d
        return m, g, delta

    def run(self, lo: float, hi: float, n0: int, min_step: float, max_rounds: int = 60):
        req = np.array([sp.req_xy for sp in self.pairs])[:, None]
        edges = np.linspace(lo, hi, n0 + 1)
        pend_lo, pend_hi = edges[:-1], edges[1:]
        leaves_lo, leaves_hi, leaves_m, leaves_g, leaves_lb = [], [], [], [], []
        extra = []  # midpoint samples of split intervals (real configurations, not leaves)
        rounds = 0
        while len(pend_lo):
            rounds += 1
            m, g, delta = self.evaluate(pend_lo, pend_hi)
            lb = g - delta
            bad_sample = g < req - self.tol
            uncert = (lb < req - self.tol) & ~bad_sample
            width = pend_hi - pend_lo
            split = np.any(uncert, axis=0) & (width > min_step) & (rounds < max_rounds)
            keep = ~split
            leaves_lo.append(pend_lo[keep]); leaves_hi.append(pend_hi[keep]); leaves_m.append(m[keep])
            leaves_g.append(g[:, keep]); leaves_lb.append(lb[:, keep])
            # also record the midpoint samples of split intervals (real configurations)
            if np.any(split):
                s_lo, s_hi, s_m = pend_lo[split], pend_hi[split], m[split]
                extra.append((s_m, g[:, split]))
                pend_lo = np.concatenate([s_lo, s_m])
                pend_hi = np.concatenate([s_m, s_hi])
            else:
                pend_lo = pend_hi = np.zeros(0)
        order = np.argsort(np.concatenate(leaves_lo))
        LO = np.concatenate(leaves_lo)[order]
        HI = np.concatenate(leaves_hi)[order]
        M = np.concatenate(leaves_m)[order]
        G = np.concatenate(leaves_g, axis=1)[:, order]
        LB = np.concatenate(leaves_lb, axis=1)[:, order]
        SM = np.concatenate([M] + [e[0] for e in extra])
        SG = np.concatenate([G] + [e[1] for e in extra], axis=1)
        so = np.argsort(SM)
        return LO, HI, M, G, LB, SM[so], SG[:, so]


def _swept_pairs(kin: _Kin, movers: list[_Mover], rules: _Rules | None, required: float | None,
                 tol: float, bodies_bed: Sequence[Body], same_z: bool = False):
    """Prism pairs to sweep, and the count of pairs certified for every configuration (axial gaps)."""
    pairs, constant = [], 0
    for i in range(len(movers)):
        for j in range(i + 1, len(movers)):
            A, B = movers[i].body, movers[j].body
            if A.part == B.part:
                continue
            sz = -1.0 if same_z else cl.interval_sd(A.z0, A.z1, B.z0, B.z1)
            zsep = sz >= 0
            if rules is not None:
                a0, b0 = bodies_bed[i], bodies_bed[j]
                v, in_hole = cl.body_sd(a0.shape, a0.shape.centers, a0.holes,
                                        b0.shape, b0.shape.centers, b0.holes)
                centre = a0.shape.centers[0] if a0.shape.n == 1 else b0.shape.centers[0]
                req, comp = rules.required(A, B, zsep, bool(in_hole) and not zsep, centre)
            else:
                req, comp = float(required), ("axial" if zsep else "lateral")
            if zsep:
                if sz >= req - tol:
                    constant += 1
                    continue
                req_xy = math.sqrt(max(req * req - sz * sz, 0.0))
            else:
                req_xy = req
            la, lb = A.link, B.link
            shared = sorted(set(kin.link_joints[la]) & set(kin.link_joints[lb])) if la != lb else []
            pairs.append(_SPair(i, j, A.part, B.part, req, req_xy, comp, shared, la == lb))
    return pairs, constant


def _sweep_bodies(mech: Any, linkage: Any, pose_bed: Mapping[str, Sequence[float]],
                  bodies_bed: list[Body], rules: _Rules | None, required: float | None,
                  branches: Any = None, motion: Any = None, n0: int = 64,
                  min_step: float = 1e-7, same_z: bool = False, tol: float = TOL):
    kin = _Kin(linkage, pose_bed, _get(_get(mech, "motion"), "input"))
    scale = _scale(bodies_bed)
    tol = tol * scale if tol == TOL else tol
    kin.check_pose(scale)
    signs = kin.signs_b if branches is None else linkage._branches(branches)
    if np.any(signs != kin.signs_b):
        raise CheckError(f"the sweep branch {linkage.branch_names(signs)} is not the build pose's "
                         f"branch {linkage.branch_names(kin.signs_b)}", list(map(int, signs)))
    rngd = motion if motion is not None else motion_range(mech, kin, signs)
    bodies = kin.to_ground(bodies_bed)
    movers = _movers(kin, bodies)
    pairs, constant = _swept_pairs(kin, movers, rules, required, tol, bodies_bed, same_z)
    sw = _Sweeper(kin, movers, pairs, signs, tol)
    if not pairs:
        return kin, rngd, pairs, constant, sw, None
    out = sw.run(rngd["lo"], rngd["hi"], n0, min_step)
    return kin, rngd, pairs, constant, sw, out


def swept_check(mech: Any, linkage: Any, asm: Any, *, branches: Any = None,
                motion: Mapping | None = None, n0: int = 64, min_step: float = 1e-7,
                clearance: float | None = None, axial: float | None = None,
                tol: float = TOL) -> SweptResult:
    """Certified clearance of every pair of parts of ``asm`` across the working motion.

    ``mech``: the spec Mechanism (for ``motion``); ``linkage``: its ``Linkage``; ``asm``: the plan
    in the build pose (``asm.joints`` is the pose).  ``motion``: override ``{"lo", "hi"}`` (radians,
    input angle in the ground frame) - default :func:`motion_range`.  Raises CheckError when the
    pose is not a configuration on a branch, or the range is not reachable on it."""
    t0 = time.perf_counter()
    if linkage.n_inputs == 0:  # a structure (mobility 0): nothing moves, the static check covers it
        return SweptResult((0.0, 0.0), False, "no motion (mobility 0)", [], [], [], True, None, 0, 0,
                           (0.0, 0.0), [], time.perf_counter() - t0, 0)
    rules = _Rules.of(asm, clearance, axial)
    bodies_bed = moving_bodies(asm)
    kin, rngd, pairs, constant, sw, out = _sweep_bodies(
        mech, linkage, asm.joints, bodies_bed, rules, None, branches, motion, n0, min_step, tol=tol)
    scale = _scale(bodies_bed)
    tol = tol * scale if tol == TOL else tol
    signs = [int(s) for s in kin.signs_b]
    names = linkage.branch_names(signs)
    if out is None:
        return SweptResult((math.degrees(rngd["lo"]), math.degrees(rngd["hi"])), rngd["full"],
                           rngd["source"], signs, names, [], True, None, 0, 0, (0.0, 0.0),
                           rngd["events"], time.perf_counter() - t0, constant)
    LO, HI, M, G, LB, SM, SG = out
    # per pair of parts: aggregate prism pairs
    agg: dict = {}
    for p, sp in enumerate(pairs):
        key = (sp.part_a, sp.part_b)
        req = sp.req_xy
        k_min = int(np.argmin(SG[p] - req))
        viol = np.nonzero(SG[p] < req - tol)[0]
        onset = None
        if len(viol):
            v = viol[0]
            prev = SM[v - 1] if v > 0 else rngd["lo"]
            if v == 0 and sw.gaps(np.array([prev]), [p])[0, 0] < req - tol:
                onset = prev
            else:
                onset = sw.onset(p, float(prev), float(SM[v]))
        unc = np.nonzero((LB[p] < req - tol) & (G[p] >= req - tol))[0]
        rec = {"a": sp.part_a, "b": sp.part_b, "kind": rules.kind(sp.part_a, sp.part_b),
               "component": sp.component, "prisms": [sw.mv[sp.a].body.index, sw.mv[sp.b].body.index],
               "required": req, "min_gap": float(SG[p, k_min]),
               "at_deg": math.degrees(float(SM[k_min])),
               "certified_min_gap": float(LB[p].min()),
               "margin": float(min(SG[p, k_min], LB[p].min()) - req),
               "first_violation_deg": (math.degrees(float(onset)) if onset is not None else None),
               "uncertified_deg": ([math.degrees(float(LO[unc[0]])), math.degrees(float(HI[unc[0]]))]
                                   if len(unc) else None)}
        rec["ok"] = rec["first_violation_deg"] is None and rec["uncertified_deg"] is None
        cur = agg.get(key)
        if cur is None:
            agg[key] = rec
        else:
            first = [x for x in (cur["first_violation_deg"], rec["first_violation_deg"]) if x is not None]
            base = rec if rec["margin"] < cur["margin"] else cur
            base = dict(base)
            base["first_violation_deg"] = min(first) if first else None
            base["uncertified_deg"] = cur["uncertified_deg"] or rec["uncertified_deg"]
            base["ok"] = cur["ok"] and rec["ok"]
            agg[key] = base
    recs = []
    for r in agg.values():
        recs.append({k: (_r(v) if isinstance(v, float) else v) for k, v in r.items()})
    worst = min(recs, key=lambda r: r["margin"]) if recs else None
    steps = HI - LO
    return SweptResult((math.degrees(rngd["lo"]), math.degrees(rngd["hi"])), rngd["full"],
                       rngd["source"], signs, names, recs, all(r["ok"] for r in recs), worst,
                       sw.samples, len(LO), (math.degrees(steps.min()), math.degrees(steps.max())),
                       rngd["events"], time.perf_counter() - t0, constant)


# ================================================================== motion-aware layer conflicts
def _outline_bodies(mech: Any, positions, fab) -> list[Body]:
    from .parts import link_outlines

    outl = link_outlines(mech, positions, fab)
    return [Body(l, l, 0, cl.as_shape(o), [], 0.0, 1.0) for l, o in outl.items()]


def swept_conflicts(mech: Any, positions: Mapping[str, Sequence[float]], fab: Any, *,
                    linkage: Any = None, branches: Any = None, motion: Mapping | None = None,
                    clearance: float | None = None) -> set[frozenset]:
    """Links that come within ``fab.clearance`` of each other anywhere in the working motion (or
    cannot be certified apart), plus links sharing a joint: same form as
    ``layers.static_conflicts`` (a set of frozenset pairs), to be unioned into the layer graph."""
    from .kinematics import Linkage

    L = linkage or Linkage.from_mechanism(mech)
    req = float(clearance if clearance is not None else fab.clearance)
    out: set[frozenset] = set()
    for j in mech.joint_names:
        ls = [l for l, ln in mech.links.items() if j in ln.joints]
        for a in range(len(ls)):
            for b in range(a + 1, len(ls)):
                out.add(frozenset((ls[a], ls[b])))
    if L.n_inputs == 0:
        from .layers import static_conflicts

        return out | static_conflicts(mech, positions, fab)
    bodies = _outline_bodies(mech, positions, fab)
    keep = [b for b in bodies]
    kin, rngd, pairs, constant, sw, res = _sweep_bodies(
        mech, L, positions, keep, None, req, branches, motion, same_z=True)
    if res is None:
        return out
    LO, HI, M, G, LB, SM, SG = res
    for p, sp in enumerate(pairs):
        pair = frozenset((sp.part_a, sp.part_b))
        if pair in out:
            continue
        if LB[p].min() < req - 1e-9 * _scale(bodies):
            out.add(pair)
    return out


def swept_columns(mech: Any, positions: Mapping[str, Sequence[float]], fab: Any, *,
                  linkage: Any = None, branches: Any = None, motion: Mapping | None = None):
    """Motion-aware ``layers.column_constraints``: the links not at a joint that come within
    clearance of its pin/cap disc anywhere in the motion (the disc moves with its joint)."""
    from .kinematics import Linkage
    from .layers import Column, column_constraints

    L = linkage or Linkage.from_mechanism(mech)
    cols = column_constraints(mech, positions, fab)
    if L.n_inputs == 0:
        return cols
    bodies = _outline_bodies(mech, positions, fab)
    out = []
    for c in cols:
        f = fab.joints[c.joint].feature
        r = max(f.cap_r if getattr(f, "head", True) else 0.0, f.outer_r)
        owner = sorted(c.links)[0]
        disc = Body(f"__column_{c.joint}", owner, 0,
                    cl.as_shape((np.asarray(positions[c.joint], float)[None], np.array([r]))),
                    [], 0.0, 1.0)
        others = [b for b in bodies if b.link not in c.links]
        if not others:
            out.append(c)
            continue
        _, _, pairs, _, _, res = _sweep_bodies(mech, L, positions, [disc] + others, None,
                                               fab.clearance, branches, motion, same_z=True)
        block = set(c.blockers)
        if res is not None:
            LB = res[4]
            for p, sp in enumerate(pairs):
                if sp.part_a == disc.part and LB[p].min() < fab.clearance - 1e-9 * _scale(bodies):
                    block.add(sp.part_b)
        out.append(Column(c.joint, c.links, frozenset(block), c.above))
    return out


def motion_aware_layers(mech: Any, positions: Mapping[str, Sequence[float]], fab: Any, *,
                        linkage: Any = None, branches: Any = None,
                        motion: Mapping | None = None) -> dict[str, int]:
    """Layers for the build pose that stay clear through the whole working motion: the conflict
    graph of ``layers.static_conflicts`` plus :func:`swept_conflicts`, the pin/cap columns of
    :func:`swept_columns`, coloured with as few layers as possible by ``layers.assign_layers``
    (fixed layers honoured; FabricationError when it cannot be done within the process height)."""
    from .kinematics import Linkage
    from .layers import assign_layers, max_layers_for_height, static_conflicts

    L = linkage or Linkage.from_mechanism(mech)
    conf = static_conflicts(mech, positions, fab) | swept_conflicts(
        mech, positions, fab, linkage=L, branches=branches, motion=motion)
    cols = swept_columns(mech, positions, fab, linkage=L, branches=branches, motion=motion)
    links = list(mech.links)
    g = getattr(mech, "ground", None)
    if g in links:
        links.remove(g)
        links.insert(0, g)
    fixed = fab.layers if isinstance(getattr(fab, "layers", None), dict) else None
    file = str(getattr(mech, "source", None) or getattr(mech, "name", "<spec>"))
    return assign_layers(links, conf, fixed, max_layers_for_height(fab), columns=cols, file=file,
                         score=sup.support_score(mech, positions, fab))  # least support on ties


# ===================================================================================== mesh check
@dataclass
class MeshResult:
    pairs: list[dict]
    verdict: bool
    chord_error: float
    seconds: float
    statuses: dict

    def to_json(self) -> dict:
        return {"verdict": "pass" if self.verdict else "fail", "chord_error": self.chord_error,
                "pairs": self.pairs, "statuses": self.statuses, "seconds": round(self.seconds, 4)}


def _as_manifold(obj: Any):
    import manifold3d as m3

    if isinstance(obj, m3.Manifold):
        return obj
    if hasattr(obj, "vertices") and hasattr(obj, "faces"):  # trimesh
        obj = (obj.vertices, obj.faces)
    verts, faces = obj
    v = np.ascontiguousarray(np.asarray(verts, dtype=np.float64))
    f = np.ascontiguousarray(np.asarray(faces, dtype=np.uint32))
    # merge duplicated vertices (per-face tessellations), as manifold needs shared vertices
    key = np.round(v / 1e-9).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    v = np.ascontiguousarray(v[first])
    f = np.ascontiguousarray(inv.reshape(-1)[f].astype(np.uint32))
    return m3.Manifold(m3.Mesh64(vert_properties=v, tri_verts=f))


def mesh_check(meshes: Mapping[str, Any], chord_error: float, required: float | Mapping,
               contacts: Iterable = (), *, search: float | None = None) -> MeshResult:
    """Independent mesh confirmation with manifold3d volumes and gaps (see module docstring).

    ``required``: one gap for every pair, or ``{frozenset((a, b)): gap}`` with ``"default"``;
    ``contacts``: pairs exempt from the gap (not from intersection)."""
    t0 = time.perf_counter()
    man = {k: _as_manifold(v) for k, v in meshes.items()}
    statuses = {k: str(m.status()) for k, m in man.items()}
    bad = [k for k, m in man.items() if m.is_empty() or "NoError" not in str(m.status())]
    cset = {frozenset(c) if isinstance(c, (tuple, list, frozenset, set))
            else frozenset((_get(c, "a"), _get(c, "b"))) for c in contacts}
    names = list(man)
    out = []
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            a, b = names[i], names[j]
            key = frozenset((a, b))
            if isinstance(required, Mapping):
                req = float(required.get(key, required.get("default", 0.0)))
            else:
                req = float(required)
            contact = key in cset
            inter = man[a] ^ man[b]
            vol = 0.0 if inter.is_empty() else float(inter.volume())
            if contact:
                vol_tol = chord_error * min(man[a].surface_area(), man[b].surface_area())
            else:
                vol_tol = 1e-6
            sl = search if search is not None else max(1.0, 4 * req)
            gap = float(man[a].min_gap(man[b], sl)) if vol <= vol_tol else 0.0
            need = 0.0 if contact else req - 2 * chord_error
            ok = vol <= vol_tol and (contact or gap >= need - 1e-9)
            out.append({"a": a, "b": b, "contact": contact, "intersection_volume": _r(vol),
                        "volume_tolerance": _r(vol_tol), "min_gap": _r(gap),
                        "required": _r(req), "accept_gap": _r(need), "ok": bool(ok)})
    verdict = not bad and all(p["ok"] for p in out)
    return MeshResult(out, verdict, float(chord_error), time.perf_counter() - t0, statuses)


def _polygon(shape: cl.Shape, chord: float) -> np.ndarray:
    """CCW polygon inscribed in a hull of discs, chord error <= ``chord`` on every arc."""
    pts = []
    for c, r in zip(shape.centers, shape.radii):
        n = max(8, int(math.ceil(math.pi / math.acos(max(-1.0, 1.0 - chord / r)))))
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        pts.append(c + r * np.stack([np.cos(t), np.sin(t)], -1))
    pts = np.vstack(pts)
    if shape.n == 1:
        return pts
    from scipy.spatial import ConvexHull

    return pts[ConvexHull(pts).vertices]


def plan_meshes(asm: Any, chord_error: float) -> dict:
    """Meshes of the plan's parts with manifold3d (extruded polygons, inscribed within
    ``chord_error``): an independent path from the plan to meshes, used by tests and as a fallback."""
    import manifold3d as m3

    out = {}
    for p in asm.parts:
        solids = []
        for q in p.prisms:
            shape = cl.as_shape(q.profile)
            cs = m3.CrossSection([_polygon(shape, chord_error)])
            for h in q.holes:
                hs = cl.as_shape(h)
                cs = cs - m3.CrossSection([_polygon(hs, chord_error)])
            solids.append(m3.Manifold.extrude(cs, float(q.z1 - q.z0)).translate((0, 0, float(q.z0))))
        out[p.name] = m3.Manifold.batch_boolean(solids, m3.OpType.Add) if len(solids) > 1 else solids[0]
    return out


# ===================================================================================== checks.json
def check_assembly(mech: Any, linkage: Any, asm: Any, *, meshes: Mapping | None = None,
                   working_branch: Any = "spec", n0: int = 64) -> dict:
    """Static, circuit and swept checks (and mesh checks when ``meshes`` are given): one dict."""
    st = static_check(asm)
    wb = _get(mech, "branch") if working_branch == "spec" else working_branch
    try:
        circ = (circuit_check(linkage, asm.joints, wb, _get(_get(mech, "motion"), "input"))
                if linkage.n_inputs else CircuitResult(True, [], [], [], [], None, [[]],
                                                       "no motion (mobility 0)"))
        circ_js = circ.to_json()
    except CheckError as e:
        circ, circ_js = None, {"ok": False, "message": str(e)}
    try:
        sw = swept_check(mech, linkage, asm, n0=n0)
        sw_js = sw.to_json()
    except CheckError as e:
        sw, sw_js = None, {"verdict": "fail", "error": str(e)}
    out = {"units": "mm", "angles": "deg", "static": st.to_json(), "circuit": circ_js, "swept": sw_js}
    out["static"]["as_sliced"] = as_sliced_gaps(asm)  # axial gaps as the slicer's layers give them
    out["supports"] = sup.support_check(asm)  # nothing over air, with the plan's supports
    ok = st.verdict and circ is not None and circ.ok and sw is not None and sw.verdict
    ok = ok and all(g["ok"] for g in out["static"]["as_sliced"])
    ok = ok and (out["supports"] is None or out["supports"]["ok"])
    if meshes is not None:
        rules = _Rules.of(asm)
        req = {"default": min(rules.clearance, rules.axial)}
        for key, cs in rules.designed.items():
            req[key] = min(min(float(_get(c, "radial")), float(_get(c, "axial") or _get(c, "radial")))
                           for c in cs)
        req.update(sup.support_mesh_requirements(asm))
        ms = mesh_check(meshes, float(asm.chord_error), req,
                        list(_get(asm, "contacts", []) or []) + sup.support_contacts(asm))
        out["mesh"] = ms.to_json()
        ok = ok and ms.verdict
    out["verdict"] = "pass" if ok else "fail"
    fails = [f"{p['a']}-{p['b']}" for p in out["static"]["failures"]]
    if sw is not None:
        fails += [f"{p['a']}-{p['b']} (swept)" for p in sw.failures]
    fails += [f"{g['a']}-{g['b']} (as sliced)" for g in out["static"]["as_sliced"] if not g["ok"]]
    fails += [f"{f['part']} (over air)" for f in (out["supports"] or {}).get("faces", []) if not f["ok"]]
    out["offending_pairs"] = sorted(set(fails))
    return out


def checks_json(result: Mapping) -> str:
    return json.dumps(result, indent=1, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))


def write_checks(out_dir: str | Path, result: Mapping) -> Path:
    path = Path(out_dir) / "checks.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(checks_json(result))
    tmp.replace(path)
    return path


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise PipelineError(f"{path}: cannot read ({e})", str(path)) from e


def _load_meshes(out_dir: Path, names: Sequence[str]) -> dict | None:
    import trimesh

    meshes = {}
    for n in names:
        f = out_dir / "parts" / f"{n}.stl"
        if not f.exists():
            return None
        m = trimesh.load_mesh(f, process=False)
        meshes[n] = (np.asarray(m.vertices, float), np.asarray(m.faces))
    return meshes


class RunResult(dict):
    @property
    def verdict(self) -> str:
        return self["verdict"]

    @property
    def text(self) -> str:
        lines = [f"checks: {self['verdict']}"]
        st = self.get("static", {})
        if st.get("worst"):
            w = st["worst"]
            lines.append(f"  static: {st['pairs_checked']} pairs, worst {w['a']}-{w['b']} gap "
                         f"{w['min_gap']:.4f} mm (required {w['required']:.4f}, {w['component']})")
        sw = self.get("swept", {})
        if sw.get("worst"):
            w = sw["worst"]
            lines.append(f"  swept {sw['range_deg']} deg: worst {w['a']}-{w['b']} gap "
                         f"{w['min_gap']:.4f} mm at {w['at_deg']:.3f} deg (certified >= "
                         f"{w['certified_min_gap']:.4f})")
        elif sw.get("error"):
            lines.append(f"  swept: {sw['error']}")
        if self.get("circuit", {}).get("message"):
            lines.append(f"  circuit: {self['circuit']['message']}")
        if self.get("mesh"):
            lines.append(f"  mesh: {self['mesh']['verdict']}")
        if self.get("offending_pairs"):
            lines.append("  offending pairs: " + ", ".join(self["offending_pairs"]))
        return "\n".join(lines)


def run_checks(out_dir: str | Path, *, meshes: bool = True, write: bool = True) -> RunResult:
    """Re-run every check on a built output directory.

    Reads ``pose.json`` (the joints in bed coordinates, the spec path) and ``manifest.json``; the
    plan from ``plan.json`` when the build wrote one (``Assembly.to_json``), else rebuilt from the
    spec with the layers recorded in the pose/manifest; the meshes from ``parts/<part>.stl``.
    Writes ``checks.json`` and returns its content."""
    from .kinematics import Linkage
    from .parts import Assembly
    from .spec import load_spec

    d = Path(out_dir)
    if not d.is_dir():
        raise PipelineError(f"{d}: not a directory", str(d))
    manifest = _read_json(d / "manifest.json") if (d / "manifest.json").exists() else {}
    pose = _read_json(d / "pose.json") if (d / "pose.json").exists() else {}
    spec_path = (manifest.get("spec") or manifest.get("spec_path") or pose.get("spec")
                 or pose.get("spec_path") or pose.get("source"))
    if isinstance(spec_path, dict):
        spec_path = spec_path.get("path")
    name = manifest.get("name") or pose.get("mechanism") or d.name
    cands = [Path(spec_path)] if spec_path else []
    if spec_path and not Path(spec_path).is_absolute():
        cands.append(d / spec_path)
    cands += [Path("models") / f"{name}.yaml", d.resolve().parent.parent / "models" / f"{name}.yaml"]
    sp = next((c for c in cands if c.is_file()), None)
    if sp is None:
        raise PipelineError(f"{d}: cannot find the spec (manifest.json/pose.json name none; tried "
                         f"{', '.join(map(str, cands))})", str(d))
    mech = load_spec(sp)
    want = manifest.get("spec_hash") or pose.get("spec_hash")
    if want and getattr(mech, "spec_hash", want) != want:
        raise PipelineError(f"{sp}: spec changed since the build (sha256 {mech.spec_hash[:12]}..., "
                         f"the build recorded {str(want)[:12]}...)", str(sp))
    L = Linkage.from_mechanism(mech)
    if (d / "plan.json").exists():
        asm = Assembly.from_json(_read_json(d / "plan.json"))
    else:
        from .fabrication import resolve
        from .parts import plan_parts

        joints = pose.get("joints") or pose.get("pose", {}).get("joints")
        if not joints:
            raise PipelineError(f"{d}: pose.json has no joints", str(d))
        layers = manifest.get("layers") or pose.get("layers")
        fab = resolve(mech)
        if not layers:  # not recorded: the motion-aware assignment the build makes
            layers = motion_aware_layers(mech, joints, fab, linkage=L)
        asm = plan_parts(mech, {k: tuple(v) for k, v in joints.items()}, layers, fab)
    ms = _load_meshes(d, [p.name for p in asm.parts]) if meshes else None
    res = RunResult(check_assembly(mech, L, asm, meshes=ms))
    res["source"] = {"dir": str(d), "spec": str(sp), "plan": "plan.json" if (d / "plan.json").exists()
                     else "rebuilt from spec", "meshes": "parts/*.stl" if ms else None}
    if write:
        write_checks(d, res)
    return res


# ====================================================================================== benchmark
def benchmark(models_dir: str | Path | None = None, names: Sequence[str] = ("fourbar", "watt"),
              repeat: int = 3) -> dict:
    """Timings (best of ``repeat``, seconds) of the static check and the certified sweep for the
    named models, each in a pose at input 1 rad centred on the bed with motion-aware layers (for
    ``make bench``; targets: static < 0.5 s, four-bar sweep < 1 s, six-bar sweep < 3 s)."""
    from .fabrication import resolve
    from .kinematics import Linkage
    from .parts import plan_parts
    from .spec import load_spec

    root = Path(models_dir) if models_dir else Path(__file__).resolve().parent.parent / "models"
    out = {}
    for name in names:
        mech = load_spec(root / f"{name}.yaml")
        L = Linkage.from_mechanism(mech)
        fab = resolve(mech)
        signs = L.branch_signs_for(mech.branch) if L.n_dyads else np.zeros(0, int)
        signs = np.where(signs == 0, 1, signs)
        sol = L.solve(np.full((1, L.n_inputs), 1.0), signs)
        c = 0.5 * (sol.pos[0].min(0) + sol.pos[0].max(0))
        P = L.positions_dict(L.place(sol.pos, 0.0, np.asarray(mech.bed) / 2 - c)[0])
        t0 = time.perf_counter()
        lay = motion_aware_layers(mech, P, fab, linkage=L)
        t_layers = time.perf_counter() - t0
        asm = plan_parts(mech, P, lay, fab)

        def best(fn):
            ts, r = [], None
            for _ in range(repeat):
                t = time.perf_counter()
                r = fn()
                ts.append(time.perf_counter() - t)
            return min(ts), r

        ts, st = best(lambda: static_check(asm))
        tw, sw = best(lambda: swept_check(mech, L, asm))
        out[name] = {"static_s": round(ts, 4), "swept_s": round(tw, 4),
                     "motion_aware_layers_s": round(t_layers, 4), "samples": sw.n_samples,
                     "verdict": "pass" if (st.verdict and sw.verdict) else "fail"}
    return out


def swept_gap_curve(mech: Any, asm: Any, sw: Mapping | None = None, n: int = 721) -> dict | None:
    """Minimum gap against input angle at ``n`` angles over the swept range (for plots): the exact 2D
    gaps of every swept pair of parts, with the pair-wise curves and the required clearances."""
    from .kinematics import Linkage

    L = Linkage.from_mechanism(mech)
    if L.n_inputs != 1:
        return None
    bodies_bed = moving_bodies(asm)
    rules = _Rules.of(asm)
    kin = _Kin(L, asm.joints)
    scale = _scale(bodies_bed)
    tol = TOL * scale
    signs = kin.signs_b
    if sw and sw.get("range_deg"):
        lo, hi = (math.radians(float(v)) for v in sw["range_deg"])
    else:
        rng = motion_range(mech, L, kin.theta_b, signs)
        lo, hi = float(rng["lo"]), float(rng["hi"])
    movers = _movers(kin, kin.to_ground(bodies_bed))
    pairs, _ = _swept_pairs(kin, movers, rules, None, tol, bodies_bed)
    if not pairs:
        return None
    sw_ = _Sweeper(kin, movers, pairs, signs, tol)
    theta = np.linspace(lo, hi, n)
    G = sw_.gaps(theta)  # (P, n) per prism pair
    per: dict = {}
    for p, sp in enumerate(pairs):
        key = f"{sp.part_a}-{sp.part_b}"
        g = G[p] - sp.req_xy  # margin of this prism pair
        if key not in per:
            per[key] = {"gap": G[p].copy(), "margin": g.copy(), "required": sp.req_xy}
        else:
            better = g < per[key]["margin"]
            per[key]["gap"] = np.where(better, G[p], per[key]["gap"])
            per[key]["margin"] = np.minimum(per[key]["margin"], g)
    allg = np.min([v["gap"] for v in per.values()], axis=0)
    reqs = sorted({round(float(v["required"]), 9) for v in per.values()})
    b = math.degrees(kin.theta_b)
    lo_d, hi_d = math.degrees(lo), math.degrees(hi)
    b = lo_d + (b - lo_d) % 360.0 if hi_d - lo_d >= 360 - 1e-9 else b
    return {"angle_deg": np.degrees(theta), "min_gap": allg, "required": reqs[0] if len(reqs) == 1 else reqs,
            "pairs": per, "source": f"recomputed from the plan at {n} angles (exact 2D gaps)",
            "build_deg": b}


