"""Planar kinematics of revolute-jointed linkages: mobility, dyad decomposition, solve, intervals.

Conventions (all documented values, millimetres and radians):

* Every link is a rigid body given by its joints' local coordinates (``shape``). A link's *frame
  angle* ``phi`` places it as ``world(j) = R(phi) @ shape[j] + t``. The ground link is placed in its
  own local frame (``phi = 0, t = 0``): the *ground frame* is the ground link's shape coordinates.
  ``link_angles`` recovers ``phi`` from the first two joints of each link's shape.
* Inputs: the frame angle of an input link, measured in the ground frame (``Input.ref_link`` is
  always the ground link). For a crank pivoted on the ground this is the usual crank angle.
* Dyad branch sign: a dyad places joint ``C`` from ``P`` (on ``link_a``) and ``Q`` (on ``link_b``);
  ``s = +1`` when ``C`` lies to the left of the directed line ``P -> Q`` (``cross(Q-P, C-P) > 0``).
  ``link_a`` is the one of the two links that comes first in the spec's link order.
* Four-bar branch names (Norton's convention, *Design of Machinery*, ch. 4, position analysis:
  the minus root of the tangent half-angle solution for the rocker is "open"): with ``A`` the
  input (crank) pivot, ``B`` the crank-coupler joint, ``C`` the coupler-rocker joint and ``D`` the
  rocker pivot, the branch is **open** when ``cross(D - B, C - B) > 0`` (``C`` to the left of the
  directed line ``B -> D``) and **crossed** otherwise. Drawn with ``A -> D`` along +x and the crank
  pointing up (+90 deg), the open assembly is the convex quadrilateral with ``C`` above the ground.
  This label is constant along a circuit (it changes only at a toggle, where ``B, C, D`` are
  collinear); a purely visual "links do not cross" label is not (it flips when the crank passes
  the ground line). The label is chiral: a mirrored mechanism gets the other name.
* Closure tolerance at toggles: ``eps = max(tol, 1e-12 * max(d, a, b, 1))`` (``Linkage.tol``).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, NamedTuple, Sequence

import numpy as np

from ._access import get as _get
from .errors import KinematicsError

__all__ = [
    "Linkage",
    "angle_jacobian_intervals",
    "cos_range",
    "sin_range",
    "Input",
    "Dyad",
    "Rigid",
    "Solution",
    "IntervalSolution",
    "GrashofInfo",
    "FourBar",
    "SweepEvent",
    "SweepResult",
    "ReachableInterval",
    "Run",
    "Circuit",
    "arc_box",
    "grubler",
]

TWO_PI = 2.0 * math.pi


# ----------------------------------------------------------------------------------------------
# steps and results
# ----------------------------------------------------------------------------------------------
class Input(NamedTuple):
    """Free input: frame angle of ``link`` (pivoted at the placed joint ``pivot``), in ``ref_link``'s
    frame, which is always the ground frame."""

    link: str
    pivot: str
    ref_link: str
    kind: str = "input"


class Dyad(NamedTuple):
    """RRR dyad: joint ``joint`` of ``link_a`` (placed at ``p``) and ``link_b`` (placed at ``q``).

    ``sign_name`` names the branch ``s = +1`` ("open"/"crossed" for a four-bar, else
    ``"<joint>:left"``: the joint to the left of ``p -> q``)."""

    joint: str
    link_a: str
    p: str
    link_b: str
    q: str
    sign_name: str
    kind: str = "dyad"


class Rigid(NamedTuple):
    """Place the remaining ``joints`` of ``link`` (whose frame angle is known) from ``base`` joints
    already placed on it."""

    link: str
    base: tuple
    joints: tuple
    kind: str = "rigid"


@dataclass(frozen=True)
class Solution:
    """Result of :meth:`Linkage.solve`. ``pos`` is NaN where ``ok`` is False.

    ``margin`` is the smallest ``|sin|`` of the dyads' transmission angles (1 with no dyad);
    ``dyad_margin`` per dyad; ``closure`` per dyad the normalised distance to a toggle
    ``min(d - |a-b|, a+b - d) / max(a, b)`` (negative: does not close; NaN: not reached);
    ``ang`` the links' frame angles."""

    pos: np.ndarray
    ok: np.ndarray
    margin: np.ndarray
    dyad_margin: np.ndarray
    closure: np.ndarray
    ang: np.ndarray


@dataclass(frozen=True)
class IntervalSolution:
    """Conservative enclosure over a box of inputs (see :meth:`Linkage.intervals`).

    ``status``: 0 no configuration in the box closes (enclosures then meaningless), 1 every one
    closes, 2 unknown. Angle intervals are unwrapped (``lo <= hi``); a width >= 2 pi means unknown."""

    pos_lo: np.ndarray
    pos_hi: np.ndarray
    ang_lo: np.ndarray
    ang_hi: np.ndarray
    status: np.ndarray


class FourBar(NamedTuple):
    """Roles of a four-bar: links and the joints A (crank pivot), B, C, D (rocker pivot)."""

    ground: str
    crank: str
    coupler: str
    rocker: str
    A: str
    B: str
    C: str
    D: str
    lengths: dict  # link -> loop length


@dataclass(frozen=True)
class GrashofInfo:
    """Grashof classification of a four-bar: ``s + l <= p + q``.

    ``kind``: "crank-rocker", "double-crank", "double-rocker" (Grashof, coupler shortest),
    "triple-rocker" (non-Grashof) or "change-point" (``s + l == p + q``, relative 1e-9).
    ``cranks``: the links that rotate fully relative to the ground."""

    s: float
    l: float
    p: float
    q: float
    grashof: bool
    change_point: bool
    kind: str
    shortest: str
    longest: str
    cranks: tuple


@dataclass(frozen=True)
class SweepEvent:
    """A toggle / branch point met by :meth:`Linkage.sweep` between samples ``index`` and
    ``index + 1`` at fraction ``t`` (``theta`` there). ``kind``: "toggle" (the dyad stops closing:
    the input cannot go on, the motion would have to reverse or switch branch), "branch-point"
    (the dyad touches a toggle and closes again: both branches meet), "not-assembled" (the path
    starts outside the workspace)."""

    kind: str
    index: int
    t: float
    theta: np.ndarray
    joint: str
    links: tuple


@dataclass(frozen=True)
class SweepResult:
    """Continuation along a path: solutions with the branch held fixed, ``reached`` (True up to
    the first toggle/branch point), the events met."""

    pos: np.ndarray
    ok: np.ndarray
    margin: np.ndarray
    reached: np.ndarray
    events: list


@dataclass(frozen=True)
class ReachableInterval:
    """Input interval ``[lo, hi]`` (unwrapped, ``lo <= start <= hi``) reachable from ``start``
    without disassembly: one input, the whole circuit through the start pose; several inputs,
    the fixed-sign interval with the other inputs held. ``full``: the input rotates fully (then
    ``lo = start - pi``, ``hi = start + pi``). ``events``: the toggles / branch points met."""

    lo: float
    hi: float
    full: bool
    events: list = field(default_factory=list)


@dataclass
class Run:
    """A maximal input interval [lo, hi] (unwrapped, lo in [-pi, pi)) where the sign vector
    ``signs`` closes; ``ends``: (kind, theta, dyad index) of its toggles and branch points."""

    signs: tuple
    lo: float
    hi: float
    full: bool
    ends: list

    def contains(self, t: float, tol: float = 0.0) -> bool:
        if self.full:
            return True
        k = math.floor((t - self.lo + tol) / TWO_PI)
        t = t - k * TWO_PI
        return self.lo - tol <= t <= self.hi + tol


@dataclass(frozen=True)
class Circuit:
    """A circuit of a one-input mechanism: its runs, the input arc it covers (``lo..hi``
    unwrapped, or ``full``), and its toggles / branch points as events."""

    runs: list
    lo: float
    hi: float
    full: bool
    ends: list


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------
def grubler(n_links: int, joint_degrees: Iterable[int]) -> int:
    """Grubler mobility ``3 (n - 1) - 2 sum (k - 1)`` for revolute joints joining k links."""
    return 3 * (n_links - 1) - 2 * sum(max(k - 1, 0) for k in joint_degrees)


