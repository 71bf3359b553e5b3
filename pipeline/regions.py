"""Tolerance regions of joint placement, relative to the joint's nominal point (the origin).

Every region is a compact, simply connected set in the machine's axes (millimetres). The actual joint
lies anywhere in ``p + R`` where ``p`` is its nominal position. Regions are immutable.

YAML forms accepted by :func:`make_region` (the value of a ``tolerance:`` key)::

    {box: [hx, hy]}                     # the rectangle |x| <= hx, |y| <= hy
    {box: {hx, hy, angle_deg}}          # the same rectangle rotated by angle_deg (default 0)
    {circle: r} | {circle: {r}}
    {ellipse: {a, b, angle_deg}}        # semi-axes a, b; a along angle_deg (default 0)
    {polygon: [[x, y], ...]}            # simple polygon, convex or not, containing the origin
    {points: [[x, y], ...]}             # a measured finite set of positions

Decisions (documented here, tested in ``tests/test_regions.py``):

* ``polygon``: at least 3 vertices, finite, no two equal, non-zero area, no two edges meeting except
  consecutive edges at their shared vertex (a fold back along the same line counts as an
  intersection), and the origin inside or on the boundary (a compact region contains its boundary).
  Vertices are stored counter-clockwise; indices in error messages refer to the input order.
* ``points``: at least one point, finite, no duplicates; the convex hull (a point, segment or
  polygon) must contain the origin (inside or on the boundary), so a single point must be the origin.
  The region is the finite set itself: ``D_min`` uses the points, ``D_max`` their hull.
* ``angle_deg`` is optional and defaults to 0 for ``box`` and ``ellipse``.

Errors are :class:`~pipeline.errors.RegionError` whose message starts with the sub-path it is
about (``"box[1]: must be > 0"``, ``"ellipse.b: must be > 0"``,
``"polygon: self-intersecting (edges 0 and 2)"``).

Ellipses are stored as ``{A w : |w| <= 1}`` with ``A = R(angle) diag(a, b)``; circles are the special
case ``A = r I``. ``scaled(sx, sy)`` maps a region through ``diag(sx, sy)``.
"""
from __future__ import annotations

import difflib
import math
from numbers import Real
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import RegionError

__all__ = [
    "Region",
    "BoxRegion",
    "CircleRegion",
    "EllipseRegion",
    "PolygonRegion",
    "PointsRegion",
    "REGION_KINDS",
    "make_region",
    "convex_hull",
    "ellipse_from_matrix",
]

REGION_KINDS = ("box", "circle", "ellipse", "polygon", "points")


# ----------------------------------------------------------------------------------------------
# small geometry helpers
# ----------------------------------------------------------------------------------------------

