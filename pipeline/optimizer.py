"""Certified optimal build pose: branch and bound over the pose variables.

Pose variables ``q = (psi, theta_1..theta_m[, x, y])``: the rotation of the whole mechanism on the bed,
the independent input angles (relative to the ground link), and, under a non-uniform field, the bed
position of the ground frame's origin. The dyads' branch signs are a discrete variable: every allowed
combination is searched.

Objective (paper eq. 6): per link, the sum over its joint pairs of ``D_max - D_min``; then sum, max or a
weighted sum over all links (ground included).

Lower bounds over a box of pose variables come from
* the kinematics' conservative interval extension (joint boxes, link frame-angle intervals),
* for each joint pair, ``V(phi_c, s_c) - Lip_phi * h_phi - 2 (rho_i ds_i + rho_j ds_j) - 2 err``: the
  variability at the middle of the pair's direction interval and of its joints' field-scale ranges,
  with the exact Lipschitz constant of V in the direction angle (``distances.angle_lipschitz``) and the
  Hausdorff bound of scaling a region (rho is the region's circumradius),
* constraints classified on the box: surely infeasible boxes are pruned.
Upper bounds are actual poses (box centres) that close and meet every constraint.

The search stops when ``(UB - LB) <= gap * UB``: the returned pose is certified within the relative gap of
the global minimum over all feasible poses (up to floating-point rounding, which is far below the gap).
"""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field as dc_field

import numpy as np

from . import distances
from .constraints import ConstraintSet
from .errors import InfeasibleError, KinematicsError
from .kinematics import cos_range, sin_range

__all__ = ["optimize", "Result", "Problem", "evaluate_pose"]

TWO_PI = 2.0 * np.pi


# ------------------------------------------------------------------------------------------ geometry
def rotate_boxes(lo, hi, psi_lo, psi_hi):
    """Conservative axis-aligned boxes of ``R(psi) p`` for p in the boxes [lo, hi] (B, J, 2) and psi in
    [psi_lo, psi_hi] (B,): polar bounds (radius range, angle range) turned into a sector's box."""
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    near = np.where(lo > 0, lo, np.where(hi < 0, -hi, 0.0))
    far = np.maximum(np.abs(lo), np.abs(hi))
    rmin = np.hypot(near[..., 0], near[..., 1])
    rmax = np.hypot(far[..., 0], far[..., 1])
    corners = np.stack([lo, np.stack([hi[..., 0], lo[..., 1]], -1), hi, np.stack([lo[..., 0], hi[..., 1]], -1)], -2)
    centre = 0.5 * (lo + hi)
    a0 = np.arctan2(centre[..., 1], centre[..., 0])
    ac = np.arctan2(corners[..., 1], corners[..., 0])
    rel = (ac - a0[..., None] + np.pi) % TWO_PI - np.pi
    a_lo = a0 + rel.min(-1)
    a_hi = a0 + rel.max(-1)
    contains0 = rmin <= 0.0
    a_lo = np.where(contains0, 0.0, a_lo) + psi_lo[:, None]
    a_hi = np.where(contains0, TWO_PI, a_hi) + psi_hi[:, None]
    cmin, cmax = cos_range(a_lo, a_hi)
    smin, smax = sin_range(a_lo, a_hi)

    def ext(vmin, vmax):
        top = np.where(vmax >= 0, rmax * vmax, rmin * vmax)
        bot = np.where(vmin <= 0, rmax * vmin, rmin * vmin)
        return bot, top

    xlo, xhi = ext(cmin, cmax)
    ylo, yhi = ext(smin, smax)
    return np.stack([xlo, ylo], -1), np.stack([xhi, yhi], -1)


# ------------------------------------------------------------------------------------------ witnesses
def _hull2(pts):
    from .regions import convex_hull

    return convex_hull(pts)


def _kf(L, r):
    """Bound on |f''(phi)| for f = |L u(phi) + w|, |w| = r < L."""
    return L * r / (L - r) + L * L * r * r / (L - r) ** 3


