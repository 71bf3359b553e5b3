"""Primitives of the optimizer's proved bounds: the rounding budget and scale refusal, exact box
rotation, region symmetries, and the witness minorants of a joint pair's variability (second order)."""
from __future__ import annotations

import math

import numpy as np

from ..errors import SpecError
from ..kinematics import cos_range, sin_range

__all__ = ["EPS", "ROUND_FACTOR", "SCALE_SHARE", "TWO_PI", "DEFAULT_TIME_LIMIT", "ScaleError", "rotate_boxes",
           "star_shaped", "axis_monotone", "angle_differences", "region_symmetries", "Witness", "witness_terms"]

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
    from ..regions import BoxRegion, EllipseRegion, PolygonRegion

    if isinstance(R, (BoxRegion, EllipseRegion)):
        return True
    if isinstance(R, PolygonRegion):
        v = np.asarray(R.vertices, float)
        w = np.roll(v, -1, axis=0)
        area = float(np.sum(v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]))
        cr = (w[:, 0] - v[:, 0]) * (-v[:, 1]) - (w[:, 1] - v[:, 1]) * (-v[:, 0])
        return bool(np.all(cr * np.sign(area) >= 0.0))
    return False


def axis_monotone(R) -> bool:
    """True when diag(t) r lies in the region for every point r of it and every t in [0, 1]^2: then
    diag(s) R grows with each axis scale (diag(s) R is contained in diag(s') R for 0 < s <= s'
    componentwise), which a per-axis field (the grid) needs for :attr:`Problem.monotone`. Circles and
    ellipses with an axis on x are (|diag(t) r|_A <= |r|_A); a convex polygon is when, for every vertex v,
    (v_x, 0) and (0, v_y) lie in it (diag(t) v is then in the rectangle spanned by 0, those two points and
    v, and diag(t) of a convex combination of vertices is the same combination of the diag(t) v);
    axis-aligned boxes are. Non-convex polygons and point sets are not claimed."""
    from ..regions import BoxRegion, EllipseRegion, PolygonRegion

    if isinstance(R, EllipseRegion):
        return R.a == R.b or abs(math.sin(2.0 * R.angle)) <= 1e-15
    if not isinstance(R, (BoxRegion, PolygonRegion)) or not R.convex:
        return False
    v = np.asarray(R.hull(), float)
    w = np.roll(v, -1, axis=0)
    area = float(np.sum(v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]))
    for q in (v * np.array([1.0, 0.0]), v * np.array([0.0, 1.0])):
        cr = ((w[None, :, 0] - v[None, :, 0]) * (q[:, None, 1] - v[None, :, 1])
              - (w[None, :, 1] - v[None, :, 1]) * (q[:, None, 0] - v[None, :, 0]))
        if not np.all(cr * np.sign(area) >= 0.0):
            return False
    return True


def _point_set(R) -> np.ndarray | None:
    """The points whose set defines a polygonal region exactly (box corners, polygon vertices, points)."""
    from ..regions import BoxRegion, PointsRegion, PolygonRegion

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
    from ..regions import EllipseRegion

    if isinstance(R, EllipseRegion):
        return True, R.a == R.b or abs(math.sin(2.0 * R.angle)) <= 1e-15
    pts = _point_set(R)
    if pts is None:
        return False, False
    return _same_set(pts, -pts), _same_set(pts, pts * np.array([1.0, -1.0]))


def same_region(Ra, Rb) -> bool:
    """Whether two regions are the same set about their nominal points (one kind, the same defining
    figures: an ellipse's axes and angle, a polygonal region's point set)."""
    from ..regions import EllipseRegion

    if Ra is Rb:
        return True
    if type(Ra) is not type(Rb):
        return False
    if isinstance(Ra, EllipseRegion):
        return (Ra.a, Ra.b, Ra.angle) == (Rb.a, Rb.b, Rb.angle)
    pa, pb = _point_set(Ra), _point_set(Rb)
    return pa is not None and pb is not None and _same_set(pa, pb)


