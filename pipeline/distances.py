"""Extremal distances D_min, D_max between two placed tolerance regions, vectorized over poses.

Joint i sits at p_i with region R_i, joint j at p_j = p_i + d with region R_j (both in machine axes,
mm), each optionally scaled per pose by a field, ``diag(s) R``. With ``M = R_j (+) (-R_i)``::

    D_max = max |d + r_j - r_i| = max over m in M of |d + m|
    D_min = min |d + r_j - r_i| = dist(-d, M)            (0 when the placed regions overlap)

Methods (paper theorems 1-3 and the brief's support-function facts):

* axis-aligned boxes: M is the box of half-sizes (Ax, Ay) = s_i h_i + s_j h_j, closed form.
* polygons and point sets: D_max over pairs of hull vertices (lemma 1.2, theorem 3); D_min of convex
  polygons as the distance from -d to the Minkowski sum M (merged edges, vertex-edge distances, lemma
  1.1, 0 inside); non-convex polygons and point sets through their true boundary / points
  (vertex-edge and vertex-vertex distances, edge-crossing and containment tests for 0); large point
  sets through a k-d tree. Exact up to floating-point rounding (err = 0).
* circles and ellipses (and mixtures with polygons): support functions. A polygonal factor is split
  off exactly: ``D_max`` is the max over the polygon's hull vertices v of a pure ellipse problem
  ``max |c + e|, c = d -+ v``; ``D_min`` is the min over the pieces of ``dist(-d, M)``, whose boundary
  consists of the polygon's edges translated by the ellipse support point of their normal (exact
  segment distances) and of vertex-centred ellipse arcs (pure ellipse problems). Each pure problem is
  a 1-D maximisation over the angle of u:

  - ``D_max``: F(t) = <c,u> + h_E(u), F'' = rho_E(t) - F with rho_E the boundary's radius of curvature
    (<= sum a_k^2 / b_k). On the interval |t - angle(c)| <= asin(rho/|c|) (rho = sum a_k, which holds
    the maximiser) F >= sqrt(|c|^2 - rho^2) + sum b_k, so F is concave there when
    sqrt(|c|^2 - rho^2) + sum b_k > sum a_k^2 / b_k. The maximiser is found by the fixed-point
    iteration u <- (c + e*(u)) / |c + e*(u)| (a contraction, factor ~ sum a^2/b / |c|) and certified
    by a bracket [t - 1e-7, t + 1e-7] on which F'(t) = <c + e*, u_perp> (Danskin) changes sign; the
    upper bound is the intersection of the bracket's tangent lines (valid for concave F), the lower
    bound an attained distance |c + e*|. Where the bracket fails, bisection on the sign of F' over
    the whole interval. Vertices whose bound |c| + a_E cannot reach the best |c| + h_E(c/|c|) are
    pruned first.
  - ``D_min``: G(t) = <x,u> - h_E(u) with x = -d - v; every G(t) is a lower bound (weak duality),
    every |x - e*(t)| an attained upper bound, so the bound is certified at any t; G'' = -G - rho < 0
    where G > 0, which holds on the search interval when |x| > sqrt(2) rho, so the iteration converges.

  Where the conditions fail (regions large compared with |d|, possible overlap) a certified 1-D
  branch and bound over the angle replaces the iteration: between its kinks (the polygon factor's
  edge-normal angles) each function has a second derivative bounded below (F'' >= -(|c| + rho_E),
  G'' >= -(|x| + rho_M + sum a^2/b)), so a cell's maximum is below max(end values) + C h^2 / 8; cells
  are split until the bound is within tol (D_min = max(0, max G); a negative bound proves overlap).
  Two circles under isotropic scales use the closed form |d| +- (r_i + r_j).

The D_min fast path is used per pose when |d| > sqrt(2) rho_M (rho_M = circumradius of M about the
origin), which also proves that the placed regions are disjoint.

``err`` is a certified bound on |reported - true| for each of D_min and D_max (so the variability is
within 2 err), <= ``tol`` (default 1e-9 mm, a keyword of :func:`extremal` and :class:`PairDistance`),
float rounding included as a few ulps of |d| on the smooth path. Should the branch and
bound not converge within its round limit (not seen in tests), err reports the actual gap.
Reported D_max is the lower end of its certified interval (an attained distance), D_min the upper end.
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from .regions import BoxRegion, CircleRegion, EllipseRegion, PointsRegion, Region, convex_hull

__all__ = [
    "Extremal",
    "PairDistance",
    "extremal",
    "variability",
    "angle_lipschitz",
    "first_order_variability",
]

_EPS = np.finfo(float).eps
_TWO_PI = 2.0 * math.pi


class Extremal(NamedTuple):
    """Extremal distances (mm), arrays (K,): D_min, D_max and a certified bound on their error."""

    dmin: np.ndarray
    dmax: np.ndarray
    err: np.ndarray


# ----------------------------------------------------------------------------------------------
# vectorized primitives
# ----------------------------------------------------------------------------------------------

def _seg_dist(px, py, ax, ay, bx, by):
    """Distance from points p to closed segments [a, b] (broadcasting component arrays)."""
    abx, aby = bx - ax, by - ay
    apx, apy = px - ax, py - ay
    den = abx * abx + aby * aby
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.clip((apx * abx + apy * aby) / den, 0.0, 1.0)
    t = np.where(den > 0, t, 0.0)
    return np.hypot(apx - t * abx, apy - t * aby)


def _pip(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Crossing-number point-in-polygon: p (K,np,2), poly (K,n,2) -> (K,np) bool (boundary arbitrary)."""
    a = poly[:, None, :, :]
    b = np.roll(poly, -1, axis=1)[:, None, :, :]
    px, py = p[:, :, None, 0], p[:, :, None, 1]
    ay, by = a[..., 1], b[..., 1]
    cond = (ay > py) != (by > py)
    with np.errstate(invalid="ignore", divide="ignore"):
        xint = a[..., 0] + (py - ay) * (b[..., 0] - a[..., 0]) / (by - ay)
    return (np.count_nonzero(cond & (px < xint), axis=-1) % 2) == 1