class Witness:
    """Points of M = Rj (+) (-Ri) realising (or nearly) D_max and D_min at a joint vector d.

    Any fixed m in M gives |d + m| <= D_max(d) for every d, and any fixed m gives |d + m| >= D_min(d):
    so ``psi(phi) = |L u + m_max| - |L u + m_min| <= V(phi)`` everywhere, with equality at the point
    where the witnesses were taken. psi is smooth with |psi''| <= K, which gives second-order bounds.
    Polygonal regions: exact witnesses (hull vertex pairs for D_max, nearest point of each convex piece
    pair's Minkowski difference for D_min). Smooth regions: support-point iteration (valid points of M,
    optimal to rounding for ellipses).
    """

    def __init__(self, Ri, Rj, L, smax: float = 1.0):
        self.Ri, self.Rj, self.L = Ri, Rj, float(L)
        self.poly = (Ri.hull() is not None) and (Rj.hull() is not None)
        if self.poly:
            hi_, hj = Ri.hull(), Rj.hull()
            self.wmax = _hull2((hj[None, :, :] - hi_[:, None, :]).reshape(-1, 2))
            pieces = []
            for a in Ri.convex_pieces():
                for b in Rj.convex_pieces():
                    pieces.append(_hull2((b[None, :, :] - a[:, None, :]).reshape(-1, 2)))
            segs_a, segs_b = [], []
            for h in pieces:
                if len(h) == 1:
                    segs_a.append(h[0]); segs_b.append(h[0])
                else:
                    n = len(h)
                    rng = range(n) if n > 2 else range(1)
                    for k in rng:
                        segs_a.append(h[k]); segs_b.append(h[(k + 1) % n])
            self.sa = np.array(segs_a)
            self.sb = np.array(segs_b)
        rmax = (Ri.circumradius + Rj.circumradius) * smax
        self.K = 2 * _kf(self.L, rmax) if rmax < self.L else np.inf

    def _support_M(self, u):
        return self.Rj.support_point(u) - self.Ri.support_point(-u)

    def scaled(self, d, si, sj):
        """Witnesses in M(si, sj) = diag(sj) Rj (+) (-diag(si) Ri) for polygonal regions (K poses):
        D_max over all scaled hull-vertex pairs; D_min over vertex-to-edge feet between every pair of
        scaled convex pieces (Lemma 1.1). Each witness is ``diag(sj) r_j - diag(si) r_i`` for fixed
        points r of the unscaled regions, so it moves by at most rho_j |dsj| + rho_i |dsi| with the scales."""
        hi_, hj = self.Ri.hull(), self.Rj.hull()
        W = sj[:, None, None, :] * hj[None, None, :, :] - si[:, None, None, :] * hi_[None, :, None, :]
        W = W.reshape(len(d), -1, 2)
        v = d[:, None, :] + W
        k = np.argmax(np.einsum("kij,kij->ki", v, v), axis=1)
        mmax = W[np.arange(len(d)), k]
        best = np.full(len(d), np.inf)
        mmin = np.zeros_like(d)
        for A in self.Ri.convex_pieces():
            for Bp in self.Rj.convex_pieces():
                As = si[:, None, :] * A[None]          # (K, na, 2), joint i frame
                Bs = d[:, None, :] + sj[:, None, :] * Bp[None]  # (K, nb, 2), placed
                for P_, Q_, sign in ((As, Bs, 1.0), (Bs, As, -1.0)):
                    n = Q_.shape[1]
                    a = Q_
                    b = np.roll(Q_, -1, axis=1) if n > 1 else Q_
                    ab = b - a
                    den = np.einsum("kej,kej->ke", ab, ab)
                    den = np.where(den > 0, den, 1.0)
                    # every vertex of P_ against every edge of Q_
                    t = np.einsum("kvej,kej->kve", P_[:, :, None, :] - a[:, None, :, :], ab) / den[:, None, :]
                    t = np.clip(t, 0.0, 1.0)
                    foot = a[:, None, :, :] + t[..., None] * ab[:, None, :, :]
                    diff = foot - P_[:, :, None, :]   # from the vertex to its foot
                    dist = np.einsum("kvej,kvej->kve", diff, diff).reshape(len(d), -1)
                    kk = np.argmin(dist, axis=1)
                    dd = dist[np.arange(len(d)), kk]
                    # witness m with d + m = (point on placed Rj) - (point on Ri)
                    vec = diff.reshape(len(d), -1, 2)[np.arange(len(d)), kk] * sign
                    upd = dd < best
                    best = np.where(upd, dd, best)
                    mmin = np.where(upd[:, None], vec - d, mmin)
        return mmax, mmin

    def __call__(self, d, si=None, sj=None):
        """(m_max, m_min) (K, 2) each, for joint vectors d (K, 2)."""
        if si is not None:
            if self.poly:
                return self.scaled(d, si, sj)
            return self._iterate(d, lambda u: sj * self.Rj.support_point(sj * u) - si * self.Ri.support_point(-si * u))
        if self.poly:
            v = d[:, None, :] + self.wmax[None]
            k = np.argmax(np.einsum("kij,kij->ki", v, v), axis=1)
            mmax = self.wmax[k]
            ab = self.sb - self.sa
            den = np.einsum("ij,ij->i", ab, ab)
            den = np.where(den > 0, den, 1.0)
            t = np.einsum("kij,ij->ki", -d[:, None, :] - self.sa[None], ab) / den
            t = np.clip(t, 0.0, 1.0)
            foot = self.sa[None] + t[..., None] * ab[None]
            w = d[:, None, :] + foot
            k = np.argmin(np.einsum("kij,kij->ki", w, w), axis=1)
            mmin = foot[np.arange(len(d)), k]
            return mmax, mmin
        return self._iterate(d, self._support_M)

    @staticmethod
    def _iterate(d, support):
        """Support-point iteration: farthest and nearest points of a convex M (valid points of M)."""
        n = d / np.linalg.norm(d, axis=1, keepdims=True)
        u = n
        for _ in range(4):
            mmax = support(u)
            w = d + mmax
            u = w / np.linalg.norm(w, axis=1, keepdims=True)
        u = -n
        for _ in range(4):
            mmin = support(u)
            w = -d - mmin
            u = w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-300)
        return mmax, mmin