def angle_differences(P, lo, hi, status, ang_lo, ang_hi, cok, a_c):
    """Enclosures (lo, hi) (B, n_terms) of the link-angle constraints' differences x = a_ta + off_a - a_tb -
    off_b over boxes of problem P, for :meth:`~pipeline.constraints.ConstraintSet.classify` (from
    :meth:`Problem.box_frame`); None when there are none (or no inputs, or sliders). The difference of the
    two links' angle intervals ignores that both follow the same inputs; where every configuration of a box
    closes (status 1) and the interval Jacobian is finite, the mean-value form is used where it is narrower:
    x moves continuously with the inputs along the box's segment from its centre, with dx/dtheta_k in [jlo_a
    - jhi_b, jhi_a - jlo_b] (:func:`~pipeline.kinematics.angle_jacobian_intervals`), so x lies within
    x(centre) +- sum_k max(|jlo|, |jhi|) t_k (t: the inputs' half-widths), up to a multiple of 2 pi, which
    the constraints (unsigned angles) do not see."""
    C = P.cons
    if not (C.active_angles and P.m) or P.line_terms:
        return None
    from ..kinematics import angle_jacobian_intervals

    dlo = ang_lo[:, C._ta] + C._oa - (ang_hi[:, C._tb] + C._ob)
    dhi = ang_hi[:, C._ta] + C._oa - (ang_lo[:, C._tb] + C._ob)
    k = np.flatnonzero((status == 1) & cok)
    if not len(k):
        return dlo, dhi
    wlo, whi, valid = angle_jacobian_intervals(P.lk, ang_lo[k], ang_hi[k])
    glo = wlo[:, C._ta] - whi[:, C._tb]
    ghi = whi[:, C._ta] - wlo[:, C._tb]
    t = 0.5 * (hi[k, 1:1 + P.m] - lo[k, 1:1 + P.m])
    spread = np.einsum("bnk,bk->bn", np.maximum(np.abs(glo), np.abs(ghi)), t)
    xc = a_c[k][:, C._ta] + C._oa - a_c[k][:, C._tb] - C._ob
    use = valid[:, None] & (2.0 * spread < dhi[k] - dlo[k])
    dlo, dhi = dlo.copy(), dhi.copy()
    dlo[k] = np.where(use, xc - spread, dlo[k])
    dhi[k] = np.where(use, xc + spread, dhi[k])
    return dlo, dhi


# ------------------------------------------------------------------------------------------ witnesses
def _hull2(pts):
    from ..regions import convex_hull

    return convex_hull(pts)


WITNESS_CHUNK = 512
"""Rows per chunk when choosing polygonal witnesses (speed only)."""


