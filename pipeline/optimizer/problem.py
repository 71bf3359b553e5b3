"""The optimization problem compiled from a mechanism: its joint pairs, constraints and the first-order
bounds over boxes of pose variables (:class:`Problem`)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import distances
from ..constraints import ConstraintSet
from .bounds import (EPS, ROUND_FACTOR, SCALE_SHARE, TWO_PI, ScaleError, Witness, angle_differences,
                     axis_monotone, rotate_boxes, star_shaped)
from .placement import clipped_scales, corner, corner_offset, tau_classify, tau_domain, tau_mode, tau_offset, tau_scales
from .rails import line_box_bounds, line_terms, line_values

__all__ = ["Pair", "Problem"]

FIELD_LINEAR = True
"""Under a field every box also gets the bound with the scales' linear terms (second order in the offset,
:mod:`.field_order`), and keeps the larger of the two (both valid). Gating it to boxes whose cheaper bound
was already within 3 % of the centre's value (as before) left the wide boxes of the grid fields, most of
a search there, with the scales' Hausdorff penalty (first order in the offset): grid seed 14 stopped at a
gap of 1.6e-2 after 60k boxes and certifies in 42k without the gate."""

SUBDIVIDE = 4
"""Pieces of each pair's angle interval in the first-order bound of boxes where some configuration does
not close (:meth:`Problem._subdivided`; speed only: any count gives a valid bound)."""

FIELD_PIECES = 3
"""Pieces of each pair's direction interval in the first-order bound under a non-uniform field
(:meth:`Problem._subdivided`, the middle piece's value is the centre's; speed only: any count is valid)."""

TOGGLE_PIECES = 4
TOGGLE_DEPTH = 2
"""Parts per input of the interval kinematics where a box's closure is unknown (status 2, near a
toggle), and levels of that refinement (:func:`pipeline.kinematics.intervals.refine_unknown`; speed
only: any count is valid). It proves boxes past a toggle empty and narrows the link angles before one,
so that the link-angle limits prune there."""

# ------------------------------------------------------------------------------------------ problem
@dataclass
class Pair:
    link: str
    i: str
    j: str
    ii: int
    jj: int
    length: float
    offset: float  # direction of j - i in the link frame
    link_index: int
    lip: float
    global_lb: float
    dist: object
    wit: object = None  # Witness (uniform field): points of M for the second-order bound
    round: float = 0.0  # rounding budget (mm) of this pair's variability
    monotone: bool = False  # under a field, V_p grows with both joints' scales (Problem.monotone)


class Problem:
    """The optimization problem compiled from a mechanism: kinematics, pairs, constraints, bounds."""

    def __init__(self, mech, linkage, *, margin: float | None = None, same_layer=(), gap: float = 1e-6,
                 eliminate_offset: bool = True, use_tables: bool = True):
        self.mech = mech
        self.lk = linkage
        self.symmetries: list[str] = []  # the exact symmetries the search uses (set by optimize)
        self.joints = list(linkage.joints)
        self.jindex = {j: k for k, j in enumerate(self.joints)}
        self.links = list(mech.links)
        self.field = mech.field
        self.uniform = bool(getattr(self.field, "uniform", True))
        # Linear field, star-shaped regions: the bed offset is not a search variable. The scale
        # s = 1 + g.(p - o) is affine with one gradient for every joint, so for given (psi, theta) the
        # offset that keeps every joint inside the bed less its margin and pushes the mechanism as far
        # against g as the bed allows minimises every joint's scale at once; each region s R then shrinks
        # (star-shaped: nested), so every D_max falls and every D_min rises: no other feasible offset has
        # a smaller variability for any pair. The optimum over (psi, theta, x, y) is therefore the optimum
        # over (psi, theta) with that offset (``corner_offset``), exactly.
        self.corner = (eliminate_offset and not self.uniform and getattr(self.field, "kind", "") == "linear"
                       and all(star_shaped(mech.regions[j]) for j in linkage.joints))
        # Linear field, other regions: the offset t enters only through tau = g.t, the one placement
        # variable the search keeps (.placement)
        self.tau = tau_mode(self, eliminate_offset)
        # Monotone scales: a pair's variability can only grow with its joints' scales when both its
        # regions are nested under them (star-shaped for an isotropic field, axis-monotone for a per-axis
        # one): M(s) = S_j R_j (+) (-S_i R_i) grows with the scales, so D_max rises and D_min falls. A box's
        # bound then takes such a pair's joints at their smallest scales over the box, with no penalty
        # for the scales' change (:meth:`evaluate_boxes`, :func:`.second_order.second_order`); the other
        # pairs keep the Hausdorff penalty. ``monotone``: every pair is.
        kind = getattr(self.field, "kind", "")
        nested = star_shaped if kind in ("linear", "radial") else axis_monotone
        self._nested = {j: (not self.uniform and not getattr(mech, "prismatic", None) and nested(mech.regions[j]))
                        for j in linkage.joints}
        self.monotone = all(self._nested.values())
        self.m = len(linkage.inputs)
        self.bed = tuple(float(v) for v in mech.bed)
        c = mech.constraints
        self.margin = float(c.bed_margin if margin is None else max(margin, c.bed_margin))
        shapes = {name: {j: tuple(map(float, p)) for j, p in mech.links[name].shape.items()} for name in self.links}
        self.cons = ConstraintSet(
            self.joints, shapes,
            min_angle=math.radians(c.min_link_angle_deg), max_angle=math.radians(c.max_link_angle_deg),
            spacing=c.min_joint_spacing, bed=self.bed, margin=self.margin, same_layer=same_layer,
        )
        obj = mech.objective
        self.kind = obj.kind
        w = np.array([float((obj.weights or {}).get(n, 1.0)) if obj.kind == "weighted" else 1.0 for n in self.links])
        # weights are normalised by a power of two (exact in binary floating point) so that the search
        # works with weights of order 1 whatever their magnitude (1e-300 weights neither underflow nor
        # meet an absolute slack); reported values are multiplied back (``wscale``).
        self.wscale = float(2.0 ** math.frexp(float(np.max(w)))[1]) if obj.kind != "max" else 1.0
        self.weights = w / self.wscale
        # scale bounds over the bed (for Lipschitz constants under a field)
        if self.uniform:
            self.smax_bed = 1.0
        else:
            smin, smax = self.field.scale_range(np.zeros((1, 2)), np.array([self.bed]))
            self.smax_bed = float(np.max(smax))
        self.pairs: list[Pair] = []
        for li, name in enumerate(self.links):
            shp = shapes[name]
            js = list(mech.links[name].joints)
            for a in range(len(js)):
                for b in range(a + 1, len(js)):
                    i, j = js[a], js[b]
                    pi, pj = np.array(shp[i]), np.array(shp[j])
                    L = float(np.hypot(*(pj - pi)))
                    off = float(np.arctan2(pj[1] - pi[1], pj[0] - pi[0]))
                    Ri, Rj = mech.regions[i], mech.regions[j]
                    # D_min/D_max error bound: at most 1 % of the gap on the pair's own size
                    tol = min(1e-9, 1e-2 * gap * (Ri.circumradius + Rj.circumradius))
                    dist = distances.PairDistance(Ri, Rj, tol=tol)
                    lip = self._angle_lip(Ri, Rj, L)
                    p = Pair(name, i, j, self.jindex[i], self.jindex[j], L, off, li, lip, 0.0, dist)
                    # rounding budget (see ROUND_FACTOR); reported positions are bed coordinates
                    p.round = ROUND_FACTOR * EPS * (L + Ri.circumradius + Rj.circumradius + max(self.bed))
                    p.global_lb = self._global_lb(p)
                    p.wit = Witness(Ri, Rj, L, self.smax_bed)
                    p.monotone = self._nested[i] and self._nested[j]
                    self.pairs.append(p)
        self.rho = {j: float(mech.regions[j].circumradius) for j in self.joints}
        # prismatic joints: the offsets of joints from their rails (pipeline.optimizer.rails)
        self.line_terms = line_terms(self) if getattr(mech, "prismatic", None) else []
        self.round_budget = float(sum(self.weights[p.link_index] * p.round for p in self.pairs)
                                  + sum(self.weights[t.li] * t.round for t in self.line_terms))
        # pose-variable dimensions
        dims = [("psi", 0.0, TWO_PI)] + [(f"theta{k}", 0.0, TWO_PI) for k in range(self.m)]
        if self.tau:
            dims += [("tau", *tau_domain(self))]
        elif not self.uniform and not self.corner:
            X, Y = self.bed
            dims += [("x", self.margin, X - self.margin), ("y", self.margin, Y - self.margin)]
        self.dims = dims
        self.D = len(dims)
        self.dlo = np.array([d[1] for d in dims])
        self.dhi = np.array([d[2] for d in dims])
        self.branch_sets = self._branch_sets()
        self.sens = split_sensitivities(self)
        self.gap = float(gap)
        # uniform field, max objective: each link's variability is a function of its direction angle
        # alone; its certified range-minimum table bounds it over any angle interval
        # (link_table.LinkTable), and the max of the per-link bounds bounds the max
        self.tables = None
        if self.uniform and use_tables and self.kind == "max":
            from .link_table import LinkTable

            self.tables = [LinkTable([p for p in self.pairs if p.link_index == li]) for li in range(len(self.links))]
        if self.uniform:
            per_link = np.zeros((1, len(self.links)))
            for p in self.pairs:
                per_link[0, p.link_index] += p.global_lb
            self.check_scale(float(self._combine(per_link)[0]))

    @property
    def motion_range_deg(self) -> list[float] | None:
        """The spec's working range of its one input (``motion.range_deg``), or None: no range, several
        inputs, or a motion link that is not the search's input."""
        mo = self.mech.motion
        if mo is None or mo.range_deg is None or self.m != 1 or self.lk.inputs[0].link != mo.input:
            return None
        return list(mo.range_deg)

    @property
    def motion_link(self) -> str | None:
        return self.mech.motion.input if self.motion_range_deg is not None else None

    def check_scale(self, value: float) -> None:
        """Refuse (ScaleError, naming the field) when the rounding budget exceeds ``SCALE_SHARE`` of the
        requested gap on ``value``, a value the optimum is known to reach or exceed (a priori: the sum of
        the pairs' certified global bounds; during the search: nothing smaller than the optimum is used)."""
        if self.round_budget <= SCALE_SHARE * self.gap * value:
            return
        src = getattr(self.mech, "source", self.mech.name)
        span = max(self.bed)
        longest = max(p.length for p in self.pairs)
        no_bed = sum(self.weights[p.link_index] * p.round * (1.0 - span / (p.round / (ROUND_FACTOR * EPS)))
                     for p in self.pairs)
        if no_bed <= SCALE_SHARE * self.gap * value:  # the bed's coordinates alone break the budget
            field, what = "process.bed", f"a bed of {span:.3g} mm"
        else:
            raw_j = (getattr(self.mech, "raw", None) or {}).get("joints") or {}
            j = min(self.joints, key=lambda k: self.rho[k])
            own = isinstance(raw_j.get(j), dict) and "tolerance" in raw_j[j]
            field = f"joints.{j}.tolerance" if own else "process.tolerance"
            what = f"regions of {self.rho[j]:.3g} mm on links up to {longest:.3g} mm"
        raise ScaleError(src, field, f"{what}: double-precision rounding (about {self.round_budget * self.wscale:.2g} mm) "
                         f"exceeds {SCALE_SHARE:g} of the requested gap {self.gap:g} on an objective of "
                         f"{value * self.wscale:.3g} mm; the optimum cannot be certified at this scale", obj=self.mech)

    # -------------------------------------------------------------- helpers
    def _angle_lip(self, Ri, Rj, L):
        if self.uniform:
            return float(distances.angle_lipschitz(Ri, Rj, L))
        rho = (Ri.circumradius + Rj.circumradius) * self.smax_bed
        if rho >= L:
            return float("inf")
        return float(2.0 * L * rho / (L - rho))

    def pair_values(self, p: Pair, d, si=None, sj=None):
        """(dmin, dmax, err) of pair p for joint vectors d (K, 2)."""
        ex = p.dist(d, si, sj)
        return np.asarray(ex.dmin), np.asarray(ex.dmax), np.asarray(ex.err)

    def rho_of(self, p: Pair):
        return (float(self.mech.regions[p.i].circumradius), float(self.mech.regions[p.j].circumradius))

    def _global_lb(self, p: Pair) -> float:
        """A certified lower bound of the pair's variability over all directions (and scales)."""
        n = 2048
        phi = (np.arange(n) + 0.5) * (TWO_PI / n)
        d = p.length * np.stack([np.cos(phi), np.sin(phi)], -1)
        if self.uniform:
            dmin, dmax, err = self.pair_values(p, d)
            v = dmax - dmin - 2 * err - ROUND_FACTOR * EPS * (p.length + 2 * max(self.rho_of(p)))
            lip = p.lip
            return max(0.0, float(np.min(v) - lip * math.pi / n)) if np.isfinite(lip) else 0.0
        return 0.0

    def _branch_sets(self):
        """Every branch-sign combination the spec allows (all 2^n_dyads without ``branch:``)."""
        want = getattr(self.mech, "branch", None)
        return [tuple(int(v) for v in sg) for sg in self.lk.branch_combinations(want)] or [()]

    # -------------------------------------------------------------- points
    def poses(self, q, br):
        """Joint positions (K, J, 2) in bed-frame orientation (uniform field: not yet centred) and ok."""
        q = np.atleast_2d(q)
        theta = q[:, 1:1 + self.m]
        sol = self.lk.solve(theta, np.asarray(br, int))
        if self.corner or self.tau:
            pos = self.lk.place(sol.pos, q[:, 0], np.zeros((q.shape[0], 2)))
            return pos + self.offset(pos, q)[:, None, :], np.asarray(sol.ok, bool)
        off = q[:, -2:] if not self.uniform else np.zeros((q.shape[0], 2))
        pos = self.lk.place(sol.pos, q[:, 0], off)
        return pos, np.asarray(sol.ok, bool)

    def offset(self, turned, q):
        """The bed offset (K, 2) of turned ground-frame positions (K, J, 2) at poses q (K, D) where it is not
        a search variable (linear field, :mod:`.placement`): the corner, or the diagonal point at tau."""
        return corner_offset(self, turned) if self.corner else tau_offset(self, turned, q[:, -1])

    def objective_at(self, pos, psi=None):
        """Objective (K,) in mm (the spec's weights), per-link variabilities and per-pair (dmin, dmax, err),
        from bed positions (K, J, 2) (``psi`` (K,), the bed rotation: needed for a rail on the ground)."""
        K = pos.shape[0]
        per_link = np.zeros((K, len(self.links)))
        detail = []
        for p in self.pairs:
            d = pos[:, p.jj] - pos[:, p.ii]
            si = sj = None
            if not self.uniform:
                si = self.field.scale(pos[:, p.ii])
                sj = self.field.scale(pos[:, p.jj])
            dmin, dmax, err = self.pair_values(p, d, si, sj)
            per_link[:, p.link_index] += dmax - dmin
            detail.append((dmin, dmax, err))
        if self.line_terms:
            per_link = per_link + line_values(self, pos, psi)[0]
        return self._combine(per_link) * self.wscale, per_link, detail

    def _combine(self, per_link):
        if self.kind == "max":
            return per_link.max(axis=1)
        return per_link @ self.weights

    def evaluate_points(self, q, br, internal: bool = False):
        """Objective at poses q (K, D) of branch set br; inf where the pose does not close or is infeasible.
        ``internal``: in the search's normalised units (divided by ``wscale``, exact)."""
        pos, ok = self.poses(q, br)
        val = np.full(q.shape[0], np.inf)
        if ok.any():
            pk = pos[ok]
            ang = self.lk.link_angles(pk)
            feas = self.cons.feasible(pk, ang, self.uniform)
            v, _, _ = self.objective_at(pk, q[ok, 0])
            if internal:
                v = v / self.wscale
            vv = np.where(feas, v, np.inf)
            val[np.flatnonzero(ok)] = vv
        return val

    # -------------------------------------------------------------- boxes
    def box_frame(self, lo, hi, br):
        """What every objective's box bound starts from, for boxes [lo, hi] of one branch set: the interval
        kinematics ``iv`` and its ``status``, the link frame-angle intervals ``ang_lo``/``ang_hi``, the
        joint boxes in the linkage frame (``plo``/``phi_``) and on the bed (``blo``/``bhi``), the centres
        ``cq`` and their configurations (``cs``, ``cok``, ``cpos``, ``a_c``), and the constraints'
        classification ``bad`` (surely infeasible) and ``good`` (surely feasible)."""
        B = lo.shape[0]
        th_lo, th_hi = lo[:, 1:1 + self.m], hi[:, 1:1 + self.m]
        iv = self.lk.intervals(th_lo, th_hi, np.asarray(br, int), refine=(TOGGLE_PIECES, TOGGLE_DEPTH))
        status = np.asarray(iv.status)
        ang_lo = np.asarray(iv.ang_lo, float)
        ang_hi = np.asarray(iv.ang_hi, float)
        plo = np.asarray(iv.pos_lo, float)
        phi_ = np.asarray(iv.pos_hi, float)
        blo, bhi = rotate_boxes(plo, phi_, lo[:, 0], hi[:, 0])
        turned = (blo, bhi)
        tau = None
        if self.corner:
            t_lo, t_hi = corner(self, blo.min(axis=1), bhi.min(axis=1), blo.max(axis=1), bhi.max(axis=1))
            blo = blo + t_lo[:, None, :]
            bhi = bhi + t_hi[:, None, :]
        elif self.tau:
            tau = tau_classify(self, blo, bhi, lo[:, -1], hi[:, -1])
            blo = blo + tau[2][:, None, :]
            bhi = bhi + tau[3][:, None, :]
        elif not self.uniform:
            blo = blo + lo[:, None, -2:]
            bhi = bhi + hi[:, None, -2:]
        # the box centres' configurations: for the incumbent, the lower bounds and the same-layer rule
        cq = 0.5 * (lo + hi)
        cs = self.lk.solve(cq[:, 1:1 + self.m], np.asarray(br, int))
        cok = np.asarray(cs.ok, bool)
        cpos = np.where(cok[:, None, None], np.asarray(cs.pos, float), 0.0)
        a_c = self.lk.link_angles(cpos)
        centre = (np.asarray(cs.pos, float), cok) if self.cons.same_layer else None
        diff = angle_differences(self, lo, hi, status, ang_lo, ang_hi, cok, a_c)
        # the bed: with the offset eliminated or tau, the extent test on the turned boxes (.placement)
        extent = self.uniform or self.corner or self.tau
        bad, good = self.cons.classify(ang_lo, ang_hi, plo, phi_, *(turned if self.tau else (blo, bhi)), extent,
                                       centre, diff)
        if self.tau:
            bad |= tau[0]
            good &= tau[1]
        bad |= status == 0
        good &= status == 1
        return dict(iv=iv, status=status, ang_lo=ang_lo, ang_hi=ang_hi, plo=plo, phi_=phi_, blo=blo, bhi=bhi,
                    cq=cq, cs=cs, cok=cok, cpos=cpos, a_c=a_c, bad=bad, good=good, turned=turned, lo=lo, hi=hi,
                    tau=None if tau is None else (tau[4], tau[5]))

    def box_scales(self, fr):
        """The scales' ranges (s_lo, s_hi (B, J, 2)) over the boxes of frame ``fr`` (:meth:`box_frame`) and
        the joint boxes clipped to the bed less its margin (:func:`.placement.clipped_scales`); with tau
        (:mod:`.placement`), intersected with the exact ranges in tau (its feasible part) and the turned
        positions."""
        s_lo, s_hi, clo, chi = clipped_scales(self, fr["blo"], fr["bhi"])
        if self.tau:
            t_lo, t_hi = tau_scales(self, *fr["turned"], *fr["tau"])
            s_lo, s_hi = np.maximum(s_lo, t_lo), np.minimum(s_hi, t_hi)
        return s_lo, s_hi, clo, chi

    def evaluate_boxes(self, lo, hi, br, split: bool = False, cut: float = math.inf):
        """Lower bounds (B,), surely-infeasible (B,), surely-feasible (B,) and (uniform field) the centres'
        values (B,) for boxes of one branch set; with ``split``, also what each axis' width costs the
        bound (B, D) (:func:`split_scores`; the search splits the largest). ``cut``: the search prunes
        boxes whose bound exceeds it, so the dearer bounds are computed only for boxes whose cheaper bound
        does not (speed only)."""
        B = lo.shape[0]
        fr = self.box_frame(lo, hi, br)
        iv, status, ang_lo, ang_hi, blo, bhi = (fr[k] for k in ("iv", "status", "ang_lo", "ang_hi", "blo", "bhi"))
        cq, cok, cpos, a_c, bad, good = (fr[k] for k in ("cq", "cok", "cpos", "a_c", "bad", "good"))
        # objective lower bound (first order) and, with a uniform field, the centres' values
        per_link = np.zeros((B, len(self.links)))
        value_c = np.zeros((B, len(self.links)))
        if not self.uniform:
            # bound tightening: the scales range over the joint boxes clipped to the bed less its margin
            s_lo, s_hi, clo, chi = self.box_scales(fr)
        # with tau (.placement), its feasible part of each box's interval too (second_order)
        extra = None if self.uniform else (s_lo, s_hi, clo, chi) + (fr["tau"] if self.tau else ())
        centres = (cq, cok, cpos, a_c)
        slides = (iv.slide_lo, iv.slide_hi) if self.line_terms else None
        # a max's bound's link weights: which links' widths the split counts (contenders)
        got = {} if split and self.kind == "max" else None
        lb2 = self._second_order(lo, hi, br, ang_lo, ang_hi, status, extra, centres=centres, slides=slides,
                                 linear_scales=False, weights_out=got)
        # boxes where some configuration does not close (toggles) and the second-order bound does not
        # apply: the first-order one refined over SUBDIVIDE pieces of each pair's angle interval
        part = np.flatnonzero((status == 2) & ~np.isfinite(lb2)) if SUBDIVIDE > 1 else np.zeros(0, int)

        def pen_k(pen):
            return pen[part] if np.ndim(pen) else pen
        for p in self.pairs:
            a_lo = ang_lo[:, p.link_index] + lo[:, 0] + p.offset
            a_hi = ang_hi[:, p.link_index] + hi[:, 0] + p.offset
            h = 0.5 * (a_hi - a_lo)
            c = 0.5 * (a_hi + a_lo)
            si = sj = None
            pen = 0.0
            if self.uniform:
                # evaluate at the centre configuration's own angle (its value is also the incumbent's)
                pc = a_c[:, p.link_index] + cq[:, 0] + p.offset
                pc = pc + TWO_PI * np.round((c - pc) / TWO_PI)
                c = np.where(cok, pc, c)
                h = np.where(cok, np.maximum(a_hi - c, c - a_lo), h)
            else:
                si = 0.5 * (s_lo[:, p.ii] + s_hi[:, p.ii])
                sj = 0.5 * (s_lo[:, p.jj] + s_hi[:, p.jj])
                dsi = 0.5 * np.max(s_hi[:, p.ii] - s_lo[:, p.ii], axis=1)
                dsj = 0.5 * np.max(s_hi[:, p.jj] - s_lo[:, p.jj], axis=1)
                pen = 2.0 * (self.rho[p.i] * dsi + self.rho[p.j] * dsj)
                if p.monotone:  # V_p(q) >= V_p(phi, smallest scales over the box): no penalty
                    si, sj, pen = s_lo[:, p.ii], s_lo[:, p.jj], 0.0
            lip = p.lip if self.uniform else self.scaled_lip(p, si, sj)
            d = p.length * np.stack([np.cos(c), np.sin(c)], -1)
            dmin, dmax, err = self.pair_values(p, d, si, sj)
            value_c[:, p.link_index] += dmax - dmin
            lb = dmax - dmin - 2 * err - p.round - lip * h - pen
            if not self.uniform and FIELD_PIECES > 1:
                # under a field the angle term dominates the first-order bound (its Lipschitz constant
                # holds for every direction, V moves much less): the direction interval in pieces
                lb = np.maximum(lb, self._subdivided(p, a_lo, a_hi, si, sj, FIELD_PIECES, lip,
                                                     dmax - dmin - 2 * err) - pen)
            if len(part):
                lb[part] = np.maximum(lb[part], self._subdivided(p, a_lo[part], a_hi[part],
                                                                 None if si is None else si[part],
                                                                 None if sj is None else sj[part],
                                                                 lip=lip if np.ndim(lip) == 0 else lip[part])
                                      - pen_k(pen))
            if self.uniform:
                lb = np.where(h >= math.pi, p.global_lb, np.maximum(lb, p.global_lb))
            else:
                lb = np.where(h >= math.pi, 0.0, np.maximum(lb, 0.0))
            per_link[:, p.link_index] += lb
        if self.line_terms:  # prismatic joints' offsets, first order (pipeline.optimizer.rails)
            per_link += line_box_bounds(self, lo, hi, cpos, cok, a_c, iv)
            pb = self.lk.place(cpos, cq[:, 0], np.zeros((B, 2)))
            value_c += line_values(self, pb, cq[:, 0])[0]
        lb1 = self._combine(per_link)
        if self.tables is not None:
            # per-link bounds over the links' angle intervals (valid for every configuration of the box
            # that closes: the enclosures hold for those), combined as the objective combines the links
            tab = np.stack([t.query(ang_lo[:, li] + lo[:, 0], ang_hi[:, li] + hi[:, 0])
                            for li, t in enumerate(self.tables)], -1)
            lb1 = np.maximum(lb1, self._combine(tab))
        if not self.uniform and not self.corner and FIELD_LINEAR:
            # the scales' linear terms (second order in the offset, field_order)
            k = np.flatnonzero(np.isfinite(lb2) & (np.maximum(lb1, lb2) <= cut))
            if len(k):
                more = None if got is None else {}
                lbk = self._second_order(
                    lo[k], hi[k], br, ang_lo[k], ang_hi[k], status[k], tuple(x[k] for x in extra),
                    centres=tuple(x[k] for x in centres),
                    slides=None if slides is None else tuple(x[k] for x in slides), linear_scales=True,
                    weights_out=more)
                if got is not None:
                    got["W"][k] = np.where((lbk > lb2[k])[:, None], more["W"], got["W"][k])
                lb2[k] = np.maximum(lb2[k], lbk)
        lb1 = np.maximum(lb1, lb2)
        ubx = None
        if self.uniform:
            # centre values: feasible closing centres are actual poses (the field does not matter)
            ubx = np.full(B, np.inf)
            if cok.any():
                k = np.flatnonzero(cok)
                pb = self.lk.place(cpos[k], cq[k, 0], np.zeros((len(k), 2)))
                feas = self.cons.feasible(pb, self.lk.link_angles(pb), True)
                ubx[k] = np.where(feas, self._combine(value_c[k]), np.inf)
        out = (lb1, bad, good, ubx)
        if not split:
            return out
        links = None if got is None else contenders(got["W"], per_link, value_c, lb1)
        return out + (split_scores(self, lo, hi, fr, links),)

    def scaled_lip(self, p: Pair, si, sj):
        """Pair p's direction Lipschitz constant (B,) at the scales si, sj (B, 2): 2 L r / (L - r) with
        r = rho_i max(si) + rho_j max(sj), the circumradius of diag(sj) R_j (+) (-diag(si) R_i)
        (``distances.angle_lipschitz``'s argument for the scaled regions; inf when r >= L). At most
        ``p.lip`` for scales of the bed."""
        r = self.rho[p.i] * si.max(axis=1) + self.rho[p.j] * sj.max(axis=1)
        L = p.length
        lip = np.where(r < L, 2.0 * L * r / np.where(r < L, L - r, 1.0), np.inf)
        return np.minimum(lip, p.lip) if np.all(si <= self.smax_bed) and np.all(sj <= self.smax_bed) else lip

    def _subdivided(self, p: Pair, a_lo, a_hi, si=None, sj=None, pieces: int | None = None, lip=None,
                    mid=None):
        """A lower bound (n,) of pair p's variability over the direction intervals [a_lo, a_hi] (n,) at
        the scales si, sj (n, 2) (None: uniform), before any scale penalty: the interval in ``pieces``
        equal parts (default ``SUBDIVIDE``), each bounded from its midpoint. ``lip``: the Lipschitz
        constant at these scales (default ``p.lip``, which holds for every scale of the bed; scalar or
        (n,)). ``mid``: dmax - dmin - 2 err (n,) already computed at the intervals' midpoints, the middle
        piece's midpoint when ``pieces`` is odd (not evaluated again).

        Proof. Let w = (a_hi - a_lo) / pieces and c_k = a_lo + (k + 1/2) w. Every phi of the interval lies
        in a piece, within w / 2 of its c_k. V_p is ``lip``-Lipschitz in the direction at the scales si,
        sj (uniform field: ``distances.angle_lipschitz``; under a field, 2 L rho / (L - rho) with rho the
        scaled regions' circumradius sum: :meth:`scaled_lip`, or from the bed's largest scale), so
        V_p(phi) >= V_p(c_k) - lip w / 2 >= min_k [dmax_k - dmin_k - 2 err_k] - lip w / 2, the computed
        distances being within err_k of the exact ones; the pair's rounding budget is subtracted. An
        interval of 2 pi or more leaves the bound 0 (<= V_p)."""
        K = int(SUBDIVIDE if pieces is None else pieces)
        lip = p.lip if lip is None else lip
        n = len(a_lo)
        w = (a_hi - a_lo) / K
        ks = np.arange(K)
        if mid is not None and K % 2:
            ks = ks[ks != K // 2]
        ang = (a_lo[:, None] + (ks + 0.5) * w[:, None]).ravel()
        d = p.length * np.stack([np.cos(ang), np.sin(ang)], -1)
        rep = (lambda s: None if s is None else np.repeat(s, len(ks), axis=0))
        dmin, dmax, err = self.pair_values(p, d, rep(si), rep(sj))
        v = (dmax - dmin - 2 * err).reshape(n, len(ks)).min(axis=1)
        if len(ks) < K:
            v = np.minimum(v, mid)
        out = v - p.round - 0.5 * lip * w
        return np.where(a_hi - a_lo >= TWO_PI, 0.0, out)

    def _second_order(self, lo, hi, br, ang_lo, ang_hi, status, scales=None, centres=None, slides=None,
                      linear_scales=True, weights_out=None):
        """The mean-value (second-order) lower bound over boxes: :func:`.second_order.second_order`."""
        from .second_order import second_order

        return second_order(self, lo, hi, br, ang_lo, ang_hi, status, scales, centres, slides, linear_scales,
                            weights_out)


def split_sensitivities(P: Problem):
    """Heuristic per-dimension sensitivities (D,) for choosing the split axis (speed only, not bounds):
    :attr:`Problem.sens`, with the per-link weights :func:`split_scores` takes (``P.split_weights``,
    ``P.split_scale_weights``, set here)."""
    S = np.zeros(P.D)
    lips = np.array([p.lip if np.isfinite(p.lip) else 1.0 for p in P.pairs])
    w = P.weights[[p.link_index for p in P.pairs]]
    # per link, the weighted Lipschitz constants of its pairs: a box's angle spread link by link in
    # these units is what its input interval costs the bound (split_scores), the rotation's their sum
    P.split_weights = np.bincount([p.link_index for p in P.pairs], w * lips, len(P.links))
    S[0] = float(P.split_weights.sum()) + 1e-9
    if P.m:
        rng = np.random.default_rng(0)
        th = rng.uniform(0, TWO_PI, (256, P.m))
        amp = np.zeros(P.m)
        for br in P.branch_sets[:4]:
            base = P.lk.solve(th, np.array(br, int))
            a0 = P.lk.link_angles(base.pos)
            for k in range(P.m):
                th2 = th.copy()
                th2[:, k] += 1e-6
                s2 = P.lk.solve(th2, np.array(br, int))
                a1 = P.lk.link_angles(s2.pos)
                ok = base.ok & s2.ok
                if ok.any():
                    da = np.abs(((a1 - a0 + np.pi) % TWO_PI - np.pi)[ok]) / 1e-6
                    dv = da[:, [p.link_index for p in P.pairs]] * (w * lips)
                    amp[k] = max(amp[k], float(np.percentile(dv.sum(1), 90)))
        S[1:1 + P.m] = amp + 1e-9
    # per link, its pairs' part of the scales' cost (the offset's axes: split_scores with contenders)
    P.split_scale_weights = np.bincount([p.link_index for p in P.pairs],
                                        [2 * (P.rho[p.i] + P.rho[p.j]) for p in P.pairs], len(P.links))
    tot = float(P.split_scale_weights.sum())
    if P.tau:  # every scale moves by d tau
        S[P.D - 1] = tot + 1e-9
    elif not P.uniform and not P.corner:
        # per-axis rate of change of the field's scales, sampled over the bed
        rng = np.random.default_rng(1)
        pts = rng.uniform(0, 1, (512, 2)) * np.array(P.bed)
        h = 1e-3 * max(P.bed)
        base = P.field.scale(pts)
        for k in range(2):
            dp = np.zeros(2)
            dp[k] = h
            rate = float(np.max(np.abs(P.field.scale(pts + dp) - base))) / h
            S[P.D - 2 + k] = tot * rate + 1e-9
    return S


SPLIT_RESOLUTION = 1e-12
"""Relative width (of the axis' domain) below which :func:`split_scores` no longer splits an axis."""


def contenders(W, per_link, value_c, lb):
    """For a max objective, per box and link (B, nl), 1.0 for the links whose widths can raise the box's
    bound ``lb`` (B,), 0.0 for the others: the links of the bound's own weights ``W`` (from
    :func:`.second_order.second_order`, NaN rows where it does not apply) and those that may exceed
    ``lb`` somewhere in the box (the value at the centre ``value_c`` plus the first-order slack
    ``value_c`` - ``per_link``, mirrored above it). A link below the bound everywhere cannot raise it,
    so :func:`split_scores` counts only the contenders' widths (speed only: which axis a box is split
    along; other objectives count every link with its weight)."""
    up = (2.0 * value_c - per_link >= lb[:, None]) | (np.isfinite(W) & (W > 0.0))
    up[np.arange(len(up)), np.argmax(per_link, axis=1)] = True
    return up.astype(float)


def split_scores(P: Problem, lo, hi, fr=None, links=None):
    """Per box and axis (B, D), what the axis' width costs the bound; the search bisects the largest
    (speed only: every split is valid), and halves its score for the next split of the same round
    (:func:`.search.split_boxes`). The cost is the static sensitivities :attr:`Problem.sens` times the
    widths. With the box's frame
    ``fr`` (:meth:`Problem.box_frame`), the input angle of a one-input linkage costs instead the links'
    angle spread over the box (the interval kinematics) in the rotation's units
    (:attr:`Problem.split_weights`, per link; the rotation's cost is its width times their sum). Near a
    toggle the spread shrinks like the square root of the input's width, not linearly, and a static rate
    there splits the rotation again and again while the input's loss dominates. An axis split down to
    the rounding of its coordinates (:data:`SPLIT_RESOLUTION`) gains nothing more (the intervals'
    padding stays): the others then. ``links`` (B, nl, from :func:`contenders`; None: all): the links
    whose widths count, each axis' cost then their share of it (a max whose largest link is the ground
    link, whose angle is the rotation alone, gains nothing from splitting the input: random field
    four-bar 22's live boxes were split along it nearly half the time)."""
    w = hi - lo
    score = w * P.sens
    sw = P.split_weights
    if links is not None:
        share = (links @ sw) / max(float(sw.sum()), 1e-300)
        score[:, 0] *= share
        score[:, 1:1 + P.m] *= share[:, None]
        if not P.uniform and not P.corner:
            tot = max(float(P.split_scale_weights.sum()), 1e-300)
            score[:, 1 + P.m:] *= ((links @ P.split_scale_weights) / tot)[:, None]
        sw = links * sw
    if fr is not None and P.m == 1:
        spread = np.minimum(fr["ang_hi"] - fr["ang_lo"], TWO_PI)
        cost = np.einsum("bl,bl->b", spread, np.broadcast_to(sw, spread.shape))
        score[:, 1] = np.where(np.isfinite(cost), cost, score[:, 1])
    score = score + 1e-12 * w / (P.dhi - P.dlo)  # ties: the widest relative to its domain
    return np.where(w > SPLIT_RESOLUTION * (P.dhi - P.dlo), score, 0.0)