def witness_terms(wit: Witness, phi, si=None, sj=None):
    """psi(phi), psi'(phi) (K,) of the witness function at angles phi (K,) (scales si, sj under a field)."""
    L = wit.L
    u = np.stack([np.cos(phi), np.sin(phi)], -1)
    up = np.stack([-np.sin(phi), np.cos(phi)], -1)
    d = L * u
    mmax, mmin = wit(d, si, sj)
    a = d + mmax
    b = d + mmin
    na = np.linalg.norm(a, axis=1)
    nb = np.linalg.norm(b, axis=1)
    val = na - nb
    slope = L * (np.einsum("ki,ki->k", up, a) / na - np.einsum("ki,ki->k", up, b) / np.maximum(nb, 1e-300))
    ok = nb > 0.5 * L
    return val, slope, ok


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


class Problem:
    """The optimization problem compiled from a mechanism: kinematics, pairs, constraints, bounds."""

    def __init__(self, mech, linkage, *, margin: float | None = None, same_layer=()):
        self.mech = mech
        self.lk = linkage
        self.joints = list(linkage.joints)
        self.jindex = {j: k for k, j in enumerate(self.joints)}
        self.links = list(mech.links)
        self.field = mech.field
        self.uniform = bool(getattr(self.field, "uniform", True))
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
        self.weights = np.array([float((obj.weights or {}).get(n, 1.0)) if obj.kind == "weighted" else 1.0 for n in self.links])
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
                    dist = distances.PairDistance(Ri, Rj)
                    lip = self._angle_lip(Ri, Rj, L)
                    p = Pair(name, i, j, self.jindex[i], self.jindex[j], L, off, li, lip, 0.0, dist)
                    p.global_lb = self._global_lb(p)
                    p.wit = Witness(Ri, Rj, L, self.smax_bed)
                    self.pairs.append(p)
        self.rho = {j: float(mech.regions[j].circumradius) for j in self.joints}
        # pose-variable dimensions
        dims = [("psi", 0.0, TWO_PI)] + [(f"theta{k}", 0.0, TWO_PI) for k in range(self.m)]
        if not self.uniform:
            X, Y = self.bed
            dims += [("x", self.margin, X - self.margin), ("y", self.margin, Y - self.margin)]
        self.dims = dims
        self.D = len(dims)
        self.dlo = np.array([d[1] for d in dims])
        self.dhi = np.array([d[2] for d in dims])
        self.branch_sets = self._branch_sets()
        self.sens = self._sensitivities()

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

    def _global_lb(self, p: Pair) -> float:
        """A certified lower bound of the pair's variability over all directions (and scales)."""
        n = 2048
        phi = (np.arange(n) + 0.5) * (TWO_PI / n)
        d = p.length * np.stack([np.cos(phi), np.sin(phi)], -1)
        if self.uniform:
            dmin, dmax, err = self.pair_values(p, d)
            v = dmax - dmin - 2 * err
            lip = p.lip
            return float(np.min(v) - lip * math.pi / n) if np.isfinite(lip) else 0.0
        return 0.0

    def _branch_sets(self):
        """Every branch-sign combination the spec allows (all 2^n_dyads without ``branch:``)."""
        want = getattr(self.mech, "branch", None)
        return [tuple(int(v) for v in sg) for sg in self.lk.branch_combinations(want)] or [()]

    def _sensitivities(self):
        """Heuristic per-dimension sensitivities for choosing the split axis (speed only, not bounds)."""
        S = np.zeros(self.D)
        lips = np.array([p.lip if np.isfinite(p.lip) else 1.0 for p in self.pairs])
        w = self.weights[[p.link_index for p in self.pairs]]
        S[0] = float(np.sum(w * lips)) + 1e-9
        if self.m:
            rng = np.random.default_rng(0)
            th = rng.uniform(0, TWO_PI, (256, self.m))
            amp = np.zeros(self.m)
            for br in self.branch_sets[:4]:
                base = self.lk.solve(th, np.array(br, int))
                a0 = self.lk.link_angles(base.pos)
                for k in range(self.m):
                    th2 = th.copy()
                    th2[:, k] += 1e-6
                    s2 = self.lk.solve(th2, np.array(br, int))
                    a1 = self.lk.link_angles(s2.pos)
                    ok = base.ok & s2.ok
                    if ok.any():
                        da = np.abs(((a1 - a0 + np.pi) % TWO_PI - np.pi)[ok]) / 1e-6
                        dv = da[:, [p.link_index for p in self.pairs]] * (w * lips)
                        amp[k] = max(amp[k], float(np.percentile(dv.sum(1), 90)))
            S[1:1 + self.m] = amp + 1e-9
        if not self.uniform:
            # per-axis rate of change of the field's scales, sampled over the bed
            rng = np.random.default_rng(1)
            pts = rng.uniform(0, 1, (512, 2)) * np.array(self.bed)
            h = 1e-3 * max(self.bed)
            base = self.field.scale(pts)
            tot = sum(2 * (self.rho[p.i] + self.rho[p.j]) for p in self.pairs)
            for k in range(2):
                dp = np.zeros(2)
                dp[k] = h
                rate = float(np.max(np.abs(self.field.scale(pts + dp) - base))) / h
                S[self.D - 2 + k] = tot * rate + 1e-9
        return S

    # -------------------------------------------------------------- points
    def poses(self, q, br):
        """Joint positions (K, J, 2) in bed-frame orientation (uniform field: not yet centred) and ok."""
        q = np.atleast_2d(q)
        theta = q[:, 1:1 + self.m]
        sol = self.lk.solve(theta, np.asarray(br, int))
        off = q[:, -2:] if not self.uniform else np.zeros((q.shape[0], 2))
        pos = self.lk.place(sol.pos, q[:, 0], off)
        return pos, np.asarray(sol.ok, bool)

    def objective_at(self, pos):
        """Objective (K,), per-pair (dmin, dmax) lists, from bed positions (K, J, 2)."""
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
        return self._combine(per_link), per_link, detail

    def _combine(self, per_link):
        if self.kind == "max":
            return per_link.max(axis=1)
        return per_link @ self.weights

    def evaluate_points(self, q, br):
        pos, ok = self.poses(q, br)
        val = np.full(q.shape[0], np.inf)
        if ok.any():
            pk = pos[ok]
            ang = self.lk.link_angles(pk)
            feas = self.cons.feasible(pk, ang, self.uniform)
            v, _, _ = self.objective_at(pk)
            vv = np.where(feas, v, np.inf)
            val[np.flatnonzero(ok)] = vv
        return val

    # -------------------------------------------------------------- boxes
    def evaluate_boxes(self, lo, hi, br):
        """Lower bounds (B,), surely-infeasible (B,), surely-feasible (B,) for boxes of one branch set."""
        B = lo.shape[0]
        th_lo, th_hi = lo[:, 1:1 + self.m], hi[:, 1:1 + self.m]
        iv = self.lk.intervals(th_lo, th_hi, np.asarray(br, int))
        status = np.asarray(iv.status)
        ang_lo = np.asarray(iv.ang_lo, float)
        ang_hi = np.asarray(iv.ang_hi, float)
        plo = np.asarray(iv.pos_lo, float)
        phi_ = np.asarray(iv.pos_hi, float)
        blo, bhi = rotate_boxes(plo, phi_, lo[:, 0], hi[:, 0])
        if not self.uniform:
            blo = blo + lo[:, None, -2:]
            bhi = bhi + hi[:, None, -2:]
        # the box centres' configurations: for the incumbent, the lower bounds and the same-layer rule
        cq = 0.5 * (lo + hi)
        cs = self.lk.solve(cq[:, 1:1 + self.m], np.asarray(br, int))
        cok = np.asarray(cs.ok, bool)
        cpos = np.where(cok[:, None, None], np.asarray(cs.pos, float), 0.0)
        a_c = self.lk.link_angles(cpos)
        centre = (np.asarray(cs.pos, float), cok) if self.cons.same_layer else None
        bad, good = self.cons.classify(ang_lo, ang_hi, plo, phi_, blo, bhi, self.uniform, centre)
        bad |= status == 0
        good &= status == 1
        # objective lower bound (first order) and, with a uniform field, the centres' values
        per_link = np.zeros((B, len(self.links)))
        value_c = np.zeros((B, len(self.links)))
        if not self.uniform:
            s_lo, s_hi = self.field.scale_range(blo.reshape(-1, 2), bhi.reshape(-1, 2))
            s_lo = s_lo.reshape(B, -1, 2)
            s_hi = s_hi.reshape(B, -1, 2)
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
            d = p.length * np.stack([np.cos(c), np.sin(c)], -1)
            dmin, dmax, err = self.pair_values(p, d, si, sj)
            value_c[:, p.link_index] += dmax - dmin
            lb = dmax - dmin - 2 * err - p.lip * h - pen
            if self.uniform:
                lb = np.where(h >= math.pi, p.global_lb, np.maximum(lb, p.global_lb))
            else:
                lb = np.where(h >= math.pi, 0.0, np.maximum(lb, 0.0))
            per_link[:, p.link_index] += lb
        lb1 = self._combine(per_link)
        if self.kind != "max":
            extra = None if self.uniform else (s_lo, s_hi)
            lb1 = np.maximum(lb1, self._second_order(lo, hi, br, ang_lo, ang_hi, status, extra,
                                                     centres=(cq, cok, cpos, a_c)))
        ubx = None
        if self.uniform:
            # centre values: feasible closing centres are actual poses (the field does not matter)
            ubx = np.full(B, np.inf)
            if cok.any():
                k = np.flatnonzero(cok)
                pb = self.lk.place(cpos[k], cq[k, 0], np.zeros((len(k), 2)))
                feas = self.cons.feasible(pb, self.lk.link_angles(pb), True)
                ubx[k] = np.where(feas, self._combine(value_c[k]), np.inf)
        return lb1, bad, good, ubx

    def _second_order(self, lo, hi, br, ang_lo, ang_hi, status, scales=None, centres=None):
        """Mean-value (second-order) lower bound of a sum objective over boxes (uniform field).

        F(q) >= sum_p w_p [psi_p(phi_c) + psi_p'(phi_c) dphi_p - K_p dphi_p^2 / 2] with the witness functions
        psi_p <= V_p; the linear term is sum_l A_l (dpsi + dalpha_l(theta)), bounded with the interval
        enclosure of the link angles' Jacobian (mean value theorem); dphi^2 with the angle intervals.
        Only for boxes where every configuration closes (status 1); -inf elsewhere.
        """
        from .kinematics import angle_jacobian_intervals

        B = lo.shape[0]
        out = np.full(B, -np.inf)
        idx = np.flatnonzero(status == 1)
        if not len(idx):
            return out
        lo, hi = lo[idx], hi[idx]
        ang_lo, ang_hi = ang_lo[idx], ang_hi[idx]
        if centres is not None:
            c, ok, pos, a_c = (x[idx] for x in centres)
            ok = ok.copy()
        else:
            c = 0.5 * (lo + hi)
            sol = self.lk.solve(c[:, 1:1 + self.m], np.asarray(br, int))
            ok = np.asarray(sol.ok, bool).copy()
            pos = np.where(ok[:, None, None], sol.pos, 0.0)
            a_c = self.lk.link_angles(pos)  # local frame angles at the centres
        pen = np.zeros(len(idx))
        if scales is not None:
            # scales at the centre pose, and how far they can move over the box (Hausdorff penalty)
            s_lo, s_hi = scales[0][idx], scales[1][idx]
            bed = self.lk.place(pos, c[:, 0], c[:, -2:])
            s_c = self.field.scale(bed.reshape(-1, 2)).reshape(bed.shape)
            ds = np.maximum(s_hi - s_c, s_c - s_lo).max(axis=2)  # (B, J)
            for p in self.pairs:
                pen += self.weights[p.link_index] * 2.0 * (self.rho[p.i] * ds[:, p.ii] + self.rho[p.j] * ds[:, p.jj])
        if self.m:
            wlo, whi, valid = angle_jacobian_intervals(self.lk, ang_lo, ang_hi)
            ok &= valid
        nl = len(self.links)
        A = np.zeros((len(idx), nl))
        F = np.zeros(len(idx))
        quad = np.zeros(len(idx))
        for p in self.pairs:
            li = p.link_index
            phi = a_c[:, li] + c[:, 0] + p.offset
            if scales is None:
                val, slope, good = witness_terms(p.wit, phi)
            else:
                val, slope, good = witness_terms(p.wit, phi, s_c[:, p.ii], s_c[:, p.jj])
            ok &= good
            w = self.weights[li]
            F += w * val
            A[:, li] += w * slope
            # largest |dphi| over the box: angle interval vs the centre's angle (same 2 pi branch)
            mid = 0.5 * (ang_lo[:, li] + ang_hi[:, li])
            ac = a_c[:, li] + TWO_PI * np.round((mid - a_c[:, li]) / TWO_PI)
            dmax = np.maximum(ang_hi[:, li] - ac, ac - ang_lo[:, li]) + 0.5 * (hi[:, 0] - lo[:, 0])
            quad += 0.5 * w * p.wit.K * dmax ** 2
        hpsi = 0.5 * (hi[:, 0] - lo[:, 0])
        lin = -np.abs(A.sum(1)) * hpsi
        if self.m:
            glo = np.einsum("bl,blk->bk", A, np.where(A[..., None] >= 0, wlo, whi))
            ghi = np.einsum("bl,blk->bk", A, np.where(A[..., None] >= 0, whi, wlo))
            t = 0.5 * (hi[:, 1:1 + self.m] - lo[:, 1:1 + self.m])
            lin += np.sum(np.minimum.reduce([glo * -t, glo * t, ghi * -t, ghi * t]), axis=1)
        lb = F + lin - quad - pen - 1e-12
        out[idx] = np.where(ok, lb, -np.inf)
        return out


