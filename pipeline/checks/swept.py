"""Swept check: certified clearance of every pair of parts through the working motion.

Parts move rigidly with their links through the working range of the input, on the build's branch
(the dyad signs are held; a toggle or branch point in the range is an error, reported).  The range
is covered by intervals; at each interval's midpoint the gap ``g`` of every pair is exact, and over
the whole interval every profile point of a part moves, relative to the other part, by at most
``delta`` computed from the kinematics' conservative enclosures (:meth:`Linkage.intervals`): per
link, ``delta <= |box of a joint seen from its midpoint position| + r * |angle range|`` with ``r``
the largest distance from that joint to the part's disc centres (a hull of discs moves, as a set,
no more than its centres), and for two links sharing a joint ``delta <= r * (|dphi_a| + |dphi_b|)``
about it.  The signed distance is 1-Lipschitz in such displacements, so ``g - delta`` is a lower
bound over the interval.  Intervals are bisected where the bound is below the requirement and the
midpoint gap is not, down to ``min_step``.  The result is a certified lower bound of the gap of
every pair over the whole range (``certified_min_gap``), the minimum sampled gap with its input
angle, and the first violating configuration in the direction of the motion (bisection between
the last clear sample and the first violating one).

Several inputs (a five-bar): the spec's ``motion.input`` is swept, the other inputs are held at
the build pose (the certificate covers that path, not the whole 2D workspace).  Mobility 0:
nothing moves, the static check is the whole proof.  :func:`swept_gap_curve` samples the same
exact gaps against the input angle for the plots."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from .. import clearance as cl
from ..errors import CheckError
from .bodies import TOL, Body, _r, _Rules, _scale, contacts_summary, moving_bodies, worst_gap
from .circuits import motion_range
from ..parts import rigid_fit
from .kinematic import _Kin, _Mover, _movers, _place

__all__ = ["SweptResult", "swept_check", "swept_gap_curve"]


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
                "contacts": contacts_summary(self.pairs),
                "pairs": self.pairs, "pairs_constant_or_axial": self.static_certified,
                "seconds": round(self.seconds, 4)}


def _farthest(lo, hi, x):
    """Largest distance from points x (K,2) to the corners of boxes [lo, hi] (K,2)."""
    d = np.maximum(np.abs(lo - x), np.abs(hi - x))
    return np.hypot(d[..., 0], d[..., 1])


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
    slide: tuple | None = None  # (dyad index, joint index, block is a?) for a slider block / its rail


class _Sweeper:
    """Certified sweep of a set of bodies (ground frame) over an input interval."""

    def __init__(self, kin: _Kin, movers: list[_Mover], pairs: list[_SPair], signs: np.ndarray,
                 tol: float):
        self.kin, self.mv, self.pairs, self.signs, self.tol = kin, movers, pairs, signs, tol
        # the pose's own link angles: a re-solve at the build input would carry the pose's last-digit
        # rounding magnified by the square root at a toggle (a pose built at a rocker's limit)
        self.ang_b = kin.L.link_angles(kin.pos_b[None])[0]
        self.samples = 0
        # each slide dyad's axis (first point, direction) in the ground frame at the build pose
        self._axis = {}
        for d, dy in enumerate(kin.L.dyads):
            pj = (getattr(kin.L, "prismatic", None) or {}).get(dy.joint)
            if getattr(dy, "kind", "") in ("rrp", "rpr") and pj is not None:
                js = list(kin.L.shape[pj.rail])
                R, t = rigid_fit(np.array([kin.L.shape[pj.rail][j] for j in js], float),
                                 kin.pos_b[[kin.L.jidx[j] for j in js]])
                a = np.asarray(pj.axis, float) @ R.T + t
                self._axis[d] = (a[0], (a[1] - a[0]) / np.hypot(*(a[1] - a[0])))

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
        placed = None
        for p, sp in enumerate(self.pairs):
            A, B = self.mv[sp.a], self.mv[sp.b]
            if sp.same_link:
                delta[p] = 0.0
                continue
            if sp.slide is not None and enc.slide_lo is not None:
                placed = {} if placed is None else placed
                delta[p] = g[p] - self._slide_bound(sp, sol, enc, placed)
                continue
            d = dbody[sp.a] + dbody[sp.b]
            for j in sp.shared:
                r = min(A.rad[j], B.rad[j])
                d = np.minimum(d, r * (dphi[:, A.li] + dphi[:, B.li]))
            delta[p] = d
        return m, g, delta

    def _slide_bound(self, sp: _SPair, sol, enc, placed: dict) -> np.ndarray:
        """Exact lower bound of a block/rail pair's gap over the intervals: the block moves relative to
        its rail only along the axis, by the station range of the interval enclosure; the set it
        sweeps is its hull of discs stretched along that segment (the discs at both ends), whose exact
        signed distance to the rail's body bounds every configuration in the interval."""
        d, jc, block_a = sp.slide
        dang = sol.ang - self.ang_b[None]
        for i in (sp.a, sp.b):
            if i not in placed:
                placed[i] = _place(self.kin, self.mv[i], sol.pos, dang)
        ib, ir = (sp.a, sp.b) if block_a else (sp.b, sp.a)
        cbk, crl = placed[ib][0], placed[ir][0]
        dy = self.kin.L.dyads[d]
        rail = self.mv[ir]
        # the rail's axis at the midpoint: its build-pose axis (ground frame) moved with the rail link
        a0, u0 = self._axis[d]
        li = self.kin.L.lidx[dy.rail]
        piv, tgt = self.kin.pos_b[rail.ref], sol.pos[:, rail.ref]
        a0m = cl.rigid(a0[None], dang[:, li], piv, tgt)[:, 0]
        c, s_ = np.cos(dang[:, li]), np.sin(dang[:, li])
        um = np.stack([c * u0[0] - s_ * u0[1], s_ * u0[0] + c * u0[1]], axis=-1)
        sm = np.einsum("kd,kd->k", sol.pos[:, jc] - a0m, um)
        slo = np.minimum(enc.slide_lo[:, d], sm) - sm
        shi = np.maximum(enc.slide_hi[:, d], sm) - sm
        bad = ~(np.isfinite(slo) & np.isfinite(shi))
        slo, shi = np.where(bad, 0.0, slo), np.where(bad, 0.0, shi)
        shape = self.mv[ib].body.shape
        st = cl.Shape(np.vstack([shape.centers, shape.centers]), np.concatenate([shape.radii, shape.radii]))
        cs = np.concatenate([cbk + slo[:, None, None] * um[:, None], cbk + shi[:, None, None] * um[:, None]],
                            axis=1)
        # the rail body's profile without its holes: holes only remove material, so this is a lower bound
        return np.where(bad, -np.inf, cl.hull_sd(cs, st.radii, crl, rail.body.shape.radii))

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


