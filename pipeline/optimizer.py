"""Certified optimal build pose: branch and bound over the pose variables.

Pose variables ``q = (psi, theta_1..theta_m[, x, y])``: the rotation of the whole mechanism on the bed,
the independent input angles (relative to the ground link), and, under a non-uniform field, the bed
position of the ground frame's origin (eliminated exactly under a linear field with star-shaped regions:
:attr:`Problem.corner`). The dyads' branch signs are a discrete variable: every allowed combination is
searched (one of each mirror pair where :func:`search_symmetries` proves them equivalent).

Objective (paper eq. 6): per link, the sum over its joint pairs of ``D_max - D_min``; then sum, max or a
weighted sum over all links (ground included).

Lower bounds over a box of pose variables (the best of them is kept; each is proved):
* the kinematics' conservative interval extension (joint boxes, link frame-angle intervals),
* first order, for each joint pair, ``V(phi_c, s_c) - Lip_phi * h_phi - 2 (rho_i ds_i + rho_j ds_j) - 2 err``:
  the variability at the middle of the pair's direction interval and of its joints' field-scale ranges
  (joint boxes clipped to the bed less its margin), with the exact Lipschitz constant of V in the
  direction angle (``distances.angle_lipschitz``) and the Hausdorff bound of scaling a region (rho is the
  region's circumradius),
* second order (:meth:`Problem._second_order`): smooth witness minorants of each V with the interval
  Jacobian of the link angles; for ``max`` per link and across the two largest links; with a Lagrangian
  term for the most nearly active link-angle limit,
* constraints classified on the box: surely infeasible boxes are pruned.
Upper bounds are actual poses (box centres) that close and meet every constraint.

Certificate: the search stops when ``UB - LB <= gap * UB``, a relative test with no absolute slack. Every
lower bound subtracts the distances' certified error and a rounding budget (``ROUND_FACTOR``); when that
budget exceeds ``SCALE_SHARE`` of the gap the spec is refused (:class:`ScaleError`). Infeasibility is proved
when every box is pruned; a search stopped by a limit says so (``Result.stop``, ``InfeasibleError.proved``).
"""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field as dc_field

import numpy as np

from . import distances
from .constraints import ConstraintSet
from .errors import InfeasibleError, KinematicsError, SpecError
from .kinematics import cos_range, sin_range

__all__ = ["optimize", "Result", "Problem", "evaluate_pose", "ScaleError"]

EPS = float(np.finfo(float).eps)
ROUND_FACTOR = 64.0
"""Rounding budget per pair: ``ROUND_FACTOR * eps * (L + rho_i + rho_j + bed)`` mm (a generous count of
the few dozen floating-point operations between a pose and its variability, each rounding by at most
eps times the magnitudes involved: link length, region size and, for reported positions, bed coordinates)."""
SCALE_SHARE = 0.1
"""The rounding budget may use at most this share of the requested gap, else the spec is refused."""


class ScaleError(SpecError):
    """A spec whose magnitudes double precision cannot certify to the requested gap (regions too small for
    the links, a bed too large for its regions): names the field."""

TWO_PI = 2.0 * np.pi
DEFAULT_TIME_LIMIT = 600.0
"""Default time limit of a search (s): generous; a stop before the gap is reported, never hidden."""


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


def star_shaped(R) -> bool:
    """True when the region is star-shaped about its nominal point (the origin): then s R grows with s
    (s R is contained in s' R for 0 < s <= s'). Boxes, circles and ellipses are (convex, centred); a polygon
    is when the origin lies in its kernel (on the inner side of every edge); a point set is not."""
    from .regions import BoxRegion, EllipseRegion, PolygonRegion

    if isinstance(R, (BoxRegion, EllipseRegion)):
        return True
    if isinstance(R, PolygonRegion):
        v = np.asarray(R.vertices, float)
        w = np.roll(v, -1, axis=0)
        area = float(np.sum(v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]))
        cr = (w[:, 0] - v[:, 0]) * (-v[:, 1]) - (w[:, 1] - v[:, 1]) * (-v[:, 0])
        return bool(np.all(cr * np.sign(area) >= 0.0))
    return False