# ------------------------------------------------------------------------------------------ search
@dataclass
class Result:
    """The certified optimum and everything the report needs."""

    mech: object
    problem: Problem
    q: np.ndarray
    branches: tuple
    value: float
    lower_bound: float
    gap: float
    certified: bool
    positions: dict
    boxes: int
    seconds: float
    optima: list = dc_field(default_factory=list)  # single link: every optimal orientation (deg)

    def to_json(self) -> dict:
        return pose_json(self)


def optimize(mech, gap: float = 1e-6, *, linkage=None, margin: float | None = None, same_layer=(),
             max_boxes: int = 3_000_000, batch: int = 512, time_limit: float = 120.0,
             progress=None) -> Result:
    """Certified global minimum of the objective over all feasible build poses of ``mech``.

    ``gap``: the relative optimality gap to certify. ``margin`` raises the bed margin (the build passes
    the outline's half width so every outline fits). ``same_layer``: [(link_a, link_b, r_a, r_b,
    clearance)] pairs of links printed in one layer, which must keep ``clearance`` between their outlines
    (hulls of discs of radius r at their joints), as data from the caller (the fabrication decides them:
    :func:`pipeline.layers.same_layer_pairs`); none by default. ``progress(best, lower_bound, boxes)`` is called
    after every round (for progress bars). Raises InfeasibleError when no pose is feasible.
    """
    from .kinematics import Linkage

    t0 = time.perf_counter()
    try:
        lk = linkage or _parametrization(mech, Linkage)
    except KinematicsError as err:  # name the file, like every other bad-input message
        raise KinematicsError(f"{getattr(mech, 'source', mech.name)}: links: {err}", err.links) from err
    P = Problem(mech, lk, margin=margin, same_layer=same_layer)
    all_optima = P.m == 0 and P.uniform
    D = P.D
    # initial grid, per branch set over the input domain that keeps the working range on its circuit
    splits = [16] + [16] * P.m + ([8, 8] if not P.uniform else [])
    cells = np.array(list(itertools.product(*[range(s) for s in splits])))
    domains = circuit_domains(P)
    LOs, HIs, BRs = [], [], []
    for bi, dom in enumerate(domains):
        if dom is None:
            continue
        dlo, dhi = dom
        axes = [np.linspace(dlo[k], dhi[k], splits[k] + 1) for k in range(D)]
        LOs.append(np.stack([axes[k][cells[:, k]] for k in range(D)], -1))
        HIs.append(np.stack([axes[k][cells[:, k] + 1] for k in range(D)], -1))
        BRs.append(np.full(len(cells), bi))
    if not LOs:
        raise InfeasibleError(f"{mech.source}: motion: the working range {P.motion_range_deg} deg of "
                              f"{P.motion_link} is not reachable on any circuit of the mechanism", obj=mech)
    LO, HI, BR = np.concatenate(LOs), np.concatenate(HIs), np.concatenate(BRs)
    LB, UBX = _eval(P, LO, HI, BR)
    keep = np.isfinite(LB)
    LO, HI, BR, LB, UBX = LO[keep], HI[keep], BR[keep], LB[keep], UBX[keep]
    ub = np.inf
    best = None
    nbox = len(keep)

    def update(lo, hi, br, ubx):
        nonlocal ub, best
        if len(ubx) and np.min(ubx) < ub:
            k = int(np.argmin(ubx))
            ub = float(ubx[k])
            best = (0.5 * (lo[k] + hi[k]), int(br[k]))

    update(LO, HI, BR, UBX)
    certified = False
    pruned_lb = np.inf  # smallest lower bound among boxes pruned by the incumbent
    while True:
        if np.isfinite(ub):
            # prune at half the gap so that a later, better incumbent still certifies the pruned boxes
            eps = 0.5 * gap * abs(ub)
            cut = ub + 1e-15 if all_optima else ub - eps
            keep = LB <= cut
            if not keep.all():
                pruned_lb = min(pruned_lb, float(np.min(LB[~keep])))
            LO, HI, BR, LB, UBX = LO[keep], HI[keep], BR[keep], LB[keep], UBX[keep]
        glb = min(float(np.min(LB)) if len(LB) else np.inf, pruned_lb, ub)
        if progress is not None:
            progress(ub, glb, nbox)
        if np.isfinite(ub) and ub - glb <= gap * abs(ub) + 1e-15:
            if not all_optima or np.all(UBX - LB <= gap * abs(ub) + 1e-15):
                certified = True
                break
        if not len(LB):
            break
        if nbox >= max_boxes or time.perf_counter() - t0 > time_limit:
            break
        # choose boxes to split
        if all_optima and np.isfinite(ub) and ub - glb <= gap * abs(ub):
            cand = np.flatnonzero(UBX - LB > gap * abs(ub))
            sel = cand[:batch]
        else:
            nsel = min(batch, len(LB))
            sel = np.argpartition(LB, nsel - 1)[:nsel] if nsel < len(LB) else np.arange(len(LB))
        lo, hi, br = LO[sel], HI[sel], BR[sel]
        w = (hi - lo)
        score = w * P.sens + 1e-12 * w / (P.dhi - P.dlo)
        ax = np.argmax(score, axis=1)
        n = len(sel)
        parts = 2 if n * 2 >= batch // 4 else 8  # few live boxes: split many ways, fewer rounds
        rows = np.arange(n)
        a0, a1 = lo[rows, ax], hi[rows, ax]
        lo2 = np.concatenate([lo] * parts)
        hi2 = np.concatenate([hi] * parts)
        for k in range(parts):
            lo2[k * n + rows, ax] = a0 + (a1 - a0) * (k / parts)
            hi2[k * n + rows, ax] = a0 + (a1 - a0) * ((k + 1) / parts)
        br2 = np.concatenate([br] * parts)
        lb2, ubx2 = _eval(P, lo2, hi2, br2)
        nbox += parts * n
        mask = np.ones(len(LB), bool)
        mask[sel] = False
        ok = np.isfinite(lb2)
        LO = np.concatenate([LO[mask], lo2[ok]])
        HI = np.concatenate([HI[mask], hi2[ok]])
        BR = np.concatenate([BR[mask], br2[ok]])
        LB = np.concatenate([LB[mask], lb2[ok]])
        UBX = np.concatenate([UBX[mask], ubx2[ok]])
        update(lo2[ok], hi2[ok], br2[ok], ubx2[ok])
    if best is None:
        raise InfeasibleError(f"{getattr(mech, 'source', mech.name)}: {_infeasibility_message(P)}", obj=mech)
    glb = min(float(np.min(LB)) if len(LB) else np.inf, pruned_lb, ub)
    q, bi = best
    if ub - glb > 0.01 * gap * abs(ub):  # worth a few evaluations only when the bound is not already tight
        q, ub = _polish(P, q, P.branch_sets[bi], ub, (P.dhi - P.dlo) * 1e-4)
    res_gap = (ub - glb) / abs(ub) if ub > 0 else 0.0
    pos = _final_positions(P, q, P.branch_sets[bi])
    res = Result(mech, P, q, P.branch_sets[bi], ub, glb, res_gap, certified, pos, nbox, time.perf_counter() - t0)
    if all_optima:
        res.optima = _clusters(LO, HI, UBX, ub, gap)
    return res