def _contains_angle(lo, hi, c):
    """True where some ``c + 2 pi k`` lies in ``[lo, hi]`` (slightly generous: conservative)."""
    k = np.ceil((lo - c) / TWO_PI - 1e-12)
    return c + TWO_PI * k <= hi + 1e-12


def arc_box(r, lo, hi):
    """Exact axis-aligned bounding box of the arc ``r (cos t, sin t)``, ``t in [lo, hi]``.

    Arrays broadcast; returns ``(bmin (...,2), bmax (...,2))``."""
    r = np.asarray(r, float)
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    c0, s0, c1, s1 = np.cos(lo), np.sin(lo), np.cos(hi), np.sin(hi)
    xmax = np.where(_contains_angle(lo, hi, 0.0), 1.0, np.maximum(c0, c1))
    xmin = np.where(_contains_angle(lo, hi, math.pi), -1.0, np.minimum(c0, c1))
    ymax = np.where(_contains_angle(lo, hi, 0.5 * math.pi), 1.0, np.maximum(s0, s1))
    ymin = np.where(_contains_angle(lo, hi, -0.5 * math.pi), -1.0, np.minimum(s0, s1))
    full = (hi - lo) >= TWO_PI
    xmax = np.where(full, 1.0, xmax)
    ymax = np.where(full, 1.0, ymax)
    xmin = np.where(full, -1.0, xmin)
    ymin = np.where(full, -1.0, ymin)
    bmin = np.stack([xmin, ymin], -1) * r[..., None]
    bmax = np.stack([xmax, ymax], -1) * r[..., None]
    return bmin, bmax


def _rot(phi, v):
    """Rotate local vector(s) v (2,) by angles phi (K,) -> (K, 2)."""
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]], -1)


def _box_norm_range(lo, hi):
    """Exact min / max of |x| over the boxes [lo, hi] (K, 2)."""
    near = np.clip(0.0, lo, hi)
    far = np.maximum(np.abs(lo), np.abs(hi))
    return np.hypot(near[..., 0], near[..., 1]), np.hypot(far[..., 0], far[..., 1])


def _box_angle_range(lo, hi):
    """Exact range of the direction angle over boxes excluding the origin; (-pi, pi) elsewhere."""
    excl = (lo[..., 0] > 0) | (hi[..., 0] < 0) | (lo[..., 1] > 0) | (hi[..., 1] < 0)
    cen = 0.5 * (lo + hi)
    c = np.arctan2(cen[..., 1], cen[..., 0])
    xs = np.stack([lo[..., 0], hi[..., 0], lo[..., 0], hi[..., 0]], -1)
    ys = np.stack([lo[..., 1], lo[..., 1], hi[..., 1], hi[..., 1]], -1)
    rel = np.arctan2(ys, xs) - c[..., None]
    rel = (rel + math.pi) % TWO_PI - math.pi
    alo = c + rel.min(-1)
    ahi = c + rel.max(-1)
    alo = np.where(excl, alo, -math.pi)
    ahi = np.where(excl, ahi, math.pi)
    return alo, ahi, excl


def _cos_law_range(a, b, dlo, dhi):
    """Range of f(d) = (a^2 + d^2 - b^2) / (2 a d) over d in [dlo, dhi] (extremes at the ends or
    at d^2 = a^2 - b^2); f(0) is +-inf (0 when a == b)."""
    k = a * a - b * b

    def f(d):
        with np.errstate(divide="ignore", invalid="ignore"):
            v = (k + d * d) / (2.0 * a * d)
        v0 = np.inf if k > 0 else (-np.inf if k < 0 else 0.0)
        return np.where(d > 0, v, v0)

    f_lo, f_hi = f(dlo), f(dhi)
    fmin = np.minimum(f_lo, f_hi)
    fmax = np.maximum(f_lo, f_hi)
    if k > 0:
        ds = math.sqrt(k)
        inside = (dlo < ds) & (ds < dhi)
        fmin = np.where(inside, np.minimum(fmin, ds / a), fmin)
    return fmin, fmax


def _merge_arcs(arcs):
    """Merge arcs (lo, hi) on the circle (lo normalised to [-pi, pi)); returns sorted arcs,
    possibly with hi beyond pi (wrapping)."""
    if not arcs:
        return []
    norm = []
    for lo, hi in arcs:
        k = math.floor((lo + math.pi) / TWO_PI)
        norm.append((lo - k * TWO_PI, hi - k * TWO_PI))
    norm.sort()
    merged = [list(norm[0])]
    for lo, hi in norm[1:]:
        if lo <= merged[-1][1] + 1e-6:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    # wrap: an arc reaching past pi may cover the first ones
    while len(merged) > 1 and merged[-1][1] - TWO_PI >= merged[0][0] - 1e-6:
        first = merged.pop(0)
        merged[-1][1] = max(merged[-1][1], first[1] + TWO_PI)
    if len(merged) == 1 and merged[0][1] - merged[0][0] >= TWO_PI - 1e-6:
        merged[0][1] = merged[0][0] + TWO_PI
    return [tuple(m) for m in merged]


def _wrap(a):
    return (np.asarray(a) + math.pi) % TWO_PI - math.pi