def _point_set(R) -> np.ndarray | None:
    """The points whose set defines a polygonal region exactly (box corners, polygon vertices, points)."""
    from .regions import BoxRegion, PointsRegion, PolygonRegion

    if isinstance(R, BoxRegion):
        return np.asarray(R.hull(), float)
    if isinstance(R, PolygonRegion):
        return np.asarray(R.vertices, float)
    if isinstance(R, PointsRegion):
        return np.asarray(R.points, float)
    return None


def _same_set(a: np.ndarray, b: np.ndarray) -> bool:
    return sorted(map(tuple, np.round(a, 15).tolist())) == sorted(map(tuple, np.round(b, 15).tolist()))


def region_symmetries(R) -> tuple[bool, bool]:
    """(centrally symmetric, symmetric about the machine's x axis) for a region about its nominal point.
    Ellipses are centrally symmetric, and mirror symmetric when an axis lies along x (or a circle);
    polygonal regions when their point set equals its negation / its mirror image."""
    from .regions import EllipseRegion

    if isinstance(R, EllipseRegion):
        return True, R.a == R.b or abs(math.sin(2.0 * R.angle)) <= 1e-15
    pts = _point_set(R)
    if pts is None:
        return False, False
    return _same_set(pts, -pts), _same_set(pts, pts * np.array([1.0, -1.0]))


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
    round: float = 0.0  # rounding budget (mm) of this pair's variability