def circuit_domains(P: Problem, n: int = 1440):
    """Per branch set, the pose-variable box whose input interval is the circuit that carries the spec's
    working range (``motion.range_deg``), or None when that branch set cannot reach it (kinematic branch
    safety: a closed chain built on another circuit cannot reach its working poses without
    disassembly). Without a range, or with several inputs, every branch set keeps the whole domain."""
    full = [(P.dlo.copy(), P.dhi.copy()) for _ in P.branch_sets]
    P.motion_link, P.motion_range_deg = None, None
    mo = getattr(P.mech, "motion", None)
    rng = getattr(mo, "range_deg", None) if mo is not None else None
    if rng is None or P.m != 1 or P.lk.inputs[0].link != getattr(mo, "input", None):
        return full
    P.motion_link, P.motion_range_deg = mo.input, list(rng)
    r0, r1 = np.radians(rng[0]), np.radians(rng[1])
    th = np.arange(n) * (TWO_PI / n)
    out = []
    for bi, br in enumerate(P.branch_sets):
        ok = np.asarray(P.lk.solve(th[:, None], np.asarray(br, int)).ok, bool)
        if ok.all():
            out.append(full[bi])
            continue
        if r1 - r0 >= TWO_PI - 1e-9 or not ok.any():
            out.append(None)
            continue
        # closing runs, rotated so that index 0 is a non-closing sample
        s0 = int(np.flatnonzero(~ok)[0])
        okr = np.roll(ok, -s0)
        dom = None
        k = 0
        while k < n:
            if okr[k]:
                j = k
                while j < n and okr[j]:
                    j += 1
                a = (s0 + k - 1) * TWO_PI / n  # neighbouring non-closing samples bound the run
                b = (s0 + j) * TWO_PI / n
                for shift in (-TWO_PI, 0.0, TWO_PI, 2 * TWO_PI):
                    if a <= r0 + shift and r1 + shift <= b:
                        dom = (a, b)
                k = j
            else:
                k += 1
        if dom is None:
            out.append(None)
        else:
            lo, hi = P.dlo.copy(), P.dhi.copy()
            lo[1], hi[1] = dom
            out.append((lo, hi))
    return out


