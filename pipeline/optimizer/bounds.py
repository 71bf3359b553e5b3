"""Primitives of the optimizer's proved bounds: the rounding budget and scale refusal, exact box
rotation, region symmetries, and the witness minorants of a joint pair's variability (second order)."""
from __future__ import annotations

import math

import numpy as np

from ..errors import SpecError
from ..kinematics import cos_range, sin_range

__all__ = ["EPS", "ROUND_FACTOR", "SCALE_SHARE", "TWO_PI", "DEFAULT_TIME_LIMIT", "ScaleError", "rotate_boxes",
           "star_shaped", "region_symmetries", "Witness", "witness_terms"]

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


# ------------------------------------------------------------------------------------------ witnesses
def _hull2(pts):
    from ..regions import convex_hull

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