class Problem:
    """The optimization problem compiled from a mechanism: kinematics, pairs, constraints, bounds."""

    def __init__(self, mech, linkage, *, margin: float | None = None, same_layer=(), gap: float = 1e-6,
                 eliminate_offset: bool = True):
        self.mech = mech
        self.lk = linkage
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
                    self.pairs.append(p)
        self.rho = {j: float(mech.regions[j].circumradius) for j in self.joints}
        self.round_budget = float(sum(self.weights[p.link_index] * p.round for p in self.pairs))
        # pose-variable dimensions
        dims = [("psi", 0.0, TWO_PI)] + [(f"theta{k}", 0.0, TWO_PI) for k in range(self.m)]
        if not self.uniform and not self.corner:
            X, Y = self.bed
            dims += [("x", self.margin, X - self.margin), ("y", self.margin, Y - self.margin)]
        self.dims = dims
        self.D = len(dims)
        self.dlo = np.array([d[1] for d in dims])
        self.dhi = np.array([d[2] for d in dims])
        self.branch_sets = self._branch_sets()
        self.sens = self._sensitivities()
        self.gap = float(gap)
        if self.uniform:
            per_link = np.zeros((1, len(self.links)))
            for p in self.pairs:
                per_link[0, p.link_index] += p.global_lb
            self.check_scale(float(self._combine(per_link)[0]))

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
        if not self.uniform and not self.corner:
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
        if self.corner:
            pos = self.lk.place(sol.pos, q[:, 0], np.zeros((q.shape[0], 2)))
            return pos + self.corner_offset(pos)[:, None, :], np.asarray(sol.ok, bool)
        off = q[:, -2:] if not self.uniform else np.zeros((q.shape[0], 2))
        pos = self.lk.place(sol.pos, q[:, 0], off)
        return pos, np.asarray(sol.ok, bool)

    def corner_offset(self, pos):
        """Linear-field offset (K, 2) for turned ground-frame positions (K, J, 2): per axis, the joints'
        lowest coordinate on the margin where the gradient is positive, the highest where it is
        negative, the joints' extent centred where it is zero."""
        lo, hi = pos.min(axis=1), pos.max(axis=1)
        return self._corner(lo, lo, hi, hi)[0]

    def _corner(self, lo_min, lo_max, hi_min, hi_max):
        """Offset interval for joint extents whose lowest coordinate lies in [lo_min, lo_max] and highest in
        [hi_min, hi_max] (per axis, (K, 2)); the offset is non-increasing in both."""
        g = self.field.gradient
        m = self.margin
        X = np.array(self.bed)
        t_lo = np.where(g > 0, m - lo_max, np.where(g < 0, X - m - hi_max, 0.5 * X - 0.5 * (lo_max + hi_max)))
        t_hi = np.where(g > 0, m - lo_min, np.where(g < 0, X - m - hi_min, 0.5 * X - 0.5 * (lo_min + hi_min)))
        return t_lo, t_hi

    def objective_at(self, pos):
        """Objective (K,) in mm (the spec's weights), per-link variabilities and per-pair (dmin, dmax, err),
        from bed positions (K, J, 2)."""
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
            v, _, _ = self.objective_at(pk)
            if internal:
                v = v / self.wscale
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
        if self.corner:
            t_lo, t_hi = self._corner(blo.min(axis=1), bhi.min(axis=1), blo.max(axis=1), bhi.max(axis=1))
            blo = blo + t_lo[:, None, :]
            bhi = bhi + t_hi[:, None, :]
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
        bad, good = self.cons.classify(ang_lo, ang_hi, plo, phi_, blo, bhi, self.uniform or self.corner, centre)
        bad |= status == 0
        good &= status == 1
        # objective lower bound (first order) and, with a uniform field, the centres' values
        per_link = np.zeros((B, len(self.links)))
        value_c = np.zeros((B, len(self.links)))
        if not self.uniform:
            # bound tightening: a feasible pose has every joint inside the bed less its margin, so the
            # scales range over the joint boxes clipped to that rectangle (an empty clip is infeasible
            # and already classified as such)
            X, Y = self.bed
            inner_lo = np.array([self.margin, self.margin])
            inner_hi = np.array([X - self.margin, Y - self.margin])
            clo = np.clip(blo, inner_lo, inner_hi)
            chi = np.clip(bhi, inner_lo, inner_hi)
            s_lo, s_hi = self.field.scale_range(clo.reshape(-1, 2), chi.reshape(-1, 2))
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
            lb = dmax - dmin - 2 * err - p.round - p.lip * h - pen
            if self.uniform:
                lb = np.where(h >= math.pi, p.global_lb, np.maximum(lb, p.global_lb))
            else:
                lb = np.where(h >= math.pi, 0.0, np.maximum(lb, 0.0))
            per_link[:, p.link_index] += lb
        lb1 = self._combine(per_link)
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
        """Mean-value (second-order) lower bound of the objective over boxes.

        Per link l, V_l(q) >= sum_{p in l} [psi_p(phi_c) + psi_p'(phi_c) dphi_l - K_p dphi_l^2 / 2] with the
        witness functions psi_p <= V_p (fixed points of M, smooth, |psi''| <= K_p). For any weights W_l >= 0,
        sum_l W_l V_l(q) >= sum_l W_l F_l + lin(W) - sum_l W_l Q_l, where the linear term
        sum_l W_l A_l (dpsi + dalpha_l(theta)) is bounded with the interval enclosure of the link angles'
        Jacobian (mean value theorem) and dphi^2 with the angle intervals.

        * sum / weighted: W = the weights (the objective itself).
        * max: max_l V_l >= sum_l W_l V_l for every W in the simplex; the bound is the best of the single
          links (W = e_l) and of the mixture of the two links largest at the centre, whose weight is
          chosen by golden-section search (the bound is concave in W, and every W gives a valid bound).
          At a tie, where the optimum of a minimax sits, the mixture cancels the two links' slopes, so
          the bound stays second order there.

        Under a field the scales are held at the centre pose and the Hausdorff penalty of their change
        over the box (rho * ds per joint) is subtracted. Only for boxes where every configuration closes
        (status 1); -inf elsewhere. Every lower bound subtracts the pairs' rounding budget.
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
        n = len(idx)
        nl = len(self.links)
        Fl = np.zeros((n, nl))
        Sl = np.zeros((n, nl))
        Ql = np.zeros((n, nl))
        Pl = np.zeros((n, nl))
        Rl = np.zeros(nl)
        if scales is not None:
            # scales at the centre pose, and how far they can move over the box (Hausdorff penalty)
            s_lo, s_hi = scales[0][idx], scales[1][idx]
            if self.corner:
                bed = self.lk.place(pos, c[:, 0], np.zeros((len(c), 2)))
                bed = bed + self.corner_offset(bed)[:, None, :]
            else:
                bed = self.lk.place(pos, c[:, 0], c[:, -2:])
            s_c = self.field.scale(bed.reshape(-1, 2)).reshape(bed.shape)
            ds = np.maximum(s_hi - s_c, s_c - s_lo).max(axis=2)  # (B, J)
            for p in self.pairs:
                Pl[:, p.link_index] += 2.0 * (self.rho[p.i] * ds[:, p.ii] + self.rho[p.j] * ds[:, p.jj])
        if self.m:
            wlo, whi, valid = angle_jacobian_intervals(self.lk, ang_lo, ang_hi)
            ok &= valid
        for p in self.pairs:
            li = p.link_index
            phi = a_c[:, li] + c[:, 0] + p.offset
            if scales is None:
                val, slope, good = witness_terms(p.wit, phi)
            else:
                val, slope, good = witness_terms(p.wit, phi, s_c[:, p.ii], s_c[:, p.jj])
            ok &= good
            Fl[:, li] += val
            Sl[:, li] += slope
            # largest |dphi| over the box: angle interval vs the centre's angle (same 2 pi branch)
            mid = 0.5 * (ang_lo[:, li] + ang_hi[:, li])
            ac = a_c[:, li] + TWO_PI * np.round((mid - a_c[:, li]) / TWO_PI)
            dmax = np.maximum(ang_hi[:, li] - ac, ac - ang_lo[:, li]) + 0.5 * (hi[:, 0] - lo[:, 0])
            Ql[:, li] += 0.5 * p.wit.K * dmax ** 2
            Rl[li] += p.round
        hpsi = 0.5 * (hi[:, 0] - lo[:, 0])
        t = 0.5 * (hi[:, 1:1 + self.m] - lo[:, 1:1 + self.m])

        def bound(W, Fl=Fl, Sl=Sl, lam=None):
            """The bound for link weights W (n, nl) >= 0 (Fl, Sl: the links' witness values and slopes);
            ``lam`` (n,): multiplier of the most active link-angle constraint (see below)."""
            A = W * Sl
            if lam is not None:
                A = A + lam[:, None] * Cg
            lin = -np.abs(A.sum(1)) * hpsi
            if self.m:
                glo = np.einsum("bl,blk->bk", A, np.where(A[..., None] >= 0, wlo, whi))
                ghi = np.einsum("bl,blk->bk", A, np.where(A[..., None] >= 0, whi, wlo))
                lin += np.sum(np.minimum.reduce([glo * -t, glo * t, ghi * -t, ghi * t]), axis=1)
            val = ((W * (Fl - Ql - Pl)).sum(1) + lin) - W @ Rl
            return val if lam is None else val - lam * g_c

        if self.kind != "max":
            lb = bound(np.broadcast_to(self.weights, (n, nl)))
        else:
            eye = np.eye(nl)
            lb = np.max(np.stack([bound(np.broadcast_to(eye[l], (n, nl))) for l in range(nl)]), axis=0)
            if nl > 1:
                order = np.argsort(-Fl, axis=1)
                e1, e2 = eye[order[:, 0]], eye[order[:, 1]]
                g = 0.5 * (math.sqrt(5.0) - 1.0)

                def mix(x):
                    return bound(x[:, None] * e1 + (1.0 - x[:, None]) * e2)

                a_, b_ = np.zeros(n), np.ones(n)
                x1, x2 = b_ - g, a_ + g
                f1, f2 = mix(x1), mix(x2)
                best = np.maximum(f1, f2)
                for _ in range(24):
                    up = f1 < f2  # the maximum lies in [x1, b]
                    a_ = np.where(up, x1, a_)
                    b_ = np.where(up, b_, x2)
                    xn = np.where(up, a_ + g * (b_ - a_), b_ - g * (b_ - a_))
                    fn = mix(xn)
                    x1, f1, x2, f2 = (np.where(up, x2, xn), np.where(up, f2, fn),
                                      np.where(up, xn, x1), np.where(up, fn, f1))
                    best = np.maximum(best, fn)
                lb = np.maximum(lb, best)
        # Lagrangian term for the link-angle limits. Where the optimum lies on a limit the objective's slope
        # does not vanish there and a plain bound stays first order. For a feasible pose g(q) >= 0, so
        # F(q) >= F(q) - lam g(q) for every lam >= 0. Over a box whose angle difference x = phi_a + off_a -
        # phi_b - off_b stays inside one half turn (2 pi k, 2 pi k + pi) or (2 pi k - pi, 2 pi k), the
        # unsigned angle is sigma (x - 2 pi k), linear in the two links' angles (psi cancels), so
        # g(q) = g(c) + s (dphi_a - dphi_b) exactly (s = sigma for a minimum, -sigma for a maximum): the
        # term enters the same mean-value bound as extra slopes -lam s, +lam s and a constant -lam g(c).
        # One term per box (the most nearly active), lam by golden-section search on [0, 2 sum |slopes|]
        # (the bound is concave in lam; every lam >= 0 gives a valid bound for the feasible poses, and
        # infeasible poses do not count).
        if self.cons.active_angles and ok.any():
            C = self.cons
            xc = a_c[:, C._ta] + C._oa - a_c[:, C._tb] - C._ob
            xlo = ang_lo[:, C._ta] + C._oa - ang_hi[:, C._tb] - C._ob
            xhi = ang_hi[:, C._ta] + C._oa - ang_lo[:, C._tb] - C._ob
            k0 = np.floor(xlo / math.pi)
            one = (xhi < (k0 + 1) * math.pi) & (xlo > k0 * math.pi)  # strictly inside one half turn
            sigma = np.where(k0 % 2 == 0, 1.0, -1.0)  # even half turn: |wrap x| grows with x
            u_c = np.abs((xc + math.pi) % TWO_PI - math.pi)
            cand = []
            if C.min_angle > 0.0:
                cand.append((u_c - C.min_angle, sigma))
            if C.max_angle < math.pi:
                cand.append((C.max_angle - u_c, -sigma))
            gs = np.concatenate([g_ for g_, _ in cand], axis=1)
            ss = np.concatenate([s_ for _, s_ in cand], axis=1)
            valid = np.concatenate([one] * len(cand), axis=1)
            gs_m = np.where(valid, np.abs(gs), np.inf)
            kk = np.argmin(gs_m, axis=1)
            use = ok & np.isfinite(gs_m[np.arange(n), kk])
            if use.any():
                nt = len(C._ta)
                term = kk % nt
                sg = ss[np.arange(n), kk]
                Cg = np.zeros((n, nl))
                np.add.at(Cg, (np.arange(n), C._ta[term]), -sg)
                np.add.at(Cg, (np.arange(n), C._tb[term]), sg)
                g_c = np.where(use, gs[np.arange(n), kk], 0.0)
                Wl = (np.broadcast_to(self.weights, (n, nl)) if self.kind != "max"
                      else np.eye(nl)[np.argmax(Fl, axis=1)])
                top = 2.0 * np.sum(np.abs(Wl * Sl), axis=1) + 1e-300
                g = 0.5 * (math.sqrt(5.0) - 1.0)
                a_, b_ = np.zeros(n), top
                x1, x2 = b_ - g * (b_ - a_), a_ + g * (b_ - a_)
                f1, f2 = bound(Wl, lam=x1), bound(Wl, lam=x2)
                best = np.maximum(f1, f2)
                for _ in range(30):
                    up = f1 < f2
                    a_ = np.where(up, x1, a_)
                    b_ = np.where(up, b_, x2)
                    xn = np.where(up, a_ + g * (b_ - a_), b_ - g * (b_ - a_))
                    fn = bound(Wl, lam=xn)
                    x1, f1, x2, f2 = (np.where(up, x2, xn), np.where(up, f2, fn),
                                      np.where(up, xn, x1), np.where(up, fn, f1))
                    best = np.maximum(best, fn)
                lb = np.where(use, np.maximum(lb, best), lb)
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
    stop: str = "gap reached"  # why the search ended: "gap reached", or the limit that stopped it

    def to_json(self) -> dict:
        return pose_json(self)


def optimize(mech, gap: float = 1e-6, *, linkage=None, margin: float | None = None, same_layer=(),
             max_boxes: int = 50_000_000, batch: int = 512, time_limit: float | None = DEFAULT_TIME_LIMIT,
             deadline: float | None = None, progress=None, symmetries: bool = True,
             workers: int | None = None) -> Result:
    """Certified global minimum of the objective over all feasible build poses of ``mech``.

    ``gap``: the relative optimality gap to certify. ``margin`` raises the bed margin (the build passes
    the outline's half width so every outline fits). ``same_layer``: [(link_a, link_b, r_a, r_b,
    clearance)] pairs of links printed in one layer, which must keep ``clearance`` between their outlines
    (hulls of discs of radius r at their joints), as data from the caller (the fabrication decides them:
    :func:`pipeline.layers.same_layer_pairs`); none by default. ``progress(best, lower_bound, boxes)`` is called
    after every round (for progress bars). Raises InfeasibleError when no pose is feasible (``proved``
    True when the search showed every box infeasible, False when a limit stopped it first) and ScaleError
    when double precision cannot carry the requested gap at the spec's magnitudes. ``symmetries``: use the
    exact symmetries of :func:`search_symmetries` to search less (False: search everything). ``workers``:
    processes that evaluate the boxes of a large round in parallel (default: the machine's cores, at most 4;
    1: none). Boxes are independent, so the result does not depend on it; workers are forked (numpy only,
    no OCCT) and get only the boxes' corners.

    Time: ``time_limit`` (seconds, None for none) counts from this call; ``deadline`` (a
    ``time.monotonic()`` instant) lets a command apply one limit to all its work, set-up included. The
    search stops at the earlier of the two and the result then says ``certified`` False, the gap reached
    and ``stop`` (why).

    Certificate: the search stops when ``UB - LB <= gap * UB`` with no absolute slack. Every lower bound
    subtracts the distances' certified error and a rounding budget (``ROUND_FACTOR``), so LB is a proved
    bound in floating point; weights are normalised by a power of two, so their magnitude is immaterial.
    """
    from .kinematics import Linkage

    t0 = time.perf_counter()
    stop_at = math.inf if time_limit is None else time.monotonic() + float(time_limit)
    if deadline is not None:
        stop_at = min(stop_at, float(deadline))
    try:
        lk = linkage or _parametrization(mech, Linkage)
    except KinematicsError as err:  # name the file, like every other bad-input message
        raise KinematicsError(f"{getattr(mech, 'source', mech.name)}: links: {err}", err.links) from err
    P = Problem(mech, lk, margin=margin, same_layer=same_layer, gap=gap)
    all_optima = P.m == 0 and P.uniform
    D = P.D
    # initial grid, per branch set over the input domain that keeps the working range on its circuit
    splits = [16] + [16] * P.m + [4] * (P.D - 1 - P.m)
    cells = np.array(list(itertools.product(*[range(s) for s in splits])))
    domains = circuit_domains(P)
    sym = search_symmetries(P) if symmetries else []
    P.symmetries = sym
    for bi, dom in enumerate(domains):
        if dom is None:
            continue
        if "half-turn" in sym:
            dom[1][0] = math.pi
        if "mirror" in sym and P.branch_sets[bi] and P.branch_sets[bi][0] < 0:
            domains[bi] = None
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
    pool = _Pool(P, workers)
    try:
        return _search(P, mech, LO, HI, BR, pool, gap=gap, all_optima=all_optima, max_boxes=max_boxes,
                       batch=batch, time_limit=time_limit, deadline=deadline, stop_at=stop_at, t0=t0,
                       progress=progress)
    finally:
        pool.close()


class _Pool:
    """Forked worker processes evaluating chunks of boxes (``_eval``) for one Problem; a no-op with one
    worker or where fork is unavailable. Rounds under ``min_boxes`` boxes stay in this process."""

    min_boxes = 1024

    def __init__(self, P: Problem, workers: int | None):
        import os

        self.n = min(4, os.cpu_count() or 1) if workers is None else int(workers)
        self.pool = None
        self.P = P

    def _start(self):
        """Fork the workers (lazily: small searches never pay for them). They inherit the Problem."""
        import multiprocessing as mp

        global _WORKER_PROBLEM
        if "fork" not in mp.get_all_start_methods():
            self.n = 1
            return
        _WORKER_PROBLEM = self.P
        try:
            self.pool = mp.get_context("fork").Pool(self.n)
        finally:
            _WORKER_PROBLEM = None

    def eval(self, P: Problem, LO, HI, BR):
        if self.n <= 1 or len(LO) < self.min_boxes:
            return _eval(P, LO, HI, BR)
        if self.pool is None:
            self._start()
            if self.pool is None:
                return _eval(P, LO, HI, BR)
        parts = np.array_split(np.arange(len(LO)), self.n)
        res = self.pool.map(_eval_worker, [(LO[k], HI[k], BR[k]) for k in parts])
        return np.concatenate([r[0] for r in res]), np.concatenate([r[1] for r in res])

    def close(self):
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
            self.pool = None


_WORKER_PROBLEM = None  # the Problem a forked worker inherits (set only while the pool forks)


def _eval_worker(args):
    return _eval(_WORKER_PROBLEM, *args)


def _search(P, mech, LO, HI, BR, pool, *, gap, all_optima, max_boxes, batch, time_limit, deadline, stop_at,
            t0, progress):
    """The branch-and-bound loop of :func:`optimize` (see there)."""
    D = P.D
    # the initial grid in chunks, within the time limit (boxes not reached keep the bound -inf)
    LB = np.full(len(LO), -np.inf)
    UBX = np.full(len(LO), np.inf)
    for s0 in range(0, len(LO), 1024):
        if time.monotonic() > stop_at:
            break
        k = slice(s0, s0 + 1024)
        LB[k], UBX[k] = pool.eval(P, LO[k], HI[k], BR[k])
    keep = LB < np.inf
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
    stop = ""
    pruned_lb = np.inf  # smallest lower bound among boxes pruned by the incumbent
    scale_checked = P.uniform
    last_round = 0.0
    while True:
        if np.isfinite(ub):
            if not scale_checked:
                P.check_scale(ub)  # the optimum is at most ub: refuse when rounding would eat the gap
                scale_checked = True
            # prune at half the gap so that a later, better incumbent still certifies the pruned boxes
            eps = 0.5 * gap * abs(ub)
            cut = ub if all_optima else ub - eps
            keep = LB <= cut
            if not keep.all():
                pruned_lb = min(pruned_lb, float(np.min(LB[~keep])))
            LO, HI, BR, LB, UBX = LO[keep], HI[keep], BR[keep], LB[keep], UBX[keep]
        glb = min(float(np.min(LB)) if len(LB) else np.inf, pruned_lb, ub)
        if progress is not None:
            progress(ub * P.wscale, glb * P.wscale, nbox)
        if np.isfinite(ub) and ub - glb <= gap * abs(ub):
            if not all_optima or np.all(UBX - LB <= gap * abs(ub)):
                certified = True
                stop = "gap reached"
                break
        if not len(LB):
            stop = "every box pruned"
            break
        if nbox >= max_boxes:
            stop = f"box limit ({max_boxes} boxes) reached"
            break
        # stop when the next round would likely end past the limit (a round's cost is about the last one's)
        if time.monotonic() + last_round > stop_at:
            stop = "time limit reached" + (f" ({time_limit:g} s)" if time_limit is not None and deadline is None else "")
            break
        # choose boxes to split
        round_t0 = time.monotonic()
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
        lb2, ubx2 = pool.eval(P, lo2, hi2, br2)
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
        last_round = time.monotonic() - round_t0
        if last_round > 0.5 and batch > 32:  # keep rounds short so that a limit is met closely
            batch //= 2
    if best is None:
        src = getattr(mech, "source", mech.name)
        if not len(LB):
            err = InfeasibleError(f"{src}: {_infeasibility_message(P, nbox)}", obj=mech)
            err.proved = True
        else:
            err = InfeasibleError(f"{src}: {_infeasibility_message(P, nbox, proved=False, stop=stop)}", obj=mech)
            err.proved = False
        raise err
    glb = min(float(np.min(LB)) if len(LB) else np.inf, pruned_lb, ub)
    q, bi = best
    if ub - glb > 0.01 * gap * abs(ub):  # worth a few evaluations only when the bound is not already tight
        q, ub = _polish(P, q, P.branch_sets[bi], ub, (P.dhi - P.dlo) * 1e-4)
    res_gap = (ub - glb) / abs(ub) if ub > 0 else (0.0 if glb >= ub else math.inf)
    certified = certified or res_gap <= gap  # the polish may close the gap
    if certified:
        stop = "gap reached"
    pos = _final_positions(P, q, P.branch_sets[bi])
    res = Result(mech, P, q, P.branch_sets[bi], ub * P.wscale, glb * P.wscale, res_gap, certified, pos, nbox,
                 time.perf_counter() - t0, stop=stop)
    if all_optima:
        res.optima = _clusters(LO, HI, UBX, ub, gap, P.wscale)
    return res


def search_symmetries(P: Problem) -> list:
    """Exact symmetries of the objective and of the feasible set that let the search cover less.

    * "half-turn": uniform field, every region centrally symmetric: each M = R_j (+) (-R_i) is (M = -M), so
      D_min and D_max at -d equal those at d; turning the whole mechanism by pi changes no variability and
      no constraint (angles, spacings and the bed extent are invariant): psi in [0, pi] suffices.
    * "mirror": uniform field, every region symmetric about the machine's x axis, every link binary (its
      mirror image is the same link), the branch free and no working range: the mirror image of a pose
      about the x axis is a pose (all dyad signs flipped) with the same variabilities and constraint
      values, so the branch sets whose first dyad sign is -1 need no search (a full-turn working range is
      its own mirror image; a partial one is not, and keeps every branch).
    Single links keep the whole circle (every optimal orientation is listed)."""
    if not P.uniform or P.m == 0:
        return []
    cs, ms = zip(*(region_symmetries(P.mech.regions[j]) for j in P.joints))
    out = []
    if all(cs):
        out.append("half-turn")
    binary = all(len(P.mech.links[n].joints) == 2 for n in P.links)
    if (all(ms) and binary and P.lk.dyads and getattr(P.mech, "branch", None) is None
            and (getattr(P, "motion_range_deg", None) is None
                 or P.motion_range_deg[1] - P.motion_range_deg[0] >= 360.0)):
        out.append("mirror")
    return out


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
        v = P.evaluate_points(cand, br, internal=True)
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
            UBX[live] = P.evaluate_points(0.5 * (LO[live] + HI[live]), br, internal=True)
    return LB, UBX


def _clusters(LO, HI, UBX, ub, gap, wscale=1.0):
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
        if val[k] <= ub + gap * abs(ub):
            out.append({
                "angle_deg": float(np.degrees(0.5 * (lo[k] + hi[k])) % 360.0),
                "from_deg": float(np.degrees(lo[g[0]])), "to_deg": float(np.degrees(hi[g[-1]])),
                "value": float(val[k]) * wscale,
            })
    return out


def _final_positions(P: Problem, q, br) -> dict:
    pos, ok = P.poses(q[None, :], br)
    pos = pos[0]
    if P.uniform:
        centre = 0.5 * (pos.min(0) + pos.max(0))
        pos = pos - centre + 0.5 * np.array(P.bed)
    return {j: (float(pos[k, 0]), float(pos[k, 1])) for k, j in enumerate(P.joints)}


def _infeasibility_message(P: Problem, boxes: int = 0, proved: bool = True, stop: str = "") -> str:
    """Which constraint no pose meets, how close the best sampled pose comes, and whether infeasibility is
    proved (the search showed every one of its ``boxes`` surely infeasible) or not (a limit stopped it)."""
    how = (f" (proved: all {boxes} boxes of the search are infeasible)" if proved else
           f" (NOT proved infeasible: {stop or 'the search stopped'} after {boxes} boxes without a feasible pose)")
    reason = _infeasibility_reason(P)
    if not proved and reason.startswith("constraints: no feasible pose: the constraints cannot be met together"):
        reason = "constraints: no feasible pose found"  # nothing proved: claim nothing
    return reason + how


def _infeasibility_reason(P: Problem) -> str:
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
    if P.corner:
        sol = P.lk.solve(q[None, 1:1 + P.m], np.asarray(res.branches, int))
        turned = P.lk.place(sol.pos, q[0], np.zeros((1, 2)))
        pose["offset"] = [float(v) for v in P.corner_offset(turned)[0]]
        pose["placement"] = "pushed against the linear field's gradient to the bed margin (exact: every scale is smallest there)"
    elif not P.uniform:
        pose["offset"] = [float(q[-2]), float(q[-1])]
    else:
        pose["placement"] = "joints' bounding box centred on the bed (uniform field)"
    out = {
        "mechanism": res.mech.name,
        "joints": {j: [x, y] for j, (x, y) in res.positions.items()},
        "links": ev["links"],
        "objective": {"kind": P.kind, "value": ev["objective"], "lower_bound": res.lower_bound,
                      "gap": res.gap, "certified": res.certified, "stop": res.stop},
        "constraints": ev["constraints"],
        "pose": pose,
        "search": {"boxes": res.boxes, "seconds": res.seconds, "branch_sets": len(P.branch_sets),
                   "symmetries": list(getattr(P, "symmetries", [])), "stop": res.stop},
    }
    if res.optima:
        out["optimal_orientations"] = res.optima
    return out