def _slide_of(kin: _Kin, la: str, lb: str) -> tuple | None:
    """``(dyad index, joint index, block is link a)`` when links ``la``, ``lb`` are a prismatic joint's
    block and rail: their bodies move relative to each other by a translation along the axis only."""
    for d, dy in enumerate(kin.L.dyads):
        if getattr(dy, "kind", "") in ("rrp", "rpr") and {la, lb} == {dy.block, dy.rail}:
            return d, kin.L.jidx[dy.joint], la == dy.block
    return None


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
            pairs.append(_SPair(i, j, A.part, B.part, req, req_xy, comp, shared, la == lb,
                                _slide_of(kin, la, lb)))
    return pairs, constant


def _sweep_bodies(mech: Any, linkage: Any, pose_bed: Mapping[str, Sequence[float]],
                  bodies_bed: list[Body], rules: _Rules | None, required: float | None,
                  branches: Any = None, motion: Any = None, n0: int = 64,
                  min_step: float = 1e-7, same_z: bool = False, tol: float = TOL):
    kin = _Kin(linkage, pose_bed, mech.input_link)
    scale = _scale(bodies_bed)
    tol = tol * scale if tol == TOL else tol
    kin.check_pose(scale)
    signs = kin.signs_b if branches is None else linkage.as_branches(branches)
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


def _pose(asm: Any) -> dict:
    """The plan's joints with its rails' axes (``Assembly.pose``; a duck-typed plan without rails:
    its joints)."""
    return asm.pose() if hasattr(asm, "pose") else dict(asm.joints)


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
        mech, linkage, _pose(asm), bodies_bed, rules, None, branches, motion, n0, min_step, tol=tol)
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
    worst = worst_gap(recs, lambda r: r.get("kind"), lambda r: r["margin"])
    steps = HI - LO
    return SweptResult((math.degrees(rngd["lo"]), math.degrees(rngd["hi"])), rngd["full"],
                       rngd["source"], signs, names, recs, all(r["ok"] for r in recs), worst,
                       sw.samples, len(LO), (math.degrees(steps.min()), math.degrees(steps.max())),
                       rngd["events"], time.perf_counter() - t0, constant)


def swept_gap_curve(mech: Any, asm: Any, sw: Mapping | None = None, n: int = 721) -> dict | None:
    """Minimum gap against input angle at ``n`` angles over the swept range (for plots): the exact 2D
    gaps of every swept pair of parts, with the pair-wise curves and the required clearances."""
    from ..kinematics import Linkage

    L = Linkage.from_mechanism(mech)
    if L.n_inputs != 1:
        return None
    bodies_bed = moving_bodies(asm)
    rules = _Rules.of(asm)
    kin = _Kin(L, _pose(asm))
    scale = _scale(bodies_bed)
    tol = TOL * scale
    signs = kin.signs_b
    if sw and sw.get("range_deg"):
        lo, hi = (math.radians(float(v)) for v in sw["range_deg"])
    else:
        rng = motion_range(mech, kin, signs)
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
            per[key] = {"gap": G[p].copy(), "margin": g.copy(), "required": sp.req_xy,
                        "kind": rules.kind(sp.part_a, sp.part_b)}
        else:
            better = g < per[key]["margin"]
            per[key]["gap"] = np.where(better, G[p], per[key]["gap"])
            per[key]["margin"] = np.minimum(per[key]["margin"], g)
    gaps = [v for v in per.values() if v["kind"] != "contact"] or list(per.values())  # contacts are no gaps
    allg = np.min([v["gap"] for v in gaps], axis=0)
    reqs = sorted({round(float(v["required"]), 9) for v in gaps})
    b = math.degrees(kin.theta_b)
    lo_d, hi_d = math.degrees(lo), math.degrees(hi)
    b = lo_d + (b - lo_d) % 360.0 if hi_d - lo_d >= 360 - 1e-9 else b
    return {"angle_deg": np.degrees(theta), "min_gap": allg, "required": reqs[0] if len(reqs) == 1 else reqs,
            "pairs": per, "source": f"recomputed from the plan at {n} angles (exact 2D gaps)",
            "build_deg": b}