def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z of (a - o) x (b - o), broadcasting over leading axes."""
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def convex_hull(pts: np.ndarray) -> np.ndarray:
    """CCW convex hull (Andrew's monotone chain) of points (n,2) in mm; collinear points dropped.

    Returns (h,2) with h >= 1 (one point, two for a segment, else a CCW polygon).
    """
    p = np.unique(np.asarray(pts, dtype=float).reshape(-1, 2), axis=0)  # sorted by x then y
    if len(p) <= 2:
        return p.copy()
    if len(p) > 200:
        from scipy.spatial import ConvexHull, QhullError
        try:
            v = ConvexHull(p).vertices  # CCW in 2-D
            return p[v]
        except QhullError:  # all collinear: fall through to the exact chain
            pass
    lower: list[np.ndarray] = []
    for q in p:
        while len(lower) >= 2 and _cross(lower[-2], lower[-1], q) <= 0:
            lower.pop()
        lower.append(q)
    upper: list[np.ndarray] = []
    for q in p[::-1]:
        while len(upper) >= 2 and _cross(upper[-2], upper[-1], q) <= 0:
            upper.pop()
        upper.append(q)
    h = np.array(lower[:-1] + upper[:-1])
    return h


def _polygon_area(v: np.ndarray) -> float:
    """Signed area (mm^2) of a closed polygon (n,2); > 0 when CCW."""
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _point_in_closed_polygon(p: np.ndarray, v: np.ndarray) -> bool:
    """True if point p (2,) lies inside or on the boundary of the simple polygon v (n,2)."""
    a, b = v, np.roll(v, -1, axis=0)
    ab = b - a
    ap = p - a
    cr = ab[:, 0] * ap[:, 1] - ab[:, 1] * ap[:, 0]
    t = np.einsum("ij,ij->i", ap, ab) / np.einsum("ij,ij->i", ab, ab)
    scale = max(1.0, float(np.abs(v).max()))
    on_edge = (np.abs(cr) <= 1e-14 * scale * scale) & (t >= 0) & (t <= 1)
    if on_edge.any():
        return True
    cond = (a[:, 1] > p[1]) != (b[:, 1] > p[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = a[:, 0] + (p[1] - a[:, 1]) * ab[:, 0] / ab[:, 1]
    return bool(np.count_nonzero(cond & (p[0] < xint)) % 2 == 1)


def _first_self_intersection(v: np.ndarray) -> tuple[int, int] | None:
    """First pair of edges (i, j), i < j, of the closed polyline v (n,2) that meet improperly.

    Edge i joins v[i] and v[i+1 mod n]. Consecutive edges may share their common vertex only; they
    meet improperly when they fold back along one line. Non-consecutive edges must not touch at all
    (closed-segment test, collinear overlaps included).
    """
    n = len(v)
    a, b = v, np.roll(v, -1, axis=0)
    d = b - a
    # consecutive edges i, i+1: fold-back along one line
    dn = np.roll(d, -1, axis=0)
    cr = d[:, 0] * dn[:, 1] - d[:, 1] * dn[:, 0]
    dot = np.einsum("ij,ij->i", d, dn)
    scale = float(np.abs(d).max()) ** 2
    fold = np.nonzero((np.abs(cr) <= 1e-14 * scale) & (dot < 0))[0]
    hits: list[tuple[int, int]] = [tuple(sorted((int(i), int((i + 1) % n)))) for i in fold]
    if n > 3:
        i, j = np.triu_indices(n, k=2)
        keep = ~((i == 0) & (j == n - 1))
        i, j = i[keep], j[keep]
        p1, p2, q1, q2 = a[i], b[i], a[j], b[j]
        o1 = _cross(p1, p2, q1)
        o2 = _cross(p1, p2, q2)
        o3 = _cross(q1, q2, p1)
        o4 = _cross(q1, q2, p2)
        tol = 1e-14 * max(scale, 1e-300)
        z1, z2, z3, z4 = (np.abs(o) <= tol for o in (o1, o2, o3, o4))
        s1, s2, s3, s4 = (np.sign(o) * ~z for o, z in ((o1, z1), (o2, z2), (o3, z3), (o4, z4)))
        proper = (s1 * s2 < 0) & (s3 * s4 < 0)

        def on_seg(p, q, r):  # r on closed segment pq, given collinear
            return ((np.minimum(p[:, 0], q[:, 0]) <= r[:, 0]) & (r[:, 0] <= np.maximum(p[:, 0], q[:, 0]))
                    & (np.minimum(p[:, 1], q[:, 1]) <= r[:, 1]) & (r[:, 1] <= np.maximum(p[:, 1], q[:, 1])))

        touch = ((z1 & on_seg(p1, p2, q1)) | (z2 & on_seg(p1, p2, q2))
                 | (z3 & on_seg(q1, q2, p1)) | (z4 & on_seg(q1, q2, p2)))
        bad = np.nonzero(proper | touch)[0]
        hits += [(int(i[k]), int(j[k])) for k in bad]
    return min(hits) if hits else None


def _ear_clip(v: np.ndarray) -> list[np.ndarray]:
    """Triangulate a simple CCW polygon (n,2) by ear clipping; returns a list of (3,2) triangles."""
    idx = list(range(len(v)))
    # drop straight (180 deg) vertices: they do not change the region
    changed = True
    while changed and len(idx) > 3:
        changed = False
        for k in range(len(idx)):
            o, a, b = v[idx[k - 1]], v[idx[k]], v[idx[(k + 1) % len(idx)]]
            if abs(float(_cross(o, a, b))) <= 1e-14 * float(np.abs(v).max()) ** 2:
                idx.pop(k)
                changed = True
                break
    tris: list[np.ndarray] = []
    guard = 0
    while len(idx) > 3:
        guard += 1
        if guard > 10 * len(v) ** 2:  # pragma: no cover - simple polygons always have ears
            raise RegionError("polygon: triangulation failed")
        m = len(idx)
        for k in range(m):
            ip, ic, inx = idx[k - 1], idx[k], idx[(k + 1) % m]
            o, a, b = v[ip], v[ic], v[inx]
            if _cross(o, a, b) <= 0:
                continue
            others = np.array([v[t] for t in idx if t not in (ip, ic, inx)])
            if len(others):
                c1 = _cross(o, a, others)
                c2 = _cross(a, b, others)
                c3 = _cross(b, o, others)
                if np.any((c1 >= 0) & (c2 >= 0) & (c3 >= 0)):
                    continue
            tris.append(np.array([o, a, b]))
            idx.pop(k)
            break
    tris.append(v[idx].copy())
    return tris


def ellipse_from_matrix(A: np.ndarray) -> tuple[float, float, float]:
    """Semi-axes (a >= b, mm) and angle (rad, of the a axis) of the ellipse {A w : |w| <= 1}."""
    U, S, _ = np.linalg.svd(np.asarray(A, dtype=float))
    if np.linalg.det(U) < 0:
        U[:, 1] = -U[:, 1]
    ang = math.atan2(U[1, 0], U[0, 0])
    # canonical angle in (-pi/2, pi/2]
    if ang > math.pi / 2:
        ang -= math.pi
    elif ang <= -math.pi / 2:
        ang += math.pi
    return float(S[0]), float(S[1]), float(ang)


def _rot(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


# ----------------------------------------------------------------------------------------------
# region classes
# ----------------------------------------------------------------------------------------------

class Region:
    """Base class of tolerance regions (immutable). Lengths in mm, relative to the nominal point."""

    kind: str = ""
    convex: bool = True
    smooth: bool = False
    __slots__ = ()

    def __setattr__(self, name, value):  # immutability
        raise AttributeError(f"{type(self).__name__} is immutable")

    def _set(self, **kw: Any) -> None:
        for k, v in kw.items():
            object.__setattr__(self, k, v)

    # -- common API --------------------------------------------------------------------------
    @property
    def circumradius(self) -> float:
        """max |r| over the region (mm)."""
        raise NotImplementedError

    def hull(self) -> np.ndarray | None:
        """CCW convex hull vertices (n,2) in mm; None for smooth regions (ellipse, circle)."""
        raise NotImplementedError

    def hull_scaled(self, s: np.ndarray) -> np.ndarray:
        """Hull vertices under per-pose axis scales s (K,2): (K,n,2) = hull * s[:,None,:]."""
        h = self.hull()
        if h is None:
            raise TypeError(f"{self.kind} region has no polygonal hull")
        return h[None, :, :] * np.asarray(s, dtype=float)[:, None, :]

    def support(self, u: np.ndarray) -> np.ndarray:
        """Support function h(u) = max <r, u> over the region, u (...,2) -> (...) mm."""
        h = self.hull()
        return np.max(np.asarray(u, dtype=float) @ h.T, axis=-1)

    def support_point(self, u: np.ndarray) -> np.ndarray:
        """A point of the region attaining h(u), (...,2) -> (...,2)."""
        h = self.hull()
        k = np.argmax(np.asarray(u, dtype=float) @ h.T, axis=-1)
        return h[k]

    def width(self, u: np.ndarray) -> np.ndarray:
        """Width along u: h(u) + h(-u) (mm; |u| = 1 for a true width)."""
        u = np.asarray(u, dtype=float)
        return self.support(u) + self.support(-u)

    def scaled(self, sx: float, sy: float) -> "Region":
        """The image diag(sx, sy) R (sx, sy > 0) as a region."""
        raise NotImplementedError

    def boundary(self, n: int = 256) -> np.ndarray:
        """Boundary polyline (closed implicitly) for plotting, mm."""
        return self.hull()

    def convex_pieces(self) -> list[np.ndarray] | None:
        """Convex pieces whose union is the region: list of vertex arrays (m,2) (m = 1 for a point).

        Convex polygons give [hull]; non-convex polygons a triangulation; point sets one piece per
        point; smooth regions None (they are convex: use the region itself).
        """
        return [self.hull()]

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._repr_args()})"

    def _repr_args(self) -> str:  # pragma: no cover - overridden
        return ""


class BoxRegion(Region):
    """The rectangle |x'| <= hx, |y'| <= hy, with (x', y') the machine axes rotated by ``angle`` (rad)."""

    kind = "box"
    convex = True
    smooth = False
    __slots__ = ("hx", "hy", "angle", "_hull")

    def __init__(self, hx: float, hy: float, angle: float = 0.0):
        if not (hx > 0 and hy > 0 and math.isfinite(hx) and math.isfinite(hy)):
            raise RegionError("box: half-sizes must be finite and > 0", (hx, hy))
        self._set(hx=float(hx), hy=float(hy), angle=float(angle))
        c = np.array([[hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]], dtype=float)
        if angle:
            c = c @ _rot(angle).T
        self._set(_hull=_frozen(c))

    @property
    def circumradius(self) -> float:
        return math.hypot(self.hx, self.hy)

    def hull(self) -> np.ndarray:
        return self._hull

    def scaled(self, sx: float, sy: float) -> Region:
        if self.angle == 0.0:
            return BoxRegion(self.hx * sx, self.hy * sy)
        return PolygonRegion(self._hull * np.array([sx, sy]), _trusted=True)

    def _repr_args(self) -> str:
        return f"hx={self.hx!r}, hy={self.hy!r}, angle={self.angle!r}"


class EllipseRegion(Region):
    """The ellipse {A w : |w| <= 1}, A = R(angle) diag(a, b); a, b semi-axes (mm), angle in rad."""

    kind = "ellipse"
    convex = True
    smooth = True
    __slots__ = ("a", "b", "angle", "matrix", "quad")

    def __init__(self, a: float, b: float, angle: float = 0.0):
        if not (a > 0 and b > 0 and math.isfinite(a) and math.isfinite(b)):
            raise RegionError("ellipse: semi-axes must be finite and > 0", (a, b))
        A = _rot(angle) @ np.diag([a, b])
        self._set(a=float(a), b=float(b), angle=float(angle), matrix=_frozen(A))
        Q = A @ A.T
        self._set(quad=_frozen([Q[0, 0], Q[0, 1], Q[1, 1]]))

    @classmethod
    def from_matrix(cls, A: np.ndarray) -> "EllipseRegion":
        """The ellipse {A w : |w| <= 1} for a non-singular 2x2 matrix A."""
        a, b, ang = ellipse_from_matrix(A)
        return cls(a, b, ang)

    @property
    def circumradius(self) -> float:
        return max(self.a, self.b)

    @property
    def inradius(self) -> float:
        """min |r| over the boundary: the smaller semi-axis (mm)."""
        return min(self.a, self.b)

    def hull(self) -> None:
        return None

    def support(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        q11, q12, q22 = self.quad
        return np.sqrt(np.maximum(q11 * u[..., 0] ** 2 + 2 * q12 * u[..., 0] * u[..., 1] + q22 * u[..., 1] ** 2, 0.0))

    def support_point(self, u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        q11, q12, q22 = self.quad
        qx = q11 * u[..., 0] + q12 * u[..., 1]
        qy = q12 * u[..., 0] + q22 * u[..., 1]
        h = self.support(u)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.stack([qx / h, qy / h], axis=-1)
        return np.where((h > 0)[..., None], out, 0.0)

    def scaled(self, sx: float, sy: float) -> Region:
        A = np.diag([sx, sy]) @ self.matrix
        if isinstance(self, CircleRegion) and sx == sy:
            return CircleRegion(self.r * sx)
        return EllipseRegion.from_matrix(A)

    def boundary(self, n: int = 256) -> np.ndarray:
        t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        return np.stack([np.cos(t), np.sin(t)], axis=-1) @ self.matrix.T

    def convex_pieces(self) -> None:
        return None

    def _repr_args(self) -> str:
        return f"a={self.a!r}, b={self.b!r}, angle={self.angle!r}"


class CircleRegion(EllipseRegion):
    """The disc of radius r (mm) about the nominal point."""

    kind = "circle"
    __slots__ = ("r",)

    def __init__(self, r: float):
        if not (r > 0 and math.isfinite(r)):
            raise RegionError("circle: must be finite and > 0", r)
        super().__init__(r, r, 0.0)
        self._set(r=float(r))

    def _repr_args(self) -> str:
        return f"r={self.r!r}"


class PolygonRegion(Region):
    """A simple polygon (convex or not) containing the nominal point; vertices stored CCW (mm)."""

    kind = "polygon"
    smooth = False
    __slots__ = ("vertices", "convex", "_hull", "_pieces")

    def __init__(self, vertices: Sequence[Sequence[float]], *, _trusted: bool = False):
        v = np.asarray(vertices, dtype=float)
        if not _trusted:
            _validate_polygon(v, "polygon")
        if _polygon_area(v) < 0:
            v = v[::-1]
        hull = convex_hull(v)
        convex = len(hull) == len(_drop_straight(v))
        self._set(vertices=_frozen(v), convex=bool(convex), _hull=_frozen(hull), _pieces=None)

    @property
    def circumradius(self) -> float:
        return float(np.max(np.hypot(self.vertices[:, 0], self.vertices[:, 1])))

    def hull(self) -> np.ndarray:
        return self._hull

    def scaled(self, sx: float, sy: float) -> Region:
        return PolygonRegion(self.vertices * np.array([sx, sy]), _trusted=True)

    def boundary(self, n: int = 256) -> np.ndarray:
        """The vertices themselves (the exact boundary polyline); n is ignored."""
        return self.vertices

    def convex_pieces(self) -> list[np.ndarray]:
        if self.convex:
            return [self._hull]
        if self._pieces is None:
            self._set(_pieces=tuple(_frozen(t) for t in _ear_clip(np.array(self.vertices))))
        return list(self._pieces)

    def _repr_args(self) -> str:
        return f"{self.vertices.tolist()!r}"


class PointsRegion(Region):
    """A finite measured set of positions (mm); D_min uses the points, D_max their convex hull."""

    kind = "points"
    smooth = False
    __slots__ = ("points", "convex", "_hull", "measured")

    def __init__(self, points: Sequence[Sequence[float]], *, _trusted: bool = False, measured=None):
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        if not _trusted:
            _validate_points(p, "points")
        self._set(points=_frozen(p), convex=bool(len(p) == 1), _hull=_frozen(convex_hull(p)),
                  measured=_frozen(p if measured is None else np.asarray(measured, dtype=float)))

    def reduced(self, rho: float) -> "PointsRegion":
        """The points that can be the nearest point of the set to some point at distance >= ``rho``
        (exact: see :func:`nearest_candidates`); ``measured`` keeps every point. Same hull, so the
        same D_max; the same D_min for every joint vector whose D_min is at least ``rho``."""
        if not rho > 0 or len(self.points) <= 3:
            return self
        keep = nearest_candidates(self.points, rho)
        if keep.all():
            return self
        return PointsRegion(self.points[keep], _trusted=True, measured=self.measured)

    @property
    def circumradius(self) -> float:
        return float(np.max(np.hypot(self.points[:, 0], self.points[:, 1])))

    def hull(self) -> np.ndarray:
        return self._hull

    def scaled(self, sx: float, sy: float) -> Region:
        s = np.array([sx, sy])
        return PointsRegion(self.points * s, _trusted=True, measured=self.measured * s)

    def boundary(self, n: int = 256) -> np.ndarray:
        """Every measured point (also those the reduction dropped); n is ignored."""
        return self.measured

    def convex_pieces(self) -> list[np.ndarray]:
        return [self.points[k:k + 1] for k in range(len(self.points))]

    def _repr_args(self) -> str:
        return f"{self.points.tolist()!r}"


def nearest_candidates(p: np.ndarray, rho: float) -> np.ndarray:
    """Mask of the points of ``p`` that can be the nearest point of the set to some x with
    |x - p_k| >= rho.

    p_k is nearest to x iff the open disc D(x, |x - p_k|) holds no other point; that disc contains the
    disc of radius rho tangent at p_k towards x, so p_k can be nearest at distance >= rho only if some
    such rho-disc (direction u) is empty. Point q lies in it iff u.(q - p_k) > |q - p_k|^2 / (2 rho):
    an open arc of directions of half-width arccos(|q - p_k| / (2 rho)). p_k is kept iff those arcs do
    not cover the circle (arcs shrunk by 1e-9 rad, so rounding only ever keeps more points). Hull
    vertices are always kept."""
    n = len(p)
    keep = np.ones(n, dtype=bool)
    h = convex_hull(p)
    if len(h) >= 3:
        # a point deeper than D^2 / (2 rho) inside the hull is blocked in every direction u by the hull
        # vertex extreme in u (u.(q - p) >= depth > |q - p|^2 / (2 rho)): only the band near the boundary
        a, b = h, np.roll(h, -1, axis=0)
        e = b - a
        depth = (_cross(a[None], b[None], p[:, None]) / np.hypot(e[:, 0], e[:, 1])[None]).min(1)
        diam = float(np.max(np.hypot(*(h[:, None, :] - h[None, :, :]).transpose(2, 0, 1))))
        keep = depth <= diam * diam / (2.0 * rho) * (1 + 1e-9) + 1e-12
    cand = np.flatnonzero(keep)
    q = p[cand]  # the blockers: fewer than all points only ever keeps more
    two_pi = 2.0 * math.pi
    chunk = max(1, 200_000 // max(len(q), 1))
    for c0 in range(0, len(cand), chunk):
        idx = cand[c0:c0 + chunk]
        v = q[None, :, :] - p[idx, None, :]                      # (c, m, 2): q - p_k
        dist = np.hypot(v[..., 0], v[..., 1])
        blocks = (dist > 0) & (dist < 2.0 * rho)
        w = np.where(blocks, np.arccos(np.minimum(dist / (2.0 * rho), 1.0)) - 1e-9, -1.0)
        blocks &= w > 0
        th = np.arctan2(v[..., 1], v[..., 0]) % two_pi
        s0 = np.where(blocks, th - w, -100.0)                    # non-blocking: an empty arc far left
        e0 = np.where(blocks, th + w, -100.0)
        S = np.concatenate([s0, s0 - two_pi, s0 + two_pi], axis=1)
        E = np.concatenate([e0, e0 - two_pi, e0 + two_pi], axis=1)
        order = np.argsort(S, axis=1, kind="stable")
        S = np.take_along_axis(S, order, 1)
        E = np.take_along_axis(E, order, 1)
        reach = np.maximum.accumulate(E, axis=1)
        prev = np.concatenate([np.full((len(idx), 1), -np.inf), reach[:, :-1]], axis=1)
        gap = (S >= prev) & (prev <= two_pi) & (S >= 0.0)
        keep[idx] = gap.any(axis=1) | (reach[:, -1] <= two_pi)
    return keep


def _drop_straight(v: np.ndarray) -> np.ndarray:
    """Vertices of a closed polygon without its 180-degree (collinear) vertices."""
    c = _cross(np.roll(v, 1, axis=0), v, np.roll(v, -1, axis=0))
    scale = float(np.abs(v).max()) ** 2
    return v[np.abs(c) > 1e-14 * scale]


# ----------------------------------------------------------------------------------------------
# validation and make_region
# ----------------------------------------------------------------------------------------------

def _suggest(word: str, valid: Sequence[str]) -> str:
    m = difflib.get_close_matches(str(word), list(valid), n=1, cutoff=0.5)
    return f"; did you mean '{m[0]}'?" if m else ""


#: Admissible sizes (half-widths, radii, semi-axes) and coordinates of a region, in mm: from 1 nm
#: (far below any process, and far above subnormal numbers) to 1 m.
REGION_SIZE_RANGE = (1e-6, 1e3)
#: Any number read here is at most this in magnitude (regions; fields add their own checks).
NUMBER_MAX = 1e15


def _number(x: Any, path: str, *, positive: bool = False, bound: float = NUMBER_MAX) -> float:
    """A finite number of magnitude <= ``bound``; ``positive``: within REGION_SIZE_RANGE."""
    if isinstance(x, bool) or not isinstance(x, Real):
        raise RegionError(f"{path}: expected a number, got {type(x).__name__} {str(x)[:40]}", x)
    if isinstance(x, int) and abs(x) > NUMBER_MAX:
        raise RegionError(f"{path}: out of range (an integer of {len(str(abs(x)))} digits)", x)
    v = float(x)
    if not math.isfinite(v):
        raise RegionError(f"{path}: must be finite, got {x!r}", x)
    if positive and not REGION_SIZE_RANGE[0] <= v <= REGION_SIZE_RANGE[1]:
        raise RegionError(f"{path}: must be in [{REGION_SIZE_RANGE[0]:g}, {REGION_SIZE_RANGE[1]:g}] mm, "
                          f"got {v:g}", x)
    if abs(v) > bound:
        raise RegionError(f"{path}: must be in [{-bound:g}, {bound:g}], got {v:g}", x)
    return v


def _mapping(obj: Any, path: str, required: Sequence[str], optional: Sequence[str] = ()) -> dict:
    valid = list(required) + list(optional)
    for k in obj:
        if k not in valid:
            raise RegionError(f"{path}: unknown key '{k}' (valid: {', '.join(valid)}){_suggest(k, valid)}", obj)
    for k in required:
        if k not in obj:
            raise RegionError(f"{path}.{k}: missing (required: {', '.join(required)})", obj)
    return dict(obj)


def _point_list(obj: Any, path: str, min_len: int) -> np.ndarray:
    if isinstance(obj, (str, bytes)) or not isinstance(obj, Sequence):
        raise RegionError(f"{path}: expected a list of [x, y] points, got {type(obj).__name__}", obj)
    if len(obj) < min_len:
        what = "vertices" if min_len > 1 else "point"
        raise RegionError(f"{path}: needs at least {min_len} {what}, got {len(obj)}", obj)
    out = np.empty((len(obj), 2))
    for k, p in enumerate(obj):
        if isinstance(p, (str, bytes)) or not isinstance(p, Sequence) or len(p) != 2:
            raise RegionError(f"{path}[{k}]: expected [x, y], got {p!r}", obj)
        out[k, 0] = _number(p[0], f"{path}[{k}][0]", bound=REGION_SIZE_RANGE[1])
        out[k, 1] = _number(p[1], f"{path}[{k}][1]", bound=REGION_SIZE_RANGE[1])
    return out


def _check_duplicates(p: np.ndarray, path: str, what: str) -> None:
    if len(p) < 2:
        return
    order = np.lexsort((p[:, 1], p[:, 0]))
    q = p[order]
    same = np.nonzero(np.all(q[1:] == q[:-1], axis=1))[0]
    if len(same):
        pairs = sorted((min(order[k], order[k + 1]), max(order[k], order[k + 1])) for k in same)
        i, j = pairs[0]
        raise RegionError(f"{path}[{j}]: duplicate of {what} {i} ({p[i, 0]:g}, {p[i, 1]:g})", p)


def _validate_polygon(v: np.ndarray, path: str) -> None:
    if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
        raise RegionError(f"{path}: needs at least 3 vertices, got {len(v)}", v)
    if not np.all(np.isfinite(v)):
        raise RegionError(f"{path}: vertices must be finite", v)
    _check_duplicates(v, path, "vertex")
    scale = float(np.abs(v).max())
    if len(convex_hull(v)) <= 2:  # all vertices on one line
        raise RegionError(f"{path}: zero area (all vertices on one line)", v)
    hit = _first_self_intersection(v)
    if hit is not None:
        raise RegionError(f"{path}: self-intersecting (edges {hit[0]} and {hit[1]})", v)
    if abs(_polygon_area(v)) <= 1e-12 * scale * scale:  # pragma: no cover - simple + non-collinear
        raise RegionError(f"{path}: zero area", v)
    if not _point_in_closed_polygon(np.zeros(2), v):
        raise RegionError(f"{path}: does not contain its nominal point (0, 0)", v)


def _validate_points(p: np.ndarray, path: str) -> None:
    if len(p) < 1:
        raise RegionError(f"{path}: needs at least 1 point, got 0", p)
    if not np.all(np.isfinite(p)):
        raise RegionError(f"{path}: points must be finite", p)
    _check_duplicates(p, path, "point")
    h = convex_hull(p)
    o = np.zeros(2)
    if len(h) == 1:
        ok = bool(np.all(h[0] == 0))
    elif len(h) == 2:
        a, b = h
        ab = b - a
        t = float(np.dot(-a, ab) / np.dot(ab, ab))
        ok = 0 <= t <= 1 and float(np.hypot(*(a + t * ab))) <= 1e-12 * max(1.0, float(np.abs(h).max()))
    else:
        ok = _point_in_closed_polygon(o, h)
    if not ok:
        raise RegionError(f"{path}: convex hull does not contain the nominal point (0, 0)", p)


def make_region(obj: Any) -> Region:
    """Build a region from its YAML value, a mapping with exactly one kind key (see module doc).

    Raises RegionError whose message starts with the sub-path ("box[1]: must be > 0").
    """
    if isinstance(obj, Region):
        return obj
    if not isinstance(obj, Mapping):
        raise RegionError(
            f"expected a mapping with one region kind ({', '.join(REGION_KINDS)}), got {type(obj).__name__} {obj!r}",
            obj)
    if len(obj) != 1:
        keys = ", ".join(map(str, obj)) or "none"
        raise RegionError(f"expected exactly one region kind ({', '.join(REGION_KINDS)}), got {keys}", obj)
    (kind, val), = obj.items()
    if kind not in REGION_KINDS:
        raise RegionError(
            f"unknown region kind '{kind}' (valid: {', '.join(REGION_KINDS)}){_suggest(kind, REGION_KINDS)}", obj)
    try:
        return _BUILDERS[kind](val)
    except RegionError:
        raise
    except (TypeError, ValueError) as exc:  # pragma: no cover - defensive
        raise RegionError(f"{kind}: {exc}", obj) from exc


def _build_box(val: Any) -> Region:
    if isinstance(val, Mapping):
        m = _mapping(val, "box", ("hx", "hy"), ("angle_deg",))
        hx = _number(m["hx"], "box.hx", positive=True)
        hy = _number(m["hy"], "box.hy", positive=True)
        ang = _number(m.get("angle_deg", 0.0), "box.angle_deg", bound=720.0)
        return BoxRegion(hx, hy, math.radians(ang))
    if isinstance(val, (str, bytes)) or not isinstance(val, Sequence):
        raise RegionError(f"box: expected [hx, hy] or {{hx, hy, angle_deg}}, got {val!r}", val)
    if len(val) != 2:
        raise RegionError(f"box: expected [hx, hy] (2 numbers), got {len(val)}", val)
    hx = _number(val[0], "box[0]", positive=True)
    hy = _number(val[1], "box[1]", positive=True)
    return BoxRegion(hx, hy)


def _build_circle(val: Any) -> Region:
    if isinstance(val, Mapping):
        m = _mapping(val, "circle", ("r",))
        return CircleRegion(_number(m["r"], "circle.r", positive=True))
    return CircleRegion(_number(val, "circle", positive=True))


def _build_ellipse(val: Any) -> Region:
    if not isinstance(val, Mapping):
        raise RegionError(f"ellipse: expected {{a, b, angle_deg}}, got {val!r}", val)
    m = _mapping(val, "ellipse", ("a", "b"), ("angle_deg",))
    a = _number(m["a"], "ellipse.a", positive=True)
    b = _number(m["b"], "ellipse.b", positive=True)
    ang = _number(m.get("angle_deg", 0.0), "ellipse.angle_deg", bound=720.0)
    if a == b and ang == 0.0:
        return EllipseRegion(a, b, 0.0)
    return EllipseRegion(a, b, math.radians(ang))


def _build_polygon(val: Any) -> Region:
    v = _point_list(val, "polygon", 3)
    return PolygonRegion(v)


def _build_points(val: Any) -> Region:
    p = _point_list(val, "points", 1)
    return PointsRegion(p)


_BUILDERS = {
    "box": _build_box,
    "circle": _build_circle,
    "ellipse": _build_ellipse,
    "polygon": _build_polygon,
    "points": _build_points,
}