# ----------------------------------------------------------------------------------------------
# the linkage
# ----------------------------------------------------------------------------------------------
class Linkage:
    """A planar linkage of rigid links joined by revolute joints, decomposed into solve steps.

    Parameters
    ----------
    links: ``{link: {joint: (x, y)}}`` local coordinates of each link's joints.
    ground: name of the ground link.
    joint_order: order of ``self.joints`` (default: first appearance in ``links``).
    prefer_inputs: links to try first as inputs (e.g. the spec's ``motion.input``).
    tol: absolute closure tolerance at toggles (see module docstring).
    check_closure: scan the inputs for at least one closing configuration (raises otherwise).
    """

    def __init__(
        self,
        links: Mapping[str, Mapping[str, Sequence[float]]],
        ground: str,
        *,
        joint_order: Sequence[str] | None = None,
        prefer_inputs: Sequence[str] = (),
        tol: float = 1e-12,
        check_closure: bool = True,
    ):
        if ground not in links:
            raise KinematicsError(f"ground link {ground!r} is not one of the links", [ground])
        self.ground = ground
        self.tol = float(tol)
        self.link_names: list[str] = list(links)
        self.shape: dict[str, dict[str, np.ndarray]] = {}
        for name, sh in links.items():
            if not sh:
                raise KinematicsError(f"link {name} has no joints", [name])
            self.shape[name] = {j: np.asarray(xy, float).reshape(2) for j, xy in sh.items()}
        seen: list[str] = []
        for name in self.link_names:
            for j in self.shape[name]:
                if j not in seen:
                    seen.append(j)
        if joint_order is not None:
            order = [j for j in joint_order if j in seen]
            order += [j for j in seen if j not in order]
            seen = order
        self.joints: list[str] = seen
        self.jidx = {j: i for i, j in enumerate(self.joints)}
        self.lidx = {l: i for i, l in enumerate(self.link_names)}
        self.joint_links: dict[str, list[str]] = {j: [] for j in self.joints}
        for name in self.link_names:
            for j in self.shape[name]:
                self.joint_links[j].append(name)
        self.scale = max(
            [1.0]
            + [float(np.abs(v).max()) for sh in self.shape.values() for v in sh.values()]
            + [self._span(l) for l in self.link_names]
        )
        self._validate_links()
        self._check_connected()
        self.mobility = grubler(len(self.link_names), [len(v) for v in self.joint_links.values()])
        if self.mobility <= 0 and len(self.link_names) > 1:
            raise KinematicsError(
                f"over-constrained (Grubler mobility {self.mobility}): links "
                + ", ".join(self.link_names),
                self.link_names,
            )
        self.mobility = max(self.mobility, 0)
        self.steps: list = self._decompose(list(prefer_inputs))
        self.inputs: list[Input] = [s for s in self.steps if s.kind == "input"]
        self.dyads: list[Dyad] = [s for s in self.steps if s.kind == "dyad"]
        self.fourbar: FourBar | None = self._find_fourbar()
        if self.fourbar is not None:
            self._name_fourbar_dyad()
        self._compile()
        self.closing_branches: list[np.ndarray] = self.branch_combinations()
        if check_closure:
            self._check_closure()

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def from_mechanism(cls, mech: Any, **kw) -> "Linkage":
        """Build from a spec ``Mechanism`` (duck-typed: ``links[name].shape``, ``ground``, optional
        ``joint_names`` and ``motion.input``)."""
        links = {name: dict(_get(ls, "shape")) for name, ls in _get(mech, "links").items()}
        kw.setdefault("joint_order", _get(mech, "joint_names"))
        inp = _get(_get(mech, "motion"), "input")
        if inp is not None and "prefer_inputs" not in kw:
            kw["prefer_inputs"] = [inp]
        return cls(links, _get(mech, "ground"), **kw)

    def _span(self, link):
        pts = list(self.shape[link].values())
        return max([0.0] + [float(np.linalg.norm(p - q)) for p in pts for q in pts])

    def _validate_links(self):
        for name, sh in self.shape.items():
            if name != self.ground and len(sh) < 2:
                raise KinematicsError(
                    f"link {name} has fewer than two joints (a moving link needs two)", [name]
                )
            pts = list(sh.items())
            for (j1, p1), (j2, p2) in itertools.combinations(pts, 2):
                if np.linalg.norm(p1 - p2) <= 1e-9 * self.scale:
                    raise KinematicsError(
                        f"link {name}: joints {j1} and {j2} coincide", [name]
                    )

    def _check_connected(self):
        reached = {self.ground}
        frontier = [self.ground]
        while frontier:
            l = frontier.pop()
            for j in self.shape[l]:
                for m in self.joint_links[j]:
                    if m not in reached:
                        reached.add(m)
                        frontier.append(m)
        lost = [l for l in self.link_names if l not in reached]
        if lost:
            raise KinematicsError(
                f"disconnected: links {', '.join(lost)} are not connected to the ground link "
                f"{self.ground}",
                lost,
            )

    def _decompose(self, prefer: list[str]):
        M = self.mobility
        gset = set(self.shape[self.ground])
        moving = [l for l in self.link_names if l != self.ground]
        if M == 0:
            ok, steps, _ = self._try_inputs(())
            if ok:
                return steps
        pivoted = {l for l in moving if gset & set(self.shape[l])}
        combos = sorted(
            itertools.combinations(moving, M),
            key=lambda c: (
                sum(l not in prefer for l in c) if prefer else 0,
                sum(l not in pivoted for l in c),
                [self.lidx[l] for l in c],
            ),
        )
        best: set = set()
        for combo in combos:
            ok, steps, placed = self._try_inputs(combo)
            if ok:
                return steps
            if len(placed) > len(best):
                best = placed
        left = [l for l in self.link_names if l not in best]
        raise KinematicsError(
            f"not solvable by dyads with {M} input(s) (Grubler mobility {M}; an over-constrained "
            f"part or a higher-order loop): links {', '.join(left)} cannot be placed",
            left,
        )

    def _try_inputs(self, combo):
        """DFS over step orders for the input set ``combo``; returns (ok, steps, best placed)."""
        failed: set = set()
        best = [frozenset()]

        def placed_joints(placed):
            return {j for l in placed for j in self.shape[l]}

        def rec(placed: frozenset, remaining: frozenset, steps: list):
            if len(placed) > len(best[0]):
                best[0] = placed
            if len(placed) == len(self.link_names):
                return steps if not remaining else None
            key = (placed, remaining)
            if key in failed:
                return None
            pj = placed_joints(placed)
            unplaced = [l for l in self.link_names if l not in placed]
            on = {l: [j for j in self.shape[l] if j in pj] for l in unplaced}
            options = []
            # dyads
            for ia, A in enumerate(unplaced):
                if A in remaining or len(on[A]) != 1:
                    continue
                for B in unplaced[ia + 1:]:
                    if B in remaining or len(on[B]) != 1:
                        continue
                    P, Q = on[A][0], on[B][0]
                    if P == Q:
                        continue
                    for C in self.shape[A]:
                        if C in self.shape[B] and C not in pj:
                            options.append(("dyad", A, P, B, Q, C))
            for L in unplaced:
                if L in remaining and len(on[L]) == 1:
                    options.append(("input", L, on[L][0]))
            for opt in options:
                if opt[0] == "dyad":
                    _, A, P, B, Q, C = opt
                    new = [
                        Dyad(C, A, P, B, Q, f"{C}:left"),
                        Rigid(A, (P, C), tuple(j for j in self.shape[A] if j not in (P, C))),
                        Rigid(B, (Q, C), tuple(j for j in self.shape[B] if j not in (Q, C))),
                    ]
                    r = rec(placed | {A, B}, remaining, steps + new)
                else:
                    _, L, P = opt
                    new = [
                        Input(L, P, self.ground),
                        Rigid(L, (P,), tuple(j for j in self.shape[L] if j != P)),
                    ]
                    r = rec(placed | {L}, remaining - {L}, steps + new)
                if r is not None:
                    return r
            failed.add(key)
            return None

        steps = rec(frozenset([self.ground]), frozenset(combo), [])
        return steps is not None, steps, set(best[0])

    def _find_fourbar(self):
        if len(self.link_names) != 4 or len(self.inputs) != 1 or len(self.dyads) != 1:
            return None
        inp, dy = self.inputs[0], self.dyads[0]
        g = set(self.shape[self.ground])
        if inp.pivot not in g:
            return None
        crank = inp.link
        # B: the crank's joint used by the dyad
        if dy.p in self.shape[crank] and dy.q in g:
            coupler, B, rocker, D = dy.link_a, dy.p, dy.link_b, dy.q
        elif dy.q in self.shape[crank] and dy.p in g:
            coupler, B, rocker, D = dy.link_b, dy.q, dy.link_a, dy.p
        else:
            return None
        A, C = inp.pivot, dy.joint
        if A == D:
            return None
        sh = self.shape
        lengths = {
            self.ground: float(np.linalg.norm(sh[self.ground][D] - sh[self.ground][A])),
            crank: float(np.linalg.norm(sh[crank][B] - sh[crank][A])),
            coupler: float(np.linalg.norm(sh[coupler][C] - sh[coupler][B])),
            rocker: float(np.linalg.norm(sh[rocker][C] - sh[rocker][D])),
        }
        return FourBar(self.ground, crank, coupler, rocker, A, B, C, D, lengths)

    def _name_fourbar_dyad(self):
        fb = self.fourbar
        dy = self.dyads[0]
        # open <=> cross(D - B, C - B) > 0; the dyad sign is cross(Q - P, C - P)
        plus_is_open = dy.p == fb.B
        name = "open" if plus_is_open else "crossed"
        new = dy._replace(sign_name=name)
        self.steps = [new if s is dy else s for s in self.steps]
        self.dyads = [new]

    def _compile(self):
        """Numeric data per step."""
        self._c = []
        for st in self.steps:
            if st.kind == "input":
                self._c.append(("input", self.lidx[st.link], self.inputs.index(st)))
            elif st.kind == "dyad":
                sa, sb = self.shape[st.link_a], self.shape[st.link_b]
                va = sa[st.joint] - sa[st.p]
                vb = sb[st.joint] - sb[st.q]
                self._c.append(
                    (
                        "dyad",
                        self.dyads.index(st),
                        self.jidx[st.p],
                        self.jidx[st.q],
                        self.jidx[st.joint],
                        float(np.hypot(*va)),
                        float(np.hypot(*vb)),
                        self.lidx[st.link_a],
                        self.lidx[st.link_b],
                        float(math.atan2(va[1], va[0])),
                        float(math.atan2(vb[1], vb[0])),
                    )
                )
            else:
                sh = self.shape[st.link]
                targets = []
                for j in st.joints:
                    srcs = []
                    for b in st.base:
                        v = sh[j] - sh[b]
                        srcs.append((self.jidx[b], v, float(np.hypot(*v)), float(math.atan2(v[1], v[0]))))
                    targets.append((self.jidx[j], srcs))
                self._c.append(("rigid", self.lidx[st.link], targets))
        # reference pair for link_angles: first two joints of each shape
        self._ref = []
        for l in self.link_names:
            js = list(self.shape[l])
            if len(js) >= 2:
                v = self.shape[l][js[1]] - self.shape[l][js[0]]
                self._ref.append((self.jidx[js[0]], self.jidx[js[1]], math.atan2(v[1], v[0])))
            else:
                self._ref.append(None)

    # -- basic properties --------------------------------------------------------------------
    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def n_dyads(self) -> int:
        return len(self.dyads)

    def dyad_lengths(self, i: int):
        c = [x for x in self._c if x[0] == "dyad"][i]
        return c[5], c[6]

    def branch_combinations(self, spec_branch: Any = None) -> list[np.ndarray]:
        """All sign vectors compatible with ``spec_branch`` (None: all 2^n_dyads)."""
        fixed = self.branch_signs_for(spec_branch) if spec_branch is not None else None
        out = []
        for signs in itertools.product((1, -1), repeat=self.n_dyads):
            s = np.array(signs, int)
            if fixed is not None and np.any((fixed != 0) & (fixed != s)):
                continue
            out.append(s)
        return out

    def _theta(self, theta):
        th = np.asarray(theta, float)
        if th.ndim == 1 and self.n_inputs != 1 and th.shape[0] == self.n_inputs:
            th = th[None, :]
        if th.ndim == 1 and self.n_inputs == 1:
            th = th[:, None]
        if th.ndim == 0 and self.n_inputs == 1:
            th = th.reshape(1, 1)
        if th.ndim != 2 or th.shape[-1] != self.n_inputs:
            raise KinematicsError(
                f"theta of shape {th.shape}: need (K, {self.n_inputs}), the mechanism has "
                f"{self.n_inputs} input(s)",
                [i.link for i in self.inputs],
            )
        return th

    def _branches(self, branches):
        if branches is None:
            return np.ones(self.n_dyads, int)
        b = np.asarray(branches)
        if b.dtype.kind in "US" or b.dtype == object:
            b = self.branch_signs_for(branches if not isinstance(branches, np.ndarray) else branches.tolist())
        b = np.asarray(b, float).reshape(-1)
        if b.shape[0] != self.n_dyads or np.any(np.abs(b) != 1):
            raise KinematicsError(
                f"branches must be {self.n_dyads} signs of +-1, got {b.tolist()}",
                [d.link_a for d in self.dyads] + [d.link_b for d in self.dyads],
            )
        return b

    # -- solve -------------------------------------------------------------------------------
    def solve(self, theta, branches=None) -> Solution:
        """Joint positions (K, J, 2) in the ground frame (order ``self.joints``) for inputs
        theta (K, m) and dyad signs ``branches`` (n_dyads,) of +-1 (default all +1; "open" /
        "crossed" accepted for a four-bar). Rows where a dyad does not close (within eps) have
        ``ok`` False and NaN positions."""
        th = self._theta(theta)
        br = self._branches(branches)
        K = th.shape[0]
        J, NL, ND = len(self.joints), len(self.link_names), self.n_dyads
        pos = np.full((K, J, 2), np.nan)
        ang = np.full((K, NL), np.nan)
        ang[:, self.lidx[self.ground]] = 0.0
        for j, xy in self.shape[self.ground].items():
            pos[:, self.jidx[j]] = xy
        ok = np.ones(K, bool)
        dmargin = np.ones((K, ND))
        closure = np.full((K, ND), np.nan)
        for c in self._c:
            if c[0] == "input":
                ang[:, c[1]] = th[:, c[2]]
            elif c[0] == "dyad":
                _, i, jp, jq, jc, a, b, la, lb, al_a, al_b = c
                P, Q = pos[:, jp], pos[:, jq]
                D = Q - P
                d = np.hypot(D[:, 0], D[:, 1])
                eps = np.maximum(self.tol, 1e-12 * np.maximum(np.maximum(d, max(a, b)), 1.0))
                lo_d, hi_d = abs(a - b), a + b
                with np.errstate(invalid="ignore"):
                    closes = (d >= lo_d - eps) & (d <= hi_d + eps) & (d > 0)
                    closure[:, i] = np.minimum(d - lo_d, hi_d - d) / max(a, b)
                dd = np.where(closes, d, 1.0)
                u = D / dd[:, None]
                x = (a * a - b * b + dd * dd) / (2.0 * dd)
                h2 = np.maximum(a * a - x * x, 0.0)
                h = np.sqrt(h2)
                nrm = np.stack([-u[:, 1], u[:, 0]], -1)
                C = P + x[:, None] * u + (br[i] * h)[:, None] * nrm
                C[~closes] = np.nan
                pos[:, jc] = C
                with np.errstate(invalid="ignore"):
                    dmargin[:, i] = np.where(closes, dd * h / (a * b), 0.0)
                CP, CQ = C - P, C - Q
                ang[:, la] = np.arctan2(CP[:, 1], CP[:, 0]) - al_a
                ang[:, lb] = np.arctan2(CQ[:, 1], CQ[:, 0]) - al_b
                ok &= closes
            else:
                _, l, targets = c
                phi = ang[:, l]
                for jt, srcs in targets:
                    jb, v, _, _ = srcs[0]
                    pos[:, jt] = pos[:, jb] + _rot(phi, v)
        pos[~ok] = np.nan
        ang = _wrap(ang)
        ang[~ok] = np.nan
        margin = dmargin.min(1) if ND else np.ones(K)
        return Solution(pos, ok, margin, dmargin, closure, ang)

    @staticmethod
    def place(pos, psi, offset) -> np.ndarray:
        """Rotate ground-frame positions (K, J, 2) by psi (K,) about the origin, then translate."""
        pos = np.asarray(pos, float)
        psi = np.broadcast_to(np.asarray(psi, float), pos.shape[:1])
        off = np.broadcast_to(np.asarray(offset, float), pos.shape[:1] + (2,))
        c, s = np.cos(psi)[:, None], np.sin(psi)[:, None]
        x, y = pos[..., 0], pos[..., 1]
        return np.stack([c * x - s * y, s * x + c * y], -1) + off[:, None, :]

    def link_angles(self, pos) -> np.ndarray:
        """Frame angle (K, n_links) of each link, wrapped to [-pi, pi): angle of p[j1] - p[j0]
        minus that of the shape (first two joints); 0 for a one-joint ground."""
        pos = np.asarray(pos, float)
        out = np.zeros(pos.shape[:1] + (len(self.link_names),))
        for i, ref in enumerate(self._ref):
            if ref is None:
                continue
            j0, j1, a0 = ref
            v = pos[:, j1] - pos[:, j0]
            out[:, i] = np.arctan2(v[:, 1], v[:, 0]) - a0
        return _wrap(out)

    def positions_dict(self, pos_row) -> dict:
        """One pose (J, 2) -> {joint: (x, y)}."""
        return {j: (float(pos_row[i, 0]), float(pos_row[i, 1])) for i, j in enumerate(self.joints)}

    def pose_array(self, pose: Mapping[str, Sequence[float]]) -> np.ndarray:
        """{joint: (x, y)} -> (1, J, 2) (every joint required)."""
        missing = [j for j in self.joints if j not in pose]
        if missing:
            raise KinematicsError(f"pose lacks joints {', '.join(missing)}", [])
        return np.array([[pose[j] for j in self.joints]], float)

    # -- intervals ---------------------------------------------------------------------------
    def intervals(self, theta_lo, theta_hi, branches=None) -> IntervalSolution:
        """Conservative enclosure of joint positions and link angles over input boxes.

        For every theta in [theta_lo, theta_hi] (K, m) that closes, the solved positions lie in
        [pos_lo, pos_hi] and each link's frame angle (mod 2 pi) in [ang_lo, ang_hi]; widths shrink
        linearly with the input box away from toggles (near one, like the square root).

        Axis-aligned joint boxes are propagated in the ground frame, step by step:
        input: the link's angle interval is the input's; rigid: each joint box is a placed joint's
        box plus the exact bounding box of the arc swept by the local vector over the link's angle
        interval (intersected over the placed joints of the link); dyad: with D = box(Q) - box(P),
        d in [min |D|, max |D|] (exact), the direction of Q - P over D (exact when D excludes the
        origin, else unknown), gamma = acos((a^2 + d^2 - b^2) / (2 a d)) over d (extremes at the
        ends or at d^2 = a^2 - b^2) and beta likewise; link A's angle = angle(Q-P) + s gamma - its
        shape angle, link B's = angle(P-Q) - s beta - its shape angle, and C's box the
        intersection of box(P) + a arc(angle A) and box(Q) + b arc(angle B). Status per dyad:
        0 if d's interval misses [|a-b| - eps, a+b + eps], 1 if it lies strictly inside
        (|a-b|, a+b). Outputs are padded by 1e-10 * scale (positions) and 1e-12 rad (angles)
        to absorb rounding; acos arguments by 1e-14."""
        tlo = self._theta(theta_lo)
        thi = self._theta(theta_hi)
        if tlo.shape != thi.shape or np.any(tlo > thi):
            raise KinematicsError(
                "intervals: theta_lo and theta_hi must have one shape with theta_lo <= theta_hi",
                [i.link for i in self.inputs],
            )
        br = self._branches(branches)
        K = tlo.shape[0]
        J, NL = len(self.joints), len(self.link_names)
        pad = 1e-10 * self.scale
        plo = np.full((K, J, 2), -np.inf)
        phi_ = np.full((K, J, 2), np.inf)
        alo = np.full((K, NL), -math.pi)
        ahi = np.full((K, NL), math.pi)
        gi = self.lidx[self.ground]
        alo[:, gi] = 0.0
        ahi[:, gi] = 0.0
        for j, xy in self.shape[self.ground].items():
            plo[:, self.jidx[j]] = xy
            phi_[:, self.jidx[j]] = xy
        status = np.ones(K, int)
        for c in self._c:
            if c[0] == "input":
                alo[:, c[1]] = tlo[:, c[2]]
                ahi[:, c[1]] = thi[:, c[2]]
            elif c[0] == "dyad":
                _, i, jp, jq, jc, a, b, la, lb, al_a, al_b = c
                s = br[i]
                Dlo = plo[:, jq] - phi_[:, jp]
                Dhi = phi_[:, jq] - plo[:, jp]
                dl, dh = _box_norm_range(Dlo, Dhi)
                dl = dl * (1 - 1e-15)
                dh = dh * (1 + 1e-15)
                eps = np.maximum(self.tol, 1e-12 * np.maximum(np.maximum(dh, max(a, b)), 1.0))
                lo_d, hi_d = abs(a - b), a + b
                none = (dl > hi_d + eps) | (dh < lo_d - eps)
                allc = (dl > lo_d) & (dh < hi_d) & (dl > 0)
                # d range restricted to where closure is possible (solve clamps inside eps)
                dlc = np.clip(dl, lo_d, hi_d)
                dhc = np.clip(dh, lo_d, hi_d)
                th_lo, th_hi, _ = _box_angle_range(Dlo, Dhi)
                fa_lo, fa_hi = _cos_law_range(a, b, dlc, dhc)
                fb_lo, fb_hi = _cos_law_range(b, a, dlc, dhc)
                widen = 1e-14
                g_lo = np.arccos(np.clip(fa_hi + widen, -1, 1))
                g_hi = np.arccos(np.clip(fa_lo - widen, -1, 1))
                b_lo = np.arccos(np.clip(fb_hi + widen, -1, 1))
                b_hi = np.arccos(np.clip(fb_lo - widen, -1, 1))
                if s > 0:
                    IA = (th_lo + g_lo, th_hi + g_hi)
                    IB = (th_lo + math.pi - b_hi, th_hi + math.pi - b_lo)
                else:
                    IA = (th_lo - g_hi, th_hi - g_lo)
                    IB = (th_lo + math.pi + b_lo, th_hi + math.pi + b_hi)
                IA = (IA[0] - 1e-12, IA[1] + 1e-12)
                IB = (IB[0] - 1e-12, IB[1] + 1e-12)
                amin, amax = arc_box(np.full(K, a), *IA)
                bmin, bmax = arc_box(np.full(K, b), *IB)
                clo = np.maximum(plo[:, jp] + amin, plo[:, jq] + bmin) - pad
                chi = np.minimum(phi_[:, jp] + amax, phi_[:, jq] + bmax) + pad
                empty = np.any(clo > chi, -1)
                none |= empty
                chi = np.where(empty[:, None], clo, chi)
                plo[:, jc], phi_[:, jc] = clo, chi
                alo[:, la], ahi[:, la] = IA[0] - al_a, IA[1] - al_a
                alo[:, lb], ahi[:, lb] = IB[0] - al_b, IB[1] - al_b
                st = np.where(none, 0, np.where(allc, 1, 2))
                status = np.where((status == 0) | (st == 0), 0, np.maximum(status, st))
            else:
                _, l, targets = c
                for jt, srcs in targets:
                    lo_acc = np.full((K, 2), -np.inf)
                    hi_acc = np.full((K, 2), np.inf)
                    for jb, _, r, al in srcs:
                        bmin, bmax = arc_box(np.full(K, r), alo[:, l] + al - 1e-12, ahi[:, l] + al + 1e-12)
                        lo_acc = np.maximum(lo_acc, plo[:, jb] + bmin)
                        hi_acc = np.minimum(hi_acc, phi_[:, jb] + bmax)
                    hi_acc = np.maximum(hi_acc, lo_acc)
                    plo[:, jt], phi_[:, jt] = lo_acc - pad, hi_acc + pad
        return IntervalSolution(plo, phi_, alo, ahi, status)

    # -- branches ----------------------------------------------------------------------------
    def branch_of(self, pos) -> np.ndarray:
        """Dyad signs (K, n_dyads) of poses (K, J, 2): +1 when the dyad joint is to the left of
        P -> Q, -1 to the right, 0 exactly at a toggle."""
        pos = np.asarray(pos, float)
        if pos.ndim == 2:
            pos = pos[None]
        out = np.zeros((pos.shape[0], self.n_dyads), int)
        for i, d in enumerate(self.dyads):
            P, Q, C = pos[:, self.jidx[d.p]], pos[:, self.jidx[d.q]], pos[:, self.jidx[d.joint]]
            u, v = Q - P, C - P
            out[:, i] = np.sign(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]).astype(int)
        return out

    def branch_names(self, signs) -> list[str]:
        """Names of a sign vector: "open"/"crossed" for a four-bar, else "<joint>:left|right"."""
        signs = np.asarray(signs).reshape(-1)
        out = []
        for d, s in zip(self.dyads, signs):
            if self.fourbar is not None:
                plus = d.sign_name
                other = "crossed" if plus == "open" else "open"
                out.append(plus if s > 0 else other)
            else:
                out.append(f"{d.joint}:{'left' if s > 0 else 'right'}")
        return out

    def branch_report(self, pos_row) -> dict:
        """{joint: {sign, name, links, p, q}} of one pose (J, 2), for the JSON pose."""
        signs = self.branch_of(np.asarray(pos_row)[None])[0]
        names = self.branch_names(signs)
        return {
            d.joint: {"sign": int(s), "name": n, "links": [d.link_a, d.link_b], "p": d.p, "q": d.q}
            for d, s, n in zip(self.dyads, signs, names)
        }

    def branch_signs_for(self, spec_branch: Any) -> np.ndarray:
        """Sign vector (n_dyads,) for a spec ``branch:``: "open"/"crossed" (four-bars), or
        {joint: +-1} (0 = free for dyads not named), or a sequence of signs."""
        links = [l for d in self.dyads for l in (d.link_a, d.link_b)]
        if spec_branch is None:
            return np.zeros(self.n_dyads, int)
        if isinstance(spec_branch, str):
            if spec_branch not in ("open", "crossed"):
                raise KinematicsError(
                    f"branch {spec_branch!r}: must be 'open', 'crossed' or a sign per dyad joint",
                    links,
                )
            if self.fourbar is None:
                raise KinematicsError(
                    f"branch {spec_branch!r} is only defined for a four-bar; give a sign per dyad "
                    f"joint ({', '.join(d.joint for d in self.dyads) or 'none'})",
                    links,
                )
            d = self.dyads[0]
            return np.array([1 if d.sign_name == spec_branch else -1], int)
        if isinstance(spec_branch, Mapping):
            out = np.zeros(self.n_dyads, int)
            names = {d.joint: i for i, d in enumerate(self.dyads)}
            for j, s in spec_branch.items():
                if j not in names:
                    raise KinematicsError(
                        f"branch: {j} is not a dyad joint (dyad joints: "
                        f"{', '.join(names) or 'none'})",
                        self.joint_links.get(j, []),
                    )
                if s not in (1, -1):
                    raise KinematicsError(f"branch: {j}: sign must be +1 or -1, got {s!r}", links)
                out[names[j]] = int(s)
            return out
        b = np.asarray(spec_branch, int).reshape(-1)
        if b.shape[0] != self.n_dyads or np.any(np.abs(b) != 1):
            raise KinematicsError(f"branch: need {self.n_dyads} signs of +-1", links)
        return b

    # -- Grashof -----------------------------------------------------------------------------
    def grashof(self) -> GrashofInfo | None:
        """Grashof classification of a four-bar (None for other mechanisms)."""
        fb = self.fourbar
        if fb is None:
            return None
        L = fb.lengths
        order = sorted(L, key=lambda k: L[k])
        s, l = L[order[0]], L[order[-1]]
        p, q = L[order[1]], L[order[2]]
        tot = s + l - (p + q)
        change = abs(tot) <= 1e-9 * max(l, 1.0)
        gra = tot <= 1e-9 * max(l, 1.0)
        short = order[0]
        if change:
            kind = "change-point"
            cranks = ()
        elif not gra:
            kind = "triple-rocker"
            cranks = ()
        elif short == fb.ground:
            kind = "double-crank"
            cranks = (fb.crank, fb.rocker)
        elif short in (fb.crank, fb.rocker):
            kind = "crank-rocker"
            cranks = (short,)
        else:
            kind = "double-rocker"
            cranks = ()
        return GrashofInfo(s, l, p, q, bool(gra), bool(change), kind, short, order[-1], cranks)

    # -- closure check at construction -------------------------------------------------------
    def _check_closure(self):
        """Raise unless some configuration closes; sets ``closing_branches`` (the sign vectors
        that close somewhere on a dense scan of the inputs: 3600 samples for one input, 128^2
        for two, 40^3 for three)."""
        self.closing_branches = self.branch_combinations()
        if self.n_dyads == 0:
            return
        fb = self.fourbar
        if fb is not None:
            L = fb.lengths
            lmax = max(L, key=lambda k: L[k])
            rest = sum(v for k, v in L.items() if k != lmax)
            if L[lmax] >= rest * (1 - 1e-12):
                raise KinematicsError(
                    f"cannot close: link {lmax} ({L[lmax]:g}) longer than the others together "
                    f"({rest:g})" if L[lmax] > rest * (1 + 1e-12) else
                    f"cannot move: link {lmax} ({L[lmax]:g}) as long as the others together "
                    f"({rest:g}), closes only flat",
                    [lmax],
                )
        m = self.n_inputs
        n = {0: 1, 1: 3600, 2: 128, 3: 40}.get(m, max(4, int(60000 ** (1.0 / max(m, 1)))))
        grid = np.stack(
            np.meshgrid(*[np.linspace(-math.pi, math.pi, n, endpoint=False)] * m, indexing="ij"), -1
        ).reshape(-1, m) if m else np.zeros((1, 0))
        fails = np.zeros(self.n_dyads)
        self.closing_branches = []
        for signs in self.branch_combinations():
            sol = self.solve(grid, signs)
            if sol.ok.any():
                self.closing_branches.append(signs)
                continue
            reached_fail = (sol.closure < 0) | ~np.isfinite(sol.closure)
            first = np.argmax(reached_fail, axis=1)
            np.add.at(fails, first, 1)
        if self.closing_branches:
            return
        i = int(np.argmax(fails))
        d = self.dyads[i]
        a, b = self.dyad_lengths(i)
        raise KinematicsError(
            f"cannot close: dyad at joint {d.joint} (links {d.link_a}, {d.link_b}; lengths "
            f"{a:g}, {b:g}) never closes over a scan of the inputs: |{d.p}-{d.q}| must lie in "
            f"[{abs(a - b):g}, {a + b:g}]",
            [d.link_a, d.link_b],
        )

    # -- continuation ------------------------------------------------------------------------
    def _first_bad(self, th, br):
        """Index of the first dyad whose closure fails at th (1, m), or -1."""
        sol = self.solve(th, br)
        if sol.ok[0]:
            return -1, sol
        cl = sol.closure[0]
        bad = ~(cl >= -0) | ~np.isfinite(cl)
        return int(np.argmax(bad)), sol

    def _min_closure(self, th, br):
        sol = self.solve(th, br)
        cl = sol.closure
        cl = np.where(np.isfinite(cl), cl, -1.0)
        return cl.min(1) if self.n_dyads else np.ones(len(th))

    def sweep(self, theta_path, branches=None, dip_tol: float = 1e-3) -> SweepResult:
        """Solve along a path of inputs (K, m) with the branch held fixed; report every toggle or
        branch point between samples (located by bisection) instead of switching branch."""
        th = self._theta(theta_path)
        br = self._branches(branches)
        sol = self.solve(th, br)
        K = th.shape[0]
        events: list[SweepEvent] = []
        reached = np.zeros(K, bool)
        if K == 0:
            return SweepResult(sol.pos, sol.ok, sol.margin, reached, events)
        if not sol.ok[0]:
            i, _ = self._first_bad(th[:1], br)
            d = self.dyads[i]
            events.append(SweepEvent("not-assembled", 0, 0.0, th[0].copy(), d.joint, (d.link_a, d.link_b)))
            return SweepResult(sol.pos, sol.ok, sol.margin, reached, events)
        g = np.where(np.isfinite(sol.closure), sol.closure, -1.0)
        gmin = g.min(1) if self.n_dyads else np.ones(K)
        stop = K
        for k in range(K - 1):
            if not sol.ok[k + 1]:
                # bisection for the crossing
                lo, hi = 0.0, 1.0
                for _ in range(60):
                    mid = 0.5 * (lo + hi)
                    t = th[k] + mid * (th[k + 1] - th[k])
                    if self.solve(t[None], br).ok[0]:
                        lo = mid
                    else:
                        hi = mid
                t = th[k] + hi * (th[k + 1] - th[k])
                i, _ = self._first_bad(t[None], br)
                d = self.dyads[max(i, 0)]
                events.append(SweepEvent("toggle", k, hi, t, d.joint, (d.link_a, d.link_b)))
                stop = k + 1
                break
            # tangency: a local minimum of the closure measure near 0 (both branches meet)
            if self.n_dyads and k + 2 <= K - 1 and gmin[k + 1] <= gmin[k] \
                    and gmin[k + 1] <= gmin[k + 2] and gmin[k + 1] < dip_tol:
                ev = self._dip(th[k], th[k + 2], br, k)
                if ev is not None:
                    events.append(ev)
                    stop = k + 1
                    break
        reached[:stop] = True
        return SweepResult(sol.pos, sol.ok, sol.margin, reached, events)

    def _dip(self, t0, t1, br, k):
        """Ternary search of the closure minimum on [t0, t1]; an event if it reaches ~0."""
        lo, hi = 0.0, 1.0
        for _ in range(100):
            m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
            f1 = self._min_closure((t0 + m1 * (t1 - t0))[None], br)[0]
            f2 = self._min_closure((t0 + m2 * (t1 - t0))[None], br)[0]
            if f1 < f2:
                hi = m2
            else:
                lo = m1
        tm = 0.5 * (lo + hi)
        t = t0 + tm * (t1 - t0)
        sol = self.solve(t[None], br)
        cl = np.where(np.isfinite(sol.closure[0]), sol.closure[0], -1.0)
        if cl.min() > 1e-9 and sol.ok[0]:
            return None
        i = int(np.argmin(cl))
        d = self.dyads[i]
        kind = "branch-point" if sol.ok[0] else "toggle"
        # index of the segment holding the event
        idx = k if tm < 0.5 else k + 1
        tt = tm * 2 if tm < 0.5 else tm * 2 - 1
        return SweepEvent(kind, idx, tt, t, d.joint, (d.link_a, d.link_b))

    def reachable_interval(self, branches=None, input_index: int = 0, start_theta=0.0,
                           n: int = 2048) -> ReachableInterval:
        """Interval of input ``input_index`` reachable from ``start_theta`` (m,) with dyad signs
        ``branches`` without taking the mechanism apart.

        One input: the projection on the input of the whole circuit through the start pose
        (:meth:`circuits`; the motion may pass a toggle where a dyad changes sign and the input
        reverses). Several inputs: the other inputs held, the interval between the nearest
        toggles of the fixed-sign solution. ``full`` when the input rotates fully."""
        br = self._branches(branches)
        st = np.asarray(start_theta, float).reshape(-1)
        if st.shape[0] != self.n_inputs:
            st = np.broadcast_to(st, (self.n_inputs,)).copy()
        if not self.solve(st[None], br).ok[0]:
            i, _ = self._first_bad(st[None], br)
            d = self.dyads[max(i, 0)]
            raise KinematicsError(
                f"start pose does not assemble: dyad at joint {d.joint} (links {d.link_a}, "
                f"{d.link_b}) does not close",
                [d.link_a, d.link_b],
            )
        c = float(st[input_index])
        if self.n_inputs == 1:
            circ = self.circuits()[self.circuit_of(c, br)]
            if circ.full:
                return ReachableInterval(c - math.pi, c + math.pi, True, list(circ.ends))
            lo, hi = circ.lo, circ.hi
            k = math.floor((c - lo) / TWO_PI)
            lo, hi = lo + k * TWO_PI, hi + k * TWO_PI
            if c > hi + 1e-9:  # numerical guard
                lo, hi = lo + TWO_PI, hi + TWO_PI
            return ReachableInterval(float(lo), float(hi), False, list(circ.ends))
        ends = []
        res = []
        for direction in (+1, -1):
            steps = np.linspace(0.0, TWO_PI, n + 1)
            path = np.repeat(st[None], n + 1, 0)
            path[:, input_index] = c + direction * steps
            sw = self.sweep(path, br)
            if not sw.events:
                res.append(None)
                continue
            ev = sw.events[0]
            ends.append(ev)
            res.append(float(ev.theta[input_index]))
        if res[0] is None or res[1] is None:
            return ReachableInterval(c - math.pi, c + math.pi, True, [])
        return ReachableInterval(float(res[1]), float(res[0]), False, ends)

    # -- circuits (one input) ----------------------------------------------------------------
    def circuits(self, n: int = 4096) -> list["Circuit"]:
        """Circuits of a one-input mechanism: connected components of its configuration curve.

        The curve is cut into *runs*: maximal input intervals where one sign vector closes. A run
        ends at a toggle of some dyad, where it joins the run of the sign vector with that dyad's
        sign flipped; runs also join at branch points (a dyad touching a toggle inside a run).
        Grashof crank-rocker driven by its crank: two circuits (open, crossed), each a full
        rotation; non-Grashof four-bar: one circuit through both branches between two toggles.
        Cached; ``n`` samples per sign vector, endpoints refined by bisection."""
        if self.n_inputs != 1:
            raise KinematicsError(
                f"circuits need exactly one input (this mechanism has {self.n_inputs})",
                [i.link for i in self.inputs],
            )
        cache = getattr(self, "_circuits", None)
        if cache is not None and cache[0] == n:
            return cache[1]
        h = TWO_PI / n
        grid = -math.pi + h * np.arange(n)
        runs: list[Run] = []
        for s in self.branch_combinations():
            sol = self.solve(grid, s)
            ok = sol.ok
            if not ok.any():
                continue
            g = np.where(np.isfinite(sol.closure), sol.closure, -1.0)
            gmin = g.min(1) if self.n_dyads else np.ones(n)
            if ok.all():
                r = Run(tuple(int(x) for x in s), -math.pi, math.pi, True, [])
                runs.append(r)
                ts = np.concatenate([[grid[-1] - TWO_PI], grid, [grid[0] + TWO_PI]])
                self._run_branch_points(r, ts, np.concatenate([gmin[-1:], gmin, gmin[:1]]), h)
                continue
            k0 = int(np.argmin(ok))  # a failing sample
            rolled = np.roll(ok, -k0)
            idx = np.arange(n) + k0  # unwrapped sample indices
            i = 0
            while i < n:
                if not rolled[i]:
                    i += 1
                    continue
                j = i
                while j + 1 < n and rolled[j + 1]:
                    j += 1
                t_lo = self._bisect_edge(-math.pi + h * (idx[i] - 1), -math.pi + h * idx[i], s)
                t_hi = self._bisect_edge(-math.pi + h * (idx[j] + 1), -math.pi + h * idx[j], s)
                shift = TWO_PI * math.floor((t_lo + math.pi) / TWO_PI)
                r = Run(tuple(int(x) for x in s), t_lo - shift, t_hi - shift, False, [])
                for t in (t_lo, t_hi):
                    out = t + (-1e-9 if t == t_lo else 1e-9)
                    di, _ = self._first_bad(np.array([[out]]), s)
                    r.ends.append(("toggle", t - shift, max(di, 0)))
                sel = np.arange(i, j + 1)
                self._run_branch_points(r, -math.pi + h * idx[sel], gmin[(idx[sel]) % n], h)
                runs.append(r)
                i = j + 1
        # union-find over runs
        parent = list(range(len(runs)))

        def find(x):
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        for ri, r in enumerate(runs):
            for _, t, di in r.ends:
                flip = list(r.signs)
                flip[di] = -flip[di]
                for rj, q in enumerate(runs):
                    if q.signs == tuple(flip) and q.contains(t, 1e-6):
                        parent[find(ri)] = find(rj)
        groups: dict[int, list[int]] = {}
        for ri in range(len(runs)):
            groups.setdefault(find(ri), []).append(ri)
        out = []
        for members in groups.values():
            rs = [runs[i] for i in members]
            arcs = _merge_arcs([(r.lo, r.hi) for r in rs if not r.full])
            full = any(r.full for r in rs) or (len(arcs) == 1 and arcs[0][1] - arcs[0][0] >= TWO_PI - 1e-9)
            lo, hi = (-math.pi, math.pi) if full else (arcs[0][0], arcs[-1][1])
            if not full and len(arcs) > 1:  # not expected for a connected circuit: take the hull
                lo, hi = arcs[0][0], max(a[1] for a in arcs)
            ends = []
            for r in rs:
                for kind, t, di in r.ends:
                    d = self.dyads[di]
                    ends.append(SweepEvent(kind, -1, 0.0, np.array([t]), d.joint, (d.link_a, d.link_b)))
            out.append(Circuit(rs, float(lo), float(hi), bool(full), ends))
        self._circuits = (n, out)
        return out

    def circuit_of(self, theta: float, branches) -> int:
        """Index in :meth:`circuits` of the circuit holding the pose (theta, branches)."""
        br = tuple(int(x) for x in self._branches(branches))
        for ci, c in enumerate(self.circuits()):
            for r in c.runs:
                if r.signs == br and r.contains(float(np.asarray(theta).reshape(-1)[0]), 1e-9):
                    return ci
        raise KinematicsError(
            f"pose theta={float(np.asarray(theta).reshape(-1)[0]):.6g} on branch "
            f"{self.branch_names(br)} does not assemble",
            [d.link_a for d in self.dyads] + [d.link_b for d in self.dyads],
        )

    def same_circuit(self, theta_a, branches_a, theta_b, branches_b) -> bool:
        """True when two poses of a one-input mechanism lie on one circuit (reachable without
        disassembly)."""
        return self.circuit_of(theta_a, branches_a) == self.circuit_of(theta_b, branches_b)

    def _bisect_edge(self, t_bad, t_ok, s, iters=60):
        for _ in range(iters):
            m = 0.5 * (t_bad + t_ok)
            if self.solve(np.array([[m]]), s).ok[0]:
                t_ok = m
            else:
                t_bad = m
        return t_ok

    def _run_branch_points(self, r, ts, gmin, h, dip_tol=1e-3):
        """Record closure minima touching 0 inside a run as branch points."""
        for k in range(1, len(ts) - 1):
            if gmin[k] <= gmin[k - 1] and gmin[k] <= gmin[k + 1] and gmin[k] < dip_tol:
                ev = self._dip(np.array([ts[k] - h]), np.array([ts[k] + h]), np.array(r.signs), k)
                if ev is not None:
                    t = float(_wrap(ev.theta[0]))
                    di = next(i for i, d in enumerate(self.dyads) if d.joint == ev.joint)
                    if not any(abs(_wrap(t - e[1])) < 1e-6 and e[2] == di for e in r.ends):
                        r.ends.append(("branch-point", t, di))

    def __repr__(self):
        return (
            f"Linkage({len(self.link_names)} links, {len(self.joints)} joints, M={self.mobility}, "
            f"inputs={[i.link for i in self.inputs]}, dyads={[d.joint for d in self.dyads]})"
        )