def _dot2(x, y):
    """x (K, 2) times y (S, 2) transposed, (K, S), as two outer products: no BLAS call, whose threads
    would compete with the search's worker processes."""
    return x[:, :1] * y[:, 0] + x[:, 1:] * y[:, 1]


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
            # the choice of witnesses below goes through matrix products (|d + w|^2 less the row's |d|^2)
            self.w2 = np.einsum("ij,ij->i", self.wmax, self.wmax)
            self.ab = self.sb - self.sa
            den = np.einsum("ij,ij->i", self.ab, self.ab)
            self.den = np.where(den > 0, den, 1.0)
            self.saab = np.einsum("ij,ij->i", self.sa, self.ab)
            self.sa2 = np.einsum("ij,ij->i", self.sa, self.sa)
            # under scales: every vertex of one convex piece against every edge of the other (their
            # nearest points, Lemma 1.1), as unscaled end points (ri, rj) of segments whose scaled ends
            # are diag(sj) rj - diag(si) ri (_nearest)
            ends = []
            for A in Ri.convex_pieces():
                for Bp in Rj.convex_pieces():
                    A, Bp = np.asarray(A, float), np.asarray(Bp, float)
                    ea = [(k, (k + 1) % len(A)) for k in range(len(A))] if len(A) > 1 else [(0, 0)]
                    eb = [(k, (k + 1) % len(Bp)) for k in range(len(Bp))] if len(Bp) > 1 else [(0, 0)]
                    for a in A:  # a vertex of Ri's piece against an edge of Rj's
                        ends += [(a, Bp[k], a, Bp[l]) for k, l in eb]
                    for b in Bp:  # an edge of Ri's piece against a vertex of Rj's
                        ends += [(A[k], b, A[l], b) for k, l in ea]
            e = np.array(ends)  # (S, 4, 2): ri1, rj1, ri2, rj2
            self.ri1, self.rj1, self.dri, self.drj = e[:, 0], e[:, 1], e[:, 2] - e[:, 0], e[:, 3] - e[:, 1]
        rmax = (Ri.circumradius + Rj.circumradius) * smax
        self.K = 2 * _kf(self.L, rmax) if rmax < self.L else np.inf

    def scaled(self, d, si, sj):
        """Witnesses in M(si, sj) = diag(sj) Rj (+) (-diag(si) Ri) for polygonal regions (K poses):
        D_max over all scaled hull-vertex pairs; D_min over vertex-to-edge feet between every pair of
        scaled convex pieces (Lemma 1.1). Each witness is ``diag(sj) r_j - diag(si) r_i`` for fixed
        points r of the unscaled regions, so it moves by at most rho_j |dsj| + rho_i |dsi| with the scales."""
        ai, aj = _farthest(self, d, si, sj)
        bi, bj = _nearest(self, d, si, sj)
        return sj * aj - si * ai, sj * bj - si * bi

    def __call__(self, d, si=None, sj=None):
        """(m_max, m_min) (K, 2) each, for joint vectors d (K, 2)."""
        if si is not None:
            if self.poly:
                return self.scaled(d, si, sj)
            ai, aj, bi, bj = witness_points(self, d, si, sj)
            return sj * aj - si * ai, sj * bj - si * bi
        if self.poly:
            # Any point of M is a valid witness: rounding in the comparisons can only pick a point
            # nearly as far (near), never an invalid one. |d + w|^2 - |d|^2 = 2 d.w + |w|^2.
            mmax, mmin = np.empty_like(d), np.empty_like(d)
            for c in range(0, len(d), WITNESS_CHUNK):  # rows in chunks: the (rows, segments) arrays stay in cache
                dc = d[c:c + WITNESS_CHUNK]
                k = np.argmax(_dot2(dc, 2.0 * self.wmax) + self.w2, axis=1)
                mmax[c:c + WITNESS_CHUNK] = self.wmax[k]
                dab = _dot2(dc, self.ab) + self.saab  # (d + a).(b - a) per segment [a, b]
                t = np.clip(-dab / self.den, 0.0, 1.0)
                q = _dot2(dc, 2.0 * self.sa) + self.sa2 + t * (2.0 * dab + t * self.den)  # |d + foot|^2 - |d|^2
                k = np.argmin(q, axis=1)
                mmin[c:c + WITNESS_CHUNK] = self.sa[k] + t[np.arange(len(dc)), k][:, None] * self.ab[k]
            return mmax, mmin
        one = np.ones_like(d)
        ai, aj, bi, bj = witness_points(self, d, one, one)
        return aj - ai, bj - bi


def witness_terms(wit: Witness, phi, si=None, sj=None, with_point: bool = False):
    """psi(phi), psi'(phi) (K,) of the witness function at angles phi (K,) (scales si, sj under a field),
    validity, and with ``with_point`` also the D_max witness m_max (K, 2)."""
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
    return (val, slope, ok, mmax) if with_point else (val, slope, ok)