def _polish(P: Problem, q, br, value, step, iters: int = 16):
    """Pattern search from the incumbent: only ever improves the (feasible) value."""
    q = np.array(q, float)
    D = len(q)
    eye = np.eye(D)
    floor = 1e-9 * step
    for _ in range(iters):
        cand = np.concatenate([q + eye * step, q - eye * step])
        cand = np.clip(cand, P.dlo, P.dhi)
        v = P.evaluate_points(cand, br)
        k = int(np.argmin(v))
        if v[k] < value:
            q, value = cand[k], float(v[k])
        else:
            step = step / 4
            if np.all(step < floor):
                break
    return q, value


def _parametrization(mech, Linkage):
    """The linkage with inputs chosen for the search: for a Grashof four-bar, a link that fully rotates
    (its input angle then has no toggle, where the angles' Lipschitz constants blow up)."""
    lk = Linkage.from_mechanism(mech)
    g = lk.grashof() if lk.n_inputs == 1 else None
    if g is not None and g.cranks and getattr(mech, "branch", None) is None and lk.inputs[0].link not in g.cranks:
        lk = Linkage.from_mechanism(mech, prefer_inputs=[g.cranks[0]])
    return lk


def _eval(P: Problem, LO, HI, BR):
    """Lower bound (inf when surely infeasible) and centre value (inf when infeasible) of boxes."""
    LB = np.full(len(LO), np.inf)
    UBX = np.full(len(LO), np.inf)
    for bi, br in enumerate(P.branch_sets):
        idx = np.flatnonzero(BR == bi)
        if not len(idx):
            continue
        lb, bad, good, ubx = P.evaluate_boxes(LO[idx], HI[idx], br)
        lb = np.where(bad, np.inf, lb)
        LB[idx] = lb
        live = idx[~bad]
        if ubx is not None:
            UBX[live] = ubx[~bad]
        elif len(live):
            UBX[live] = P.evaluate_points(0.5 * (LO[live] + HI[live]), br)
    return LB, UBX