def _dist_point_convex(x: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Distance from x (K,2) to the CCW convex polygons V (K,n,2) (0 inside)."""
    a = V
    b = np.roll(V, -1, axis=1)
    px, py = x[:, None, 0], x[:, None, 1]
    cr = (b[..., 0] - a[..., 0]) * (py - a[..., 1]) - (b[..., 1] - a[..., 1]) * (px - a[..., 0])
    inside = np.all(cr >= 0, axis=1)
    d = _seg_dist(px, py, a[..., 0], a[..., 1], b[..., 0], b[..., 1]).min(axis=1)
    return np.where(inside, 0.0, d)


class _ConvexSet:
    """Fixed CCW convex polygons V (P,n,2) (padded by repeating the last vertex), with edge data,
    for fast distances from many points: ``dist(x (K,2)) -> (K,)`` = min over the P polygons."""

    def __init__(self, V: np.ndarray):
        V = np.asarray(V, dtype=float)
        self.ax, self.ay = V[..., 0], V[..., 1]
        E = np.roll(V, -1, axis=1) - V
        self.ex, self.ey = E[..., 0], E[..., 1]
        l2 = self.ex ** 2 + self.ey ** 2
        self.inv = np.where(l2 > 0, 1.0 / np.where(l2 > 0, l2, 1.0), 0.0)
        self.size = V.shape[0] * V.shape[1]

    def dist(self, x: np.ndarray) -> np.ndarray:
        K = len(x)
        out = np.empty(K)
        for s in _chunks(K, self.size):
            px = x[s, 0, None, None] - self.ax  # (k, P, n)
            py = x[s, 1, None, None] - self.ay
            inside = np.all(self.ex * py - self.ey * px >= 0, axis=2)  # (k, P)
            t = np.clip((px * self.ex + py * self.ey) * self.inv, 0.0, 1.0)
            dd = np.hypot(px - t * self.ex, py - t * self.ey).min(2)
            out[s] = np.where(inside, 0.0, dd).min(1)
        return out


def _lowest(V: np.ndarray) -> int:
    """Index of the lowest (then leftmost) vertex of V (n,2)."""
    return int(np.lexsort((V[:, 0], V[:, 1]))[0])


def _minkowski_batch(P: np.ndarray, Q: np.ndarray, iP: int, iQ: int) -> np.ndarray:
    """Minkowski sums of CCW convex polygons P (K,n,2) and Q (K,m,2), lowest vertices iP, iQ.

    Returns (K, n+m, 2) vertices (collinear ones possible). Edges merged by polar angle.
    """
    eP = np.roll(np.roll(P, -1, axis=1) - P, -iP, axis=1)
    eQ = np.roll(np.roll(Q, -1, axis=1) - Q, -iQ, axis=1)
    E = np.concatenate([eP, eQ], axis=1)
    ang = np.arctan2(E[..., 1], E[..., 0])
    ang = np.where(ang < 0, ang + _TWO_PI, ang)
    order = np.argsort(ang, axis=1, kind="stable")
    E = np.take_along_axis(E, order[..., None], axis=1)
    start = P[:, iP] + Q[:, iQ]
    cs = np.cumsum(E[:, :-1], axis=1)
    return np.concatenate([start[:, None, :], start[:, None, :] + cs], axis=1)


def _dmin_placed(A: np.ndarray, closedA: bool, B: np.ndarray, closedB: bool) -> np.ndarray:
    """Exact min distance between placed boundaries A (K,na,2) and B (K,nb,2).

    closed=True means a simple polygon (region = polygon with interior), False a finite point set.
    """
    K = A.shape[0]
    d = np.full(K, np.inf)
    if closedB:
        b0, b1 = B, np.roll(B, -1, axis=1)
        dd = _seg_dist(A[:, :, None, 0], A[:, :, None, 1], b0[:, None, :, 0], b0[:, None, :, 1],
                       b1[:, None, :, 0], b1[:, None, :, 1])
        d = np.minimum(d, dd.reshape(K, -1).min(1))
    if closedA:
        a0, a1 = A, np.roll(A, -1, axis=1)
        dd = _seg_dist(B[:, :, None, 0], B[:, :, None, 1], a0[:, None, :, 0], a0[:, None, :, 1],
                       a1[:, None, :, 0], a1[:, None, :, 1])
        d = np.minimum(d, dd.reshape(K, -1).min(1))
    if not closedA and not closedB:
        dd = np.hypot(B[:, None, :, 0] - A[:, :, None, 0], B[:, None, :, 1] - A[:, :, None, 1])
        d = dd.reshape(K, -1).min(1)
    zero = np.zeros(K, dtype=bool)
    if closedA and closedB:
        p1, p2 = A[:, :, None, :], np.roll(A, -1, axis=1)[:, :, None, :]
        q1, q2 = B[:, None, :, :], np.roll(B, -1, axis=1)[:, None, :, :]

        def cr(o, a, b):
            return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])

        cross = (cr(p1, p2, q1) * cr(p1, p2, q2) < 0) & (cr(q1, q2, p1) * cr(q1, q2, p2) < 0)
        zero |= cross.reshape(K, -1).any(1)
        zero |= _pip(A[:, :1], B)[:, 0]
        zero |= _pip(B[:, :1], A)[:, 0]
    elif closedB:
        zero |= _pip(A, B).any(1)
    elif closedA:
        zero |= _pip(B, A).any(1)
    return np.where(zero, 0.0, d)


def _chunks(K: int, per: int, budget: int = 1_500_000):
    step = max(1, budget // max(per, 1))
    for s in range(0, K, step):
        yield slice(s, min(K, s + step))


# ----------------------------------------------------------------------------------------------
# ellipse helpers (Q = A A^T stored as (q11, q12, q22) per pose)
# ----------------------------------------------------------------------------------------------

def _quad_scaled(R: EllipseRegion, s: np.ndarray | None, K: int) -> np.ndarray:
    q11, q12, q22 = R.quad
    if s is None:
        return np.broadcast_to(np.array([q11, q12, q22]), (K, 3))
    return np.stack([q11 * s[:, 0] ** 2, q12 * s[:, 0] * s[:, 1], q22 * s[:, 1] ** 2], axis=-1)


def _axes(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Semi-axes (a >= b) of the ellipses with quadratic forms Q (...,3)."""
    tr = 0.5 * (Q[..., 0] + Q[..., 2])
    disc = np.sqrt(0.25 * (Q[..., 0] - Q[..., 2]) ** 2 + Q[..., 1] ** 2)
    lmax = tr + disc
    lmin = (Q[..., 0] * Q[..., 2] - Q[..., 1] ** 2) / lmax  # stable small eigenvalue
    return np.sqrt(lmax), np.sqrt(np.maximum(lmin, 0.0))


def _h_and_pt(Qs: list[np.ndarray], ux: np.ndarray, uy: np.ndarray):
    """Support value and point of the Minkowski sum of ellipses Qs at unit directions (ux, uy)."""
    h = 0.0
    ex = 0.0
    ey = 0.0
    for Q in Qs:
        qx = Q[..., 0] * ux + Q[..., 1] * uy
        qy = Q[..., 1] * ux + Q[..., 2] * uy
        hk = np.sqrt(qx * ux + qy * uy)
        h = h + hk
        ex = ex + qx / hk
        ey = ey + qy / hk
    return h, ex, ey


# ----------------------------------------------------------------------------------------------
# pure ellipse problems, vectorized
# ----------------------------------------------------------------------------------------------

def _wrap(t):
    """Angles mapped to [-pi, pi)."""
    return (t + math.pi) % _TWO_PI - math.pi


def _tangent_ub(l, Fl, gl, r, Fr, gr):
    """Upper bound on a concave F over [l, r] from its values and slopes at the ends."""
    gl = np.maximum(gl, 0.0)
    gr = np.minimum(gr, 0.0)
    w = r - l
    den = gl - gr
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.clip((Fr - Fl - gr * w) / den, 0.0, w)
    ub = np.where(den > 0, Fl + gl * t, np.maximum(Fl, Fr))
    return np.maximum(ub, np.maximum(Fl, Fr))


def _ellipse_sums(Qs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sum of semi-major axes, of semi-minor axes, and of max curvature radii a^2/b (mm)."""
    a = b = rc = 0.0
    for Q in Qs:
        ak, bk = _axes(Q)
        a = a + ak
        b = b + bk
        rc = rc + ak * ak / bk
    return a, b, rc


def _dmax_ellipses(c: np.ndarray, Qs: list[np.ndarray], tol: float, sums=None, max_iter: int = 200):
    """max over e in E of |c + e|, E = Minkowski sum of ellipses Qs (N,3); c (N,2) mm.

    Returns (lb, ub, ok): lb an attained distance, ub a certified upper bound. ok is False where the
    concavity condition fails (there lb = ub = nan and the caller must use another method).
    Condition: with rho = sum a, the maximiser direction lies within delta = asin(rho/|c|) of c, and on
    that interval (widened by 1e-6 rad for the bracket) F = <c,u> + h_E(u) >= |c| cos(delta') + sum b
    exceeds the largest radius of curvature sum a^2/b, so F'' = rho_E - F < 0 there.
    """
    N = len(c)
    a, b, rc = _ellipse_sums(Qs) if sums is None else sums
    a = np.broadcast_to(a, (N,))
    cx, cy = c[:, 0], c[:, 1]
    L = np.hypot(cx, cy)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        delta = np.arcsin(np.minimum(a / L, 1.0))
        ok = (L > a * (1 + 1e-9)) & (L * np.cos(delta + 1e-6) + b > rc * (1 + 1e-6))
    lb = np.full(N, np.nan)
    ub = np.full(N, np.nan)
    idx = np.nonzero(ok)[0]
    if len(idx) == 0:
        return lb, ub, ok
    if len(idx) < N:
        cx, cy, L, a, delta = cx[idx], cy[idx], L[idx], a[idx], delta[idx]
        Qs = [Q[idx] for Q in Qs]

    def F(ux, uy, Q_, cx_, cy_):
        h, ex, ey = _h_and_pt(Q_, ux, uy)
        mx, my = cx_ + ex, cy_ + ey
        return cx_ * ux + cy_ * uy + h, my * ux - mx * uy, np.hypot(mx, my)

    # fixed point u <- (c + e*(u)) / |c + e*(u)|: stays within delta of c, contracts by ~rc/|c|
    ux, uy = cx / L, cy / L
    for _ in range(12):
        _, ex, ey = _h_and_pt(Qs, ux, uy)
        mx, my = cx + ex, cy + ey
        n = np.hypot(mx, my)
        nx, ny = mx / n, my / n
        ch = np.max(np.abs(nx - ux) + np.abs(ny - uy))
        ux, uy = nx, ny
        if ch < 1e-10:
            break
    # bracket half-width: the tangent-line gap is ~ |F''| eps^2 ~ |c| eps^2, keep it below tol
    eps = np.minimum(1e-7, np.sqrt(tol / np.maximum(L, 1.0)))
    ce, se = np.cos(eps), np.sin(eps)
    lx, ly = ux * ce + uy * se, uy * ce - ux * se   # rotated by -eps
    rx, ry = ux * ce - uy * se, uy * ce + ux * se   # rotated by +eps
    Fl, gl, dl = F(lx, ly, Qs, cx, cy)
    Fr, gr, dr = F(rx, ry, Qs, cx, cy)
    _, _, dm = F(ux, uy, Qs, cx, cy)
    w = 2 * eps
    low = np.maximum(np.maximum(dl, dr), dm)
    up = _tangent_ub(0.0, Fl, gl, w, Fr, gr)
    bad = np.nonzero(~((gl >= 0) & (gr <= 0)) | (up - low > tol))[0]
    if len(bad):  # bisection on the sign of F' over the whole interval
        Qb, bx, by = [Q[bad] for Q in Qs], cx[bad], cy[bad]
        phi = np.arctan2(by, bx)
        bl, br = phi - delta[bad], phi + delta[bad]
        bFl, bgl, bdl = F(np.cos(bl), np.sin(bl), Qb, bx, by)
        bFr, bgr, bdr = F(np.cos(br), np.sin(br), Qb, bx, by)
        best = np.maximum(bdl, bdr)
        for _ in range(max_iter):
            gap = _tangent_ub(bl, bFl, bgl, br, bFr, bgr) - best
            if np.all(gap <= tol) or np.all(br - bl <= 1e-15):
                break
            m = 0.5 * (bl + br)
            Fm, gm, dmm = F(np.cos(m), np.sin(m), Qb, bx, by)
            best = np.maximum(best, dmm)
            right = gm >= 0
            bl = np.where(right, m, bl)
            bFl = np.where(right, Fm, bFl)
            bgl = np.where(right, gm, bgl)
            br = np.where(right, br, m)
            bFr = np.where(right, bFr, Fm)
            bgr = np.where(right, bgr, gm)
        low[bad] = best
        up[bad] = _tangent_ub(bl, bFl, bgl, br, bFr, bgr)
    slack = 32 * _EPS * (L + a)
    lb[idx] = low
    ub[idx] = np.maximum(up, low) + slack
    return lb, ub, ok


def _dmin_ellipses(x: np.ndarray, Qs: list[np.ndarray], tol: float, a=None, max_iter: int = 200):
    """dist(x, E), E = Minkowski sum of ellipses Qs, for x (N,2) with |x| > sqrt(2) sum a.

    Returns (lb, ub) (mm): lb = max of <x,u> - h_E(u) over the tried u (weak duality), ub = an attained
    distance |x - e*(u)|. Both are certified at any u; the iteration only makes them meet.
    """
    xx, xy = x[:, 0], x[:, 1]
    if a is None:
        a = _ellipse_sums(Qs)[0]
    L = np.hypot(xx, xy)

    def G(ux, uy, Q_, xx_, xy_):
        h, ex, ey = _h_and_pt(Q_, ux, uy)
        wx, wy = xx_ - ex, xy_ - ey
        return xx_ * ux + xy_ * uy - h, wy * ux - wx * uy, wx, wy

    ux, uy = xx / L, xy / L
    lb = np.full(len(xx), -np.inf)
    ub = np.full(len(xx), np.inf)
    for _ in range(12):
        g, _, wx, wy = G(ux, uy, Qs, xx, xy)
        n = np.hypot(wx, wy)
        lb = np.maximum(lb, g)
        ub = np.minimum(ub, n)
        if np.all(ub - lb <= tol):
            break
        ux, uy = wx / n, wy / n
    bad = np.nonzero(~(ub - lb <= tol))[0]
    if len(bad):  # bisection on the sign of G' (G concave where positive)
        Qb, bx, by = [Q[bad] for Q in Qs], xx[bad], xy[bad]
        phi = np.arctan2(by, bx)
        delta = np.arcsin(np.minimum(np.broadcast_to(a, L.shape)[bad] / L[bad], 1.0))
        bl, br = phi - delta, phi + delta
        blb, bub = lb[bad], ub[bad]
        for _ in range(max_iter):
            if np.all(bub - blb <= tol) or np.all(br - bl <= 1e-15):
                break
            m = 0.5 * (bl + br)
            gm, dg, wx, wy = G(np.cos(m), np.sin(m), Qb, bx, by)
            blb = np.maximum(blb, gm)
            bub = np.minimum(bub, np.hypot(wx, wy))
            right = dg >= 0
            bl = np.where(right, m, bl)
            br = np.where(right, br, m)
        lb[bad], ub[bad] = blb, bub
    slack = 32 * _EPS * (L + a)
    return lb - slack, np.maximum(ub, lb)


# ----------------------------------------------------------------------------------------------
# region classification
# ----------------------------------------------------------------------------------------------

class _Poly:
    """Polygonal data of a region: hull, D_min boundary, pieces."""

    def __init__(self, R: Region):
        self.R = R
        self.hull = np.array(R.hull(), dtype=float)
        if isinstance(R, PointsRegion):
            self.kind = "points"
            self.bverts = np.array(R.points, dtype=float)
            self.closed = False
        elif R.convex and len(self.hull) >= 3:
            self.kind = "convex"
            self.bverts = self.hull
            self.closed = True
        else:
            self.kind = "polygon"
            self.bverts = np.array(R.vertices, dtype=float)
            self.closed = True
        self.ilow = _lowest(self.hull) if len(self.hull) >= 3 else 0
        self.ilow_neg = _lowest(-self.hull) if len(self.hull) >= 3 else 0
        # D_min pieces for smooth mixtures: vertices (unique) and edges (a, b) of CCW convex pieces
        if self.kind == "points":
            self.pverts = self.bverts
            self.edges = np.zeros((0, 2, 2))
        elif self.kind == "convex":
            self.pverts = self.hull
            self.edges = np.stack([self.hull, np.roll(self.hull, -1, axis=0)], axis=1)
        else:
            tris = R.convex_pieces()
            self.pverts = self.bverts
            self.edges = np.concatenate([np.stack([t, np.roll(t, -1, axis=0)], axis=1) for t in tris])
        self.pieces = R.convex_pieces()


def _scaled(V: np.ndarray, s: np.ndarray | None, K: int) -> np.ndarray:
    """V (n,2) under scales s (K,2) -> (K,n,2) (broadcast view when s is None)."""
    if s is None:
        return np.broadcast_to(V, (K,) + V.shape)
    return V[None, :, :] * s[:, None, :]


def _as_scale(s, K: int) -> np.ndarray | None:
    if s is None:
        return None
    s = np.asarray(s, dtype=float)
    s = np.broadcast_to(s, (K, 2)) if s.ndim == 1 else s
    if s.shape != (K, 2):
        raise ValueError(f"scale must have shape ({K}, 2), got {s.shape}")
    if np.all(s == 1.0):
        return None
    if not np.all(s > 0):
        raise ValueError("scales must be > 0")
    return s


# ----------------------------------------------------------------------------------------------
# the pair
# ----------------------------------------------------------------------------------------------

class PairDistance:
    """Extremal distances of one pair of regions (R_i at p_i, R_j at p_i + d), reusable over calls.

    Precomputes per-pair data (hull vertex differences w = v_j - v_i, their hull M, Minkowski start
    indices, triangulations). ``pd(d, si, sj)`` returns :class:`Extremal` with arrays (K,).
    ``tol`` (mm) bounds the error of the smooth path (default 1e-9).
    """

    def __init__(self, Ri: Region, Rj: Region, tol: float = 1e-9):
        self.Ri, self.Rj, self.tol = Ri, Rj, float(tol)
        self.smooth_i, self.smooth_j = bool(Ri.smooth), bool(Rj.smooth)
        self.circles = isinstance(Ri, CircleRegion) and isinstance(Rj, CircleRegion)
        self.boxes = (isinstance(Ri, BoxRegion) and isinstance(Rj, BoxRegion)
                      and Ri.angle == 0.0 and Rj.angle == 0.0)
        self.Pi = None if self.smooth_i else _Poly(Ri)
        self.Pj = None if self.smooth_j else _Poly(Rj)
        if self.Pi is not None and self.Pj is not None:
            Hi, Hj = self.Pi.hull, self.Pj.hull
            if len(Hi) >= 3 and len(Hj) >= 3:  # M = hull(R_j) (+) (-hull(R_i)) by merging edges, O(n + m)
                self.W = _minkowski_batch(Hj[None], -Hi[None], self.Pj.ilow, self.Pi.ilow_neg)[0]
            else:
                self.W = convex_hull((Hj[None, :, :] - Hi[:, None, :]).reshape(-1, 2))
            self.convex_pair = self.Pi.kind == "convex" and self.Pj.kind == "convex"
            # unscaled non-convex pairs: D_min = min over convex piece pairs (a, b) of
            # dist(-d, piece_b (+) (-piece_a)); precompute those Minkowski sums, padded to one length
            self.piece_sums = None
            if not self.convex_pair and "points" not in (self.Pi.kind, self.Pj.kind):
                sums = []
                for pa in self.Pi.pieces:
                    for pb in self.Pj.pieces:
                        A, B = -np.asarray(pa, dtype=float), np.asarray(pb, dtype=float)
                        sums.append(_minkowski_batch(B[None], A[None], _lowest(B), _lowest(A))[0])
                n = max(len(m) for m in sums)
                self.piece_sums = _ConvexSet(np.stack([np.concatenate([m, np.repeat(m[-1:], n - len(m), 0)])
                                                       for m in sums]))
            self.W_set = _ConvexSet(self.W[None]) if len(self.W) >= 3 else None

    # -- entry point -------------------------------------------------------------------------
    def __call__(self, d, si=None, sj=None) -> Extremal:
        d = np.asarray(d, dtype=float)
        single = d.ndim == 1
        d = d.reshape(-1, 2)
        K = len(d)
        si, sj = _as_scale(si, K), _as_scale(sj, K)
        if self.boxes:
            out = self._boxes(d, si, sj)
        elif self.circles:
            out = self._circles(d, si, sj)
        elif self.Pi is not None and self.Pj is not None:
            out = self._polygons(d, si, sj)
        else:
            out = self._smooth(d, si, sj)
        if single:
            out = Extremal(*(np.asarray(a)[0] for a in out))
        return out

    # -- closed forms ------------------------------------------------------------------------
    def _boxes(self, d, si, sj) -> Extremal:
        hi = np.array([self.Ri.hx, self.Ri.hy])
        hj = np.array([self.Rj.hx, self.Rj.hy])
        A = (hi if si is None else hi * si) + (hj if sj is None else hj * sj)
        ad = np.abs(d)
        dmax = np.hypot(ad[:, 0] + A[..., 0], ad[:, 1] + A[..., 1])
        gap = np.maximum(ad - A, 0.0)
        dmin = np.hypot(gap[:, 0], gap[:, 1])
        return Extremal(dmin, dmax, np.zeros(len(d)))

    def _circles(self, d, si, sj) -> Extremal:
        K = len(d)
        iso = np.ones(K, dtype=bool)
        ri = np.full(K, self.Ri.r)
        rj = np.full(K, self.Rj.r)
        if si is not None:
            iso &= si[:, 0] == si[:, 1]
            ri = ri * si[:, 0]
        if sj is not None:
            iso &= sj[:, 0] == sj[:, 1]
            rj = rj * sj[:, 0]
        L = np.hypot(d[:, 0], d[:, 1])
        dmax = L + ri + rj
        dmin = np.maximum(L - ri - rj, 0.0)
        err = np.zeros(K)
        if not iso.all():
            k = np.nonzero(~iso)[0]
            sub = self._smooth(d[k], None if si is None else si[k], None if sj is None else sj[k])
            dmin[k], dmax[k], err[k] = sub
        return Extremal(dmin, dmax, err)

    # -- polygons and point sets -------------------------------------------------------------
    def _polygons(self, d, si, sj) -> Extremal:
        K = len(d)
        Pi, Pj = self.Pi, self.Pj
        dmax = np.empty(K)
        dmin = np.empty(K)
        if si is None and sj is None:
            W = self.W
            for s in _chunks(K, len(W)):
                dmax[s] = np.hypot(d[s, None, 0] + W[:, 0], d[s, None, 1] + W[:, 1]).max(1)
        else:
            Hi, Hj = Pi.hull, Pj.hull
            per = len(Hi) * len(Hj)
            for s in _chunks(K, per):
                A = _scaled(Hi, None if si is None else si[s], s.stop - s.start)
                B = _scaled(Hj, None if sj is None else sj[s], s.stop - s.start)
                wx = B[:, None, :, 0] - A[:, :, None, 0] + d[s, None, None, 0]
                wy = B[:, None, :, 1] - A[:, :, None, 1] + d[s, None, None, 1]
                dmax[s] = np.hypot(wx, wy).reshape(len(wx), -1).max(1)
        if self.convex_pair:
            if si is None and sj is None and self.W_set is not None:
                dmin[:] = self.W_set.dist(-d)
            else:
                for s in _chunks(K, len(Pi.hull) + len(Pj.hull)):
                    k = s.stop - s.start
                    B = _scaled(Pj.hull, None if sj is None else sj[s], k)
                    A = -_scaled(Pi.hull, None if si is None else si[s], k)
                    M = _minkowski_batch(np.ascontiguousarray(B), np.ascontiguousarray(A), Pj.ilow, Pi.ilow_neg)
                    dmin[s] = _dist_point_convex(-d[s], M)
        else:
            if si is None and sj is None and self.piece_sums is not None:
                dmin[:] = self.piece_sums.dist(-d)
            else:
                dmin[:] = self._dmin_general(d, si, sj)
        return Extremal(dmin, dmax, np.zeros(K))

    def _dmin_general(self, d, si, sj) -> np.ndarray:
        K = len(d)
        Pi, Pj = self.Pi, self.Pj
        ni, nj = len(Pi.bverts), len(Pj.bverts)
        out = np.empty(K)
        if Pi.kind == "points" and Pj.kind == "points" and ni * nj > 20000:
            from scipy.spatial import cKDTree
            if si is None:
                tree = cKDTree(Pi.bverts)
                for s in _chunks(K, nj):
                    q = (d[s, None, :] + _scaled(Pj.bverts, None if sj is None else sj[s], s.stop - s.start))
                    dist, _ = tree.query(q.reshape(-1, 2), k=1)
                    out[s] = dist.reshape(-1, nj).min(1)
            else:
                for k in range(K):
                    tree = cKDTree(Pi.bverts * si[k])
                    q = d[k] + Pj.bverts * (1.0 if sj is None else sj[k])
                    out[k] = tree.query(q, k=1)[0].min()
            return out
        for s in _chunks(K, 4 * ni * nj):
            k = s.stop - s.start
            A = _scaled(Pi.bverts, None if si is None else si[s], k)
            B = d[s, None, :] + _scaled(Pj.bverts, None if sj is None else sj[s], k)
            out[s] = _dmin_placed(np.ascontiguousarray(A), Pi.closed, B, Pj.closed)
        return out

    # -- smooth regions ----------------------------------------------------------------------
    def _smooth(self, d, si, sj) -> Extremal:
        K = len(d)
        tol = self.tol
        tol_fast = min(1e-3 * tol, 1e-12)
        Qi = _quad_scaled(self.Ri, si, K) if self.smooth_i else None
        Qj = _quad_scaled(self.Rj, sj, K) if self.smooth_j else None
        Qs = [Q for Q in (Qi, Qj) if Q is not None]
        sums = tuple(np.broadcast_to(v, (K,)) for v in _ellipse_sums(Qs))
        aE = sums[0]
        # ---- D_max: max over hull vertices v of the polygonal factor of max |c + e| ----
        if self.Pi is None and self.Pj is None:
            c = d[:, None, :]
        elif self.Pi is not None:
            c = d[:, None, :] - _scaled(self.Pi.hull, si, K)
        else:
            c = d[:, None, :] + _scaled(self.Pj.hull, sj, K)
        nv = c.shape[1]
        if nv > 1:
            # prune vertices that cannot give the max: |c| + h_E(c/|c|) <= D_max(c) <= |c| + a_E
            Lc = np.hypot(c[..., 0], c[..., 1])
            h, _, _ = _h_and_pt([Q[:, None, :] for Q in Qs], c[..., 0] / Lc, c[..., 1] / Lc)
            top = (Lc + h).max(1, keepdims=True)
            keep = (Lc + aE[:, None]) >= top - 1e-12 * top
            kk, vv = np.nonzero(keep)
        else:
            kk, vv = np.arange(K), np.zeros(K, dtype=int)
        cf = c[kk, vv]
        Qf = [Q[kk] for Q in Qs]
        lb, ub, ok = _dmax_ellipses(cf, Qf, tol_fast, tuple(v[kk] for v in sums))
        if not ok.all():
            for n in np.nonzero(~ok)[0]:
                lb[n], ub[n] = self._dmax_fallback(cf[n], [Q[n] for Q in Qf], tol)
        dmax = np.full(K, -np.inf)
        np.maximum.at(dmax, kk, lb)
        ubmax = np.full(K, -np.inf)
        np.maximum.at(ubmax, kk, ub)
        err_max = ubmax - dmax
        # ---- D_min ----
        x = -d
        P = self.Pi if self.Pi is not None else self.Pj
        sgn = -1.0 if self.Pi is not None else 1.0
        sP = si if self.Pi is not None else sj
        if P is None:
            qv = np.zeros((K, 1, 2))
        else:
            qv = sgn * _scaled(P.pverts, sP, K)
        rhoM = np.hypot(qv[..., 0], qv[..., 1]).max(1) + aE
        Lx = np.hypot(x[:, 0], x[:, 1])
        fast = Lx > math.sqrt(2.0) * rhoM * (1 + 1e-9)
        dmin = np.empty(K)
        err_min = np.empty(K)
        f = np.nonzero(fast)[0]
        if len(f):
            nf = len(f)
            best_ub = np.full(nf, np.inf)
            best_lb = np.full(nf, np.inf)
            if P is not None and len(P.edges):
                # the polygon's edges translated by the ellipse support point of their normal: exact
                sPf = sP[f] if sP is not None else None
                ea = sgn * _scaled(P.edges[:, 0], sPf, nf)
                eb = sgn * _scaled(P.edges[:, 1], sPf, nf)
                tx, ty = eb[..., 0] - ea[..., 0], eb[..., 1] - ea[..., 1]
                tn = np.hypot(tx, ty)
                nx, ny = ty / tn, -tx / tn  # outward normal of a CCW edge
                _, ex, ey = _h_and_pt([Q[f][:, None, :] for Q in Qs], nx, ny)
                sd = _seg_dist(x[f, None, 0], x[f, None, 1], ea[..., 0] + ex, ea[..., 1] + ey,
                               eb[..., 0] + ex, eb[..., 1] + ey).min(1)
                best_ub = sd
                best_lb = sd - 32 * _EPS * (Lx[f] + rhoM[f])
            # vertex-centred ellipses: dist(x - q, E) in [|x - q| - a_E, |x - q - e*((x-q)/|x-q|)|]
            xq = x[f, None, :] - qv[f]
            Lq = np.hypot(xq[..., 0], xq[..., 1])
            _, ex, ey = _h_and_pt([Q[f][:, None, :] for Q in Qs], xq[..., 0] / Lq, xq[..., 1] / Lq)
            up0 = np.hypot(xq[..., 0] - ex, xq[..., 1] - ey)
            thr = np.minimum(best_ub, up0.min(1))
            keep = (Lq - aE[f][:, None]) <= thr[:, None] * (1 + 1e-12)
            kk, vv = np.nonzero(keep)
            if len(kk):
                vlb, vub = _dmin_ellipses(xq[kk, vv], [Q[f][kk] for Q in Qs], tol_fast, aE[f][kk])
                lbv = np.full(nf, np.inf)
                ubv = np.full(nf, np.inf)
                np.minimum.at(lbv, kk, vlb)
                np.minimum.at(ubv, kk, vub)
                best_ub = np.minimum(best_ub, ubv)
                best_lb = np.minimum(best_lb, lbv)
            dmin[f] = best_ub
            err_min[f] = np.maximum(best_ub - best_lb, 0.0)
        for k in np.nonzero(~fast)[0]:
            dmin[k], err_min[k] = self._dmin_fallback(d[k], None if si is None else si[k],
                                                      None if sj is None else sj[k], tol)
        return Extremal(dmin, dmax, np.maximum(err_max, err_min))

    # -- certified fallbacks (1-D branch and bound over the angle of u) ----------------------
    def _dmax_fallback(self, c: np.ndarray, Qs: list[np.ndarray], tol: float) -> tuple[float, float]:
        """max |c + e| over a sum of ellipses where the fast path's concavity condition fails."""
        Qs = [np.asarray(Q, dtype=float) for Q in Qs]
        a, _, _ = _ellipse_sums(Qs)
        cx, cy = float(c[0]), float(c[1])

        def f(t):
            ux, uy = np.cos(t), np.sin(t)
            h, ex, ey = _h_and_pt(Qs, ux, uy)
            return cx * ux + cy * uy + h, np.hypot(cx + ex, cy + ey)

        C = math.hypot(cx, cy) + float(a)  # F'' = rho_E - F >= -F >= -(|c| + rho_E)
        best, att, ub = _bnb_max(f, np.zeros(0), C, 0.5 * tol)
        lo = max(best, att)
        return lo, max(ub, lo) + 32 * _EPS * C

    def _dmin_fallback(self, d: np.ndarray, si, sj, tol: float) -> tuple[float, float]:
        """dist(-d, M) where the fast path does not apply (regions large vs |d|, maybe overlapping).

        For each convex piece V of the polygonal factor (or none), maximise
        G(t) = <x,u> - h_V(u) - h_E(u) by branch and bound: G is smooth between the edge-normal
        angles of V (its kinks, used as cell boundaries) with G'' = -G - rho_E >= -(|x| + rho_M +
        sum a^2/b), so a cell's max is below max(G_l, G_r) + C h^2 / 8. D_min = max(0, max G); the
        attained |x - m*(u)| is a second upper bound.
        """
        Qs = []
        for R, s in ((self.Ri, si), (self.Rj, sj)):
            if R.smooth:
                Qs.append(np.array(_quad_scaled(R, None if s is None else np.asarray(s)[None], 1)[0]))
        a, _, rc = _ellipse_sums(Qs)
        P = self.Pi if self.Pi is not None else self.Pj
        sgn = -1.0 if self.Pi is not None else 1.0
        sP = si if self.Pi is not None else sj
        x = -np.asarray(d, dtype=float)
        pieces = [np.zeros((1, 2))] if P is None else [
            sgn * np.asarray(p) * (1.0 if sP is None else np.asarray(sP)) for p in P.pieces]
        best_lb, best_ub = math.inf, math.inf
        for V in pieces:
            if len(V) >= 3:
                e = np.roll(V, -1, axis=0) - V
                breaks = np.arctan2(-e[:, 0], e[:, 1])  # outward normals (dy, -dx) of CCW edges
            else:
                breaks = np.zeros(0)
            y = x - V[0] if len(V) == 1 else x
            W = np.zeros((1, 2)) if len(V) == 1 else V

            def g(t, y=y, W=W):
                ux, uy = np.cos(t), np.sin(t)
                proj = ux[:, None] * W[None, :, 0] + uy[:, None] * W[None, :, 1]
                k = np.argmax(proj, axis=1)
                h, ex, ey = _h_and_pt(Qs, ux, uy)
                val = y[0] * ux + y[1] * uy - proj[np.arange(len(t)), k] - h
                mx, my = W[k, 0] + ex, W[k, 1] + ey
                return val, -np.hypot(y[0] - mx, y[1] - my)

            rhoM = float(np.hypot(W[:, 0], W[:, 1]).max()) + float(a)
            C = float(np.hypot(*y)) + rhoM + float(rc)
            best, neg_att, ub = _bnb_max(g, breaks, C, 0.5 * tol, stop_below=0.0)
            ub = max(ub + 32 * _EPS * C, best)
            lo_k = max(0.0, best - 32 * _EPS * C)
            up_k = 0.0 if ub <= 0.0 else min(ub, -neg_att)
            best_lb, best_ub = min(best_lb, lo_k), min(best_ub, max(up_k, lo_k))
            if best_ub == 0.0:
                break
        return best_ub, max(best_ub - best_lb, 0.0)


def _bnb_max(f, breaks: np.ndarray, C: float, tol: float, n0: int = 256, max_rounds: int = 80,
             stop_below: float | None = None):
    """Certified max over the circle of F, smooth between the angles ``breaks`` with F'' >= -C.

    ``f(t) -> (F(t), aux(t))`` vectorized. Returns (best F found, best aux found, upper bound on
    max F). A cell [l, r] without breaks inside has max F <= max(F_l, F_r) + C (r - l)^2 / 8. Stops
    when the bound is within tol of the best value, or (``stop_below``) once the bound is below it.
    """
    t = np.concatenate([np.linspace(-math.pi, math.pi, n0 + 1), _wrap(np.asarray(breaks, dtype=float))])
    t = np.unique(t)
    t = np.append(t, t[0] + _TWO_PI) if t[-1] < t[0] + _TWO_PI else t
    v, aux = f(t)
    best = float(v.max())
    best_aux = float(aux.max())
    tl, tr, vl, vr = t[:-1], t[1:], v[:-1], v[1:]
    dropped = -math.inf
    ub = math.inf
    for _ in range(max_rounds):
        h = tr - tl
        cell = np.maximum(vl, vr) + C * h * h / 8.0
        ub = max(float(cell.max()), dropped)
        if ub - best <= tol or (stop_below is not None and ub < stop_below):
            break
        live = cell > best + 0.5 * tol
        if stop_below is not None:
            live &= cell >= stop_below
        if (~live).any():
            dropped = max(dropped, float(cell[~live].max()))
        tl, tr, vl, vr = tl[live], tr[live], vl[live], vr[live]
        if len(tl) == 0:
            ub = dropped
            break
        m = 0.5 * (tl + tr)
        vm, am = f(m)
        best = max(best, float(vm.max()))
        best_aux = max(best_aux, float(am.max()))
        tl, tr = np.concatenate([tl, m]), np.concatenate([m, tr])
        vl, vr = np.concatenate([vl, vm]), np.concatenate([vm, vr])
    return best, best_aux, ub


@lru_cache(maxsize=256)
def _pair(Ri: Region, Rj: Region, tol: float) -> PairDistance:
    return PairDistance(Ri, Rj, tol)


def extremal(Ri: Region, Rj: Region, d, si=None, sj=None, *, tol: float = 1e-9) -> Extremal:
    """Extremal distances between R_i placed at p_i and R_j at p_i + d.

    d: (K,2) (or (2,)) mm; si, sj: per-pose axis scales (K,2) or None (unit). Returns
    Extremal(dmin, dmax, err) with arrays (K,) in mm; |error| <= err <= tol for smooth regions,
    err = 0 (exact up to rounding) for polygons and point sets.
    """
    return _pair(Ri, Rj, float(tol))(d, si, sj)


def variability(Ri: Region, Rj: Region, d, si=None, sj=None, *, tol: float = 1e-9) -> np.ndarray:
    """Link-length variability D_max - D_min (mm), (K,); certified within 2 err of the truth."""
    e = extremal(Ri, Rj, d, si, sj, tol=tol)
    return e.dmax - e.dmin


def angle_lipschitz(Ri: Region, Rj: Region, L: float) -> float:
    """Bound on |dV/dtheta| (mm/rad) of V(theta) = variability at d = L (cos theta, sin theta).

    ``2 L rho / (L - rho)`` with rho = R_i.circumradius + R_j.circumradius (inf when L <= rho);
    exactly 0 for two circles (V constant). Derivation: D_max and D_min are support-type functions
    whose angular derivatives are <d + m*, u_perp>-like terms; at d = L u, |m*| <= rho, the maximiser
    direction lies within asin(rho/L) of u, which bounds each derivative by L rho / (L - rho).
    """
    if isinstance(Ri, CircleRegion) and isinstance(Rj, CircleRegion):
        return 0.0
    rho = Ri.circumradius + Rj.circumradius
    L = float(L)
    if L <= rho:
        return math.inf
    return 2.0 * L * rho / (L - rho)


def first_order_variability(Ri: Region, Rj: Region, u) -> np.ndarray:
    """First-order estimate w_i(u) + w_j(u) of the variability along unit directions u (...,2) (mm).

    Its error is O(size^2 / L); a cheap guide, not the answer.
    """
    u = np.asarray(u, dtype=float)
    return Ri.width(u) + Rj.width(u)