def witness_points(wit: Witness, d, si, sj):
    """The unscaled region points behind the scaled witnesses at joint vectors d (K, 2), scales si, sj
    (K, 2): (ri_a, rj_a, ri_b, rj_b) (K, 2) each, points of R_i and R_j with
    ``m_max = diag(sj) rj_a - diag(si) ri_a`` and ``m_min = diag(sj) rj_b - diag(si) ri_b`` the witnesses
    :meth:`Witness.__call__` gives (the same choices, made here with their two ends kept apart)."""
    if not wit.poly:
        Ri, Rj = wit.Ri, wit.Rj
        n = d / np.linalg.norm(d, axis=1, keepdims=True)
        # support-point iteration per pair of convex pieces (a point set's points, a non-convex
        # polygon's triangles; a convex region is one piece): the farthest and the nearest point of
        # each piece pair's (convex) Minkowski difference, then the farthest and the nearest over the
        # pieces. On the whole regions the iteration can settle on a point that is not the farthest
        # (two points of a set nearly tied) and the nearest point of a non-convex M's hull is not a
        # point of M: the minorant would stay below V at the centre (~1e-5 relative, an ellipse and a
        # point set). Support points are points of the regions, so every witness is a point of M.
        far = near = None
        for Vi in _pieces(Ri):
            for Vj in _pieces(Rj):
                u = n
                for _ in range(4):
                    ai_, aj_ = _support(Ri, Vi, -si * u), _support(Rj, Vj, sj * u)
                    w = d + (sj * aj_ - si * ai_)
                    u = w / np.linalg.norm(w, axis=1, keepdims=True)
                u = -n
                for _ in range(4):
                    bi_, bj_ = _support(Ri, Vi, -si * u), _support(Rj, Vj, sj * u)
                    w = -d - (sj * bj_ - si * bi_)
                    u = w / np.maximum(np.linalg.norm(w, axis=1, keepdims=True), 1e-300)
                bi_, bj_ = _slide(Ri if Vi is None else Vi, Rj if Vj is None else Vj, d, si, sj, bi_, bj_)
                da = np.linalg.norm(d + (sj * aj_ - si * ai_), axis=1)
                db = np.linalg.norm(d + (sj * bj_ - si * bi_), axis=1)
                if far is None:
                    far, ra_i, ra_j, near, rb_i, rb_j = da, ai_, aj_, db, bi_, bj_
                    continue
                ua, ub = da > far, db < near
                far, near = np.where(ua, da, far), np.where(ub, db, near)
                ra_i, ra_j = np.where(ua[:, None], ai_, ra_i), np.where(ua[:, None], aj_, ra_j)
                rb_i, rb_j = np.where(ub[:, None], bi_, rb_i), np.where(ub[:, None], bj_, rb_j)
        return ra_i, ra_j, rb_i, rb_j
    ra_i, ra_j = _farthest(wit, d, si, sj)
    rb_i, rb_j = _nearest(wit, d, si, sj)
    return ra_i, ra_j, rb_i, rb_j