def _clusters(LO, HI, UBX, ub, gap):
    """Every optimal orientation of a single link: clusters of surviving psi intervals."""
    order = np.argsort(LO[:, 0])
    lo, hi, val = LO[order, 0], HI[order, 0], UBX[order]
    groups: list[list[int]] = []
    for k in range(len(lo)):
        if groups and lo[k] <= hi[groups[-1][-1]] + 1e-12:
            groups[-1].append(k)
        else:
            groups.append([k])
    # wrap-around: merge last and first if they touch at 2 pi
    if len(groups) > 1 and abs(hi[groups[-1][-1]] - TWO_PI) < 1e-12 and abs(lo[groups[0][0]]) < 1e-12:
        groups[0] = groups.pop() + groups[0]
    out = []
    for g in groups:
        k = g[int(np.argmin(val[g]))]
        if val[k] <= ub + gap * abs(ub) + 1e-15:
            out.append({
                "angle_deg": float(np.degrees(0.5 * (lo[k] + hi[k])) % 360.0),
                "from_deg": float(np.degrees(lo[g[0]])), "to_deg": float(np.degrees(hi[g[-1]])),
                "value": float(val[k]),
            })
    return out


def _final_positions(P: Problem, q, br) -> dict:
    pos, ok = P.poses(q[None, :], br)
    pos = pos[0]
    if P.uniform:
        centre = 0.5 * (pos.min(0) + pos.max(0))
        pos = pos - centre + 0.5 * np.array(P.bed)
    return {j: (float(pos[k, 0]), float(pos[k, 1])) for k, j in enumerate(P.joints)}