# ----------------------------------------------------------------------------------------------
# interval arithmetic for the input Jacobian (used by the optimizer's second-order bounds)
# ----------------------------------------------------------------------------------------------
def _imul(alo, ahi, blo, bhi):
    """Interval product, broadcasting."""
    p = np.stack(np.broadcast_arrays(alo * blo, alo * bhi, ahi * blo, ahi * bhi))
    return p.min(0), p.max(0)


def cos_range(lo, hi):
    """Exact range of cos over [lo, hi] (arrays): extremes at the ends or at multiples of pi inside."""
    c_lo, c_hi = np.cos(lo), np.cos(hi)
    vmin, vmax = np.minimum(c_lo, c_hi), np.maximum(c_lo, c_hi)
    vmax = np.where(np.ceil(lo / (2 * np.pi)) * 2 * np.pi <= hi, 1.0, vmax)
    vmin = np.where(np.ceil((lo - np.pi) / (2 * np.pi)) * 2 * np.pi + np.pi <= hi, -1.0, vmin)
    return vmin, vmax


def sin_range(lo, hi):
    """Exact range of sin over [lo, hi] (arrays)."""
    return cos_range(lo - np.pi / 2, hi - np.pi / 2)


def angle_jacobian_intervals(lk: "Linkage", ang_lo, ang_hi):
    """Conservative enclosure of d(link frame angle)/d(theta) over boxes.

    ``ang_lo/ang_hi`` (K, n_links): link frame-angle intervals over the boxes (from
    :meth:`Linkage.intervals`). Returns ``(jlo, jhi, valid)``: (K, n_links, m) bounds and a (K,) mask,
    False where a dyad's transmission angle interval reaches a toggle (no finite enclosure).

    Velocity analysis step by step with interval arithmetic: an input link turns at unit rate about its
    pivot; a rigid step adds ``omega * R(phi + pi/2) v`` to a placed joint's velocity; a dyad with
    a = C - P, b = C - Q solves ``v_P + omega_A a_perp = v_Q + omega_B b_perp``:
    ``omega_A = (dv . b) / cross(a, b)``, ``omega_B = (dv . a) / cross(a, b)``, dv = v_Q - v_P,
    ``cross(a, b) = |a||b| sin(angle_b - angle_a)``.
    """
    ang_lo = np.asarray(ang_lo, float)
    ang_hi = np.asarray(ang_hi, float)
    K = ang_lo.shape[0]
    m = lk.n_inputs
    J, NL = len(lk.joints), len(lk.link_names)
    vlo = np.zeros((K, J, 2, m))
    vhi = np.zeros((K, J, 2, m))
    wlo = np.zeros((K, NL, m))
    whi = np.zeros((K, NL, m))
    valid = np.ones(K, bool)
    for c in lk._c:
        if c[0] == "input":
            wlo[:, c[1], c[2]] = 1.0
            whi[:, c[1], c[2]] = 1.0
        elif c[0] == "dyad":
            _, i, jp, jq, jc, a, b, la, lb, al_a, al_b = c
            ga = (ang_lo[:, la] + al_a, ang_hi[:, la] + al_a)
            gb = (ang_lo[:, lb] + al_b, ang_hi[:, lb] + al_b)
            ca, sa = cos_range(*ga), sin_range(*ga)
            cb, sb = cos_range(*gb), sin_range(*gb)
            s_lo, s_hi = sin_range(gb[0] - ga[1], gb[1] - ga[0])
            cr_lo, cr_hi = a * b * s_lo, a * b * s_hi
            bad = (cr_lo <= 0) & (cr_hi >= 0)
            valid &= ~bad
            cr_lo = np.where(bad, 1.0, cr_lo)
            cr_hi = np.where(bad, 1.0, cr_hi)
            inv = (1.0 / cr_hi, 1.0 / cr_lo)  # cross interval excludes 0
            dlo = vlo[:, jq] - vhi[:, jp]
            dhi = vhi[:, jq] - vlo[:, jp]
            # dv . b and dv . a  (b = b_len (cos gb, sin gb))
            bx = (b * cb[0], b * cb[1])
            by = (b * sb[0], b * sb[1])
            ax_ = (a * ca[0], a * ca[1])
            ay_ = (a * sa[0], a * sa[1])
            e = lambda iv: (iv[0][:, None], iv[1][:, None])  # noqa: E731  (K,) -> (K, 1)
            t1 = _imul(dlo[:, 0], dhi[:, 0], *e(bx))
            t2 = _imul(dlo[:, 1], dhi[:, 1], *e(by))
            db = (t1[0] + t2[0], t1[1] + t2[1])
            t1 = _imul(dlo[:, 0], dhi[:, 0], *e(ax_))
            t2 = _imul(dlo[:, 1], dhi[:, 1], *e(ay_))
            da = (t1[0] + t2[0], t1[1] + t2[1])
            oa = _imul(*db, *e(inv))
            ob = _imul(*da, *e(inv))
            wlo[:, la], whi[:, la] = oa
            wlo[:, lb], whi[:, lb] = ob
            # v_C = v_P + omega_A a_perp, a_perp = (-a sin ga, a cos ga)
            px = _imul(*oa, *e((-ay_[1], -ay_[0])))
            py = _imul(*oa, *e(ax_))
            vlo[:, jc, 0], vhi[:, jc, 0] = vlo[:, jp, 0] + px[0], vhi[:, jp, 0] + px[1]
            vlo[:, jc, 1], vhi[:, jc, 1] = vlo[:, jp, 1] + py[0], vhi[:, jp, 1] + py[1]
        else:
            _, l, targets = c
            olo, ohi = wlo[:, l], whi[:, l]
            for jt, srcs in targets:
                jb, v, r, beta = srcs[0]
                g = (ang_lo[:, l] + beta, ang_hi[:, l] + beta)
                cg, sg = cos_range(*g), sin_range(*g)
                e = lambda iv: (iv[0][:, None], iv[1][:, None])  # noqa: E731
                px = _imul(olo, ohi, *e((-r * sg[1], -r * sg[0])))
                py = _imul(olo, ohi, *e((r * cg[0], r * cg[1])))
                vlo[:, jt, 0], vhi[:, jt, 0] = vlo[:, jb, 0] + px[0], vhi[:, jb, 0] + px[1]
                vlo[:, jt, 1], vhi[:, jt, 1] = vlo[:, jb, 1] + py[0], vhi[:, jb, 1] + py[1]
    return wlo, whi, valid