def _farthest(wit: Witness, d, si, sj):
    """The D_max witness points (r_i, r_j) among the hull-vertex pairs of polygonal regions at joint
    vectors d (K, 2) and scales si, sj (K, 2): the pair farthest apart once scaled and placed."""
    hi_, hj = np.asarray(wit.Ri.hull(), float), np.asarray(wit.Rj.hull(), float)
    K, nj = len(d), len(hj)
    W = (sj[:, None, None, :] * hj[None, None, :, :] - si[:, None, None, :] * hi_[None, :, None, :]).reshape(K, -1, 2)
    v = d[:, None, :] + W
    k = np.argmax(np.einsum("kij,kij->ki", v, v), axis=1)
    return hi_[k // nj], hj[k % nj]


def _nearest(wit: Witness, d, si, sj):
    """The D_min witness points (r_i, r_j) of polygonal regions at joint vectors d (K, 2) and scales si,
    sj (K, 2): over every pair of convex pieces, every vertex of one scaled piece against every edge of
    the other (their nearest points, Lemma 1.1; the segments :class:`Witness` keeps); r the unscaled
    points (a foot on an edge is the same convex combination of the unscaled edge's ends). Rows in
    chunks, per coordinate as outer products (no BLAS call)."""
    K = len(d)
    rb_i, rb_j = np.empty((K, 2)), np.empty((K, 2))
    for c in range(0, K, WITNESS_CHUNK):
        sl = slice(c, c + WITNESS_CHUNK)
        dc, ic, jc = d[sl], si[sl], sj[sl]
        # per coordinate x, y: the segment's first end e (rows, S) and its direction g
        e = [dc[:, x:x + 1] + jc[:, x:x + 1] * wit.rj1[:, x] - ic[:, x:x + 1] * wit.ri1[:, x] for x in (0, 1)]
        g = [jc[:, x:x + 1] * wit.drj[:, x] - ic[:, x:x + 1] * wit.dri[:, x] for x in (0, 1)]
        gg = g[0] * g[0] + g[1] * g[1]
        eg = e[0] * g[0] + e[1] * g[1]
        t = np.clip(-eg / np.where(gg > 0, gg, 1.0), 0.0, 1.0)
        q = e[0] * e[0] + e[1] * e[1] + t * (2.0 * eg + t * gg)  # |e + t g|^2
        k = np.argmin(q, axis=1)
        tk = t[np.arange(len(dc)), k][:, None]
        rb_i[sl] = wit.ri1[k] + tk * wit.dri[k]
        rb_j[sl] = wit.rj1[k] + tk * wit.drj[k]
    return rb_i, rb_j


def _pieces(R) -> list:
    """Convex pieces of a region for the nearest-point iteration: [None] (the region itself) for a
    smooth or convex one, else its pieces' vertex arrays."""
    pcs = R.convex_pieces()
    return [None] if pcs is None or len(pcs) == 1 else [np.asarray(v, float) for v in pcs]


def _support(R, V, u):
    """A support point (K, 2) in directions u (K, 2): of the region R (V None) or of the convex piece with
    vertices V (m, 2)."""
    if V is None:
        return R.support_point(u)
    return V[np.argmax(u @ V.T, axis=-1)]


def _slide(Ri, Rj, d, si, sj, rb_i, rb_j):
    """A convex polygon paired with a smooth region: the support-point iteration's D_min witness uses a
    vertex of the polygon even where the nearest point of M lies on the polygon's flat edge (a support
    function's argmax is a vertex), which leaves the minorant up to ~1e-3 relative below V. Slide the
    polygon's point along its two edges at that vertex to the point nearest the other end (the smooth
    region's point held): every point of a convex polygon's edge is a point of the region, so the witness
    stays a point of M, and it is kept only where it is nearer."""
    for R, is_i in ((Ri, True), (Rj, False)):
        pcs = [R] if isinstance(R, np.ndarray) else R.convex_pieces()  # a piece's vertices, or a region
        if pcs is None or len(pcs) != 1 or len(pcs[0]) < 2:
            continue
        V = np.asarray(pcs[0], float)
        nv = len(V)
        r = rb_i if is_i else rb_j
        dist = np.linalg.norm(r[:, None, :] - V[None], axis=2)
        k = np.argmin(dist, axis=1)
        exact = dist[np.arange(len(r)), k] == 0.0
        best = np.linalg.norm(d + (sj * rb_j - si * rb_i), axis=1)
        a = V[k]
        for step in (-1, 1):
            e = V[(k + step) % nv] - a
            if is_i:
                base, dirv = d + (sj * rb_j - si * a), -si * e
            else:
                base, dirv = d + (sj * a - si * rb_i), sj * e
            den = np.einsum("ki,ki->k", dirv, dirv)
            t = np.clip(-np.einsum("ki,ki->k", base, dirv) / np.where(den > 0, den, 1.0), 0.0, 1.0)
            cand = a + t[:, None] * e
            val = np.linalg.norm(base + t[:, None] * dirv, axis=1)
            upd = exact & (val < best)
            r = np.where(upd[:, None], cand, r)
            best = np.where(upd, val, best)
        if is_i:
            rb_i = r
        else:
            rb_j = r
    return rb_i, rb_j