def _infeasibility_message(P: Problem) -> str:
    """Which constraint no pose meets, and how close the best sampled pose comes."""
    rng = np.random.default_rng(1)
    K = 20000
    best: dict = {}
    any_closed = False
    for br in P.branch_sets:
        q = np.column_stack([rng.uniform(P.dlo[k], P.dhi[k], K) for k in range(P.D)])
        pos, ok = P.poses(q, br)
        if not ok.any():
            continue
        any_closed = True
        ev = P.cons.evaluate(pos[ok], P.lk.link_angles(pos[ok]), P.uniform)
        for name, (val, lim, sense, sat) in ev.items():
            b = float(np.max(val)) if sense == ">=" else float(np.min(val))
            if name not in best:
                best[name] = (b, lim, sense)
            else:
                o = best[name][0]
                best[name] = ((max(o, b) if sense == ">=" else min(o, b)), lim, sense)
    if not any_closed:
        return "links: no pose closes the mechanism"
    worst = [(n, f"{n} (best sampled {v:.4g} vs limit {s} {lim:.4g})") for n, (v, lim, s) in best.items()
             if (s == ">=" and v < lim) or (s == "<=" and v > lim)]
    if worst:
        return f"{SPEC_FIELD.get(worst[0][0], 'constraints')}: no feasible pose: cannot meet " + ", ".join(w for _, w in worst)
    return "constraints: no feasible pose: the constraints cannot be met together (each alone can)"


SPEC_FIELD = {
    "min_link_angle": "constraints.min_link_angle_deg",
    "max_link_angle": "constraints.max_link_angle_deg",
    "min_joint_spacing": "constraints.min_joint_spacing",
    "bed_margin": "process.bed",
    "layer_non_crossing": "fabrication.layers",
}
"""The spec field each constraint comes from (for error messages)."""


# ------------------------------------------------------------------------------------------ output
def evaluate_pose(problem: Problem, positions: dict) -> dict:
    """Per-link and per-pair distances and constraint values at one pose given by bed positions."""
    P = problem
    pos = np.array([[positions[j] for j in P.joints]], float)
    val, per_link, detail = P.objective_at(pos)
    links = {}
    for li, name in enumerate(P.links):
        ps = [(p, detail[k]) for k, p in enumerate(P.pairs) if p.link_index == li]
        entry = {"joints": list(P.mech.links[name].joints)}
        if len(ps) == 1:
            p, (dmin, dmax, err) = ps[0]
            entry.update(nominal=p.length, d_min=float(dmin[0]), d_max=float(dmax[0]),
                         variability=float(dmax[0] - dmin[0]), error_bound=float(2 * err[0]))
        else:
            entry["pairs"] = [{"joints": [p.i, p.j], "nominal": p.length, "d_min": float(dmin[0]),
                               "d_max": float(dmax[0]), "variability": float(dmax[0] - dmin[0])}
                              for p, (dmin, dmax, err) in ps]
            entry["variability"] = float(per_link[0, li])
        links[name] = entry
    ang = P.lk.link_angles(pos)
    ev = P.cons.evaluate(pos, ang, P.uniform)
    cons = {n: {"value": float(v[0]), "limit": float(lim), "sense": s, "satisfied": bool(sat[0])}
            for n, (v, lim, s, sat) in ev.items()}
    return {"objective": float(val[0]), "links": links, "constraints": cons}


def pose_json(res: Result) -> dict:
    P = res.problem
    ev = evaluate_pose(P, res.positions)
    q = res.q
    inputs = {}
    for k, inp in enumerate(P.lk.inputs):
        inputs[getattr(inp, "link", f"input{k}")] = float(np.degrees(q[1 + k]) % 360.0)
    pos_row = np.array([res.positions[j] for j in P.joints], float)
    report = P.lk.branch_report(pos_row) if P.lk.dyads else {}
    pose = {
        "psi_deg": float(np.degrees(q[0]) % 360.0),
        "inputs_deg": inputs,
        "branches": report,
    }
    if P.lk.fourbar is not None and report:
        pose["branch"] = next(iter(report.values()))["name"]
    if not P.uniform:
        pose["offset"] = [float(q[-2]), float(q[-1])]
    else:
        pose["placement"] = "joints' bounding box centred on the bed (uniform field)"
    out = {
        "mechanism": res.mech.name,
        "joints": {j: [x, y] for j, (x, y) in res.positions.items()},
        "links": ev["links"],
        "objective": {"kind": P.kind, "value": ev["objective"], "lower_bound": res.lower_bound,
                      "gap": res.gap, "certified": res.certified},
        "constraints": ev["constraints"],
        "pose": pose,
        "search": {"boxes": res.boxes, "seconds": res.seconds, "branch_sets": len(P.branch_sets)},
    }
    if res.optima:
        out["optimal_orientations"] = res.optima
    return out
