"""Exact 2D clearance between 2.5D part profiles (numpy only).

Every profile of the plan (``pipeline.parts``) is a *hull of discs*: a ``Disc(center, r)`` is a hull of
one disc, a ``HullOfDiscs(centers, radii)`` the convex hull of its discs (a binary link is a stadium,
a plate the hull of its joint bosses). A prism's material is its profile minus its holes (discs).

Signed distance convention (millimetres): positive = Euclidean gap between the two sets, negative =
they overlap; for two convex profiles the negative value is minus the penetration depth (the shortest
translation that separates them).

The one general algorithm (:func:`hull_sd`) is exact for any radii.  For convex A and B,
``sd(A, B) = max_u [min_b <b,u> - max_a <a,u>] = -min_u h_M(u)`` with ``M = A (+) (-B)``; for hulls of
discs ``h_M(u) = max_{k,l} (<c_k - d_l, u> + r_k + s_l)``, the upper envelope of N = n*m sinusoids of
the direction angle.  Its minimum over the circle lies either at the minimum of one sinusoid
(``u = -e_i/|e_i|``) or where the active sinusoid changes, which is where two discs of A tie on
``h_A`` or two of B on ``h_B`` (``h_M(u) = h_A(u) + h_B(-u)``), so evaluating the envelope at those
n*m + n(n-1) + m(m-1) directions gives the exact value.  Rounding in the candidate directions
can only raise the envelope, i.e. lower the reported gap: the computed value errs on the safe side.

The hot path of the sweep, stadium against stadium (two discs of equal radius each), is a
segment-segment distance minus the radii (:func:`stadium_sd`), exact whenever the two segments do not
cross; crossing segments fall back to :func:`hull_sd`.

Holes (bores, pockets): a set S entirely inside a hole (c_h, R) of a body is at distance
``fit = R - max_k(|c_k - c_h| + r_k)`` from that body's material (for a pin disc:
``R - |c_pin - c_h| - r_pin``); a negative ``fit`` is the penetration of S into the hole's wall.  The
signed value of S against a body with holes is ``sd`` of the outer profiles when they are apart, else
``max(sd, fits)``: exact for a pin in its bore, and for a disc the exact penetration depth.  (Holes are
assumed to lie inside their profile, as bores with walls do; if one did not, the value would still be
a lower bound.)

All functions broadcast over leading "configuration" axes: centres may be ``(K, n, 2)`` for K poses.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

__all__ = [
    "Shape",
    "as_shape",
    "point_segment_distance",
    "segment_segment_distance",
    "disc_disc_sd",
    "hull_sd",
    "stadium_sd",
    "profile_sd",
    "hole_fit",
    "body_sd",
    "interval_sd",
    "combine_3d",
    "rigid",
    "set_radius",
]


# ----------------------------------------------------------------------------------------- shapes
@dataclass(frozen=True)
class Shape:
    """A hull of discs in plain arrays: ``centers (n,2)``, ``radii (n,)`` (n = 1 is a disc)."""

    centers: np.ndarray
    radii: np.ndarray

    @property
    def n(self) -> int:
        return int(self.radii.shape[0])

    @property
    def is_stadium(self) -> bool:
        """Two discs (or one) of equal radius: segment (+) disc."""
        return self.n <= 2 and bool(np.all(self.radii == self.radii[0]))


def as_shape(obj: Any) -> Shape:
    """Normalise a ``Disc``/``HullOfDiscs`` (duck-typed: ``center, r`` or ``centers, radii``),
    a :class:`Shape`, or a ``(centers, radii)`` tuple, to a :class:`Shape`.  Hull discs that lie
    inside another disc are dropped (they never touch the hull)."""
    if isinstance(obj, Shape):
        return obj
    if hasattr(obj, "centers") and hasattr(obj, "radii"):
        c, r = obj.centers, obj.radii
    elif hasattr(obj, "center") and hasattr(obj, "r"):
        c, r = [obj.center], [obj.r]
    elif isinstance(obj, tuple) and len(obj) == 2:
        c, r = obj
    else:
        raise TypeError(f"not a profile: {obj!r}")
    c = np.asarray(c, dtype=float).reshape(-1, 2)
    r = np.broadcast_to(np.asarray(r, dtype=float), (c.shape[0],)).copy()
    if c.shape[0] > 1:  # drop discs contained in another kept disc (they cannot reach the hull)
        keep = list(range(c.shape[0]))
        for i in range(c.shape[0]):
            others = [j for j in keep if j != i]
            if any(np.hypot(*(c[i] - c[j])) + r[i] <= r[j] for j in others):
                keep.remove(i)
        c, r = c[keep], r[keep]
    return Shape(c, r)


def rigid(points: np.ndarray, angle: np.ndarray, pivot: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Move ``points (n,2)`` rigidly: rotate by ``angle (K,)`` about ``pivot (2,)`` then put the pivot
    at ``target (K,2)``.  Returns ``(K, n, 2)``."""
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    q = np.asarray(points, dtype=float) - np.asarray(pivot, dtype=float)
    x = c[:, None] * q[None, :, 0] - s[:, None] * q[None, :, 1]
    y = s[:, None] * q[None, :, 0] + c[:, None] * q[None, :, 1]
    return np.stack([x, y], axis=-1) + np.asarray(target, dtype=float)[:, None, :]


def set_radius(points: np.ndarray, ref: np.ndarray) -> float:
    """Largest distance from ``ref`` to the generating centres ``points`` (the Hausdorff speed of a
    hull of discs turning about ``ref`` is ``|omega|`` times this: radii do not count)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    return float(np.max(np.linalg.norm(p - np.asarray(ref, dtype=float), axis=-1))) if len(p) else 0.0


# ------------------------------------------------------------------------------ point / segments
def _dot(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def point_segment_distance(p, a, b) -> np.ndarray:
    """Distance from points ``p`` to segments ``[a, b]`` (broadcast, last axis 2; a == b allowed)."""
    p, a, b = (np.asarray(x, dtype=float) for x in (p, a, b))
    ab = b - a
    L2 = _dot(ab, ab)
    t = np.where(L2 > 0, _dot(p - a, ab) / np.where(L2 > 0, L2, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    q = a + t[..., None] * ab
    return np.hypot(*np.moveaxis(p - q, -1, 0))


def _segments_cross(a0, a1, b0, b1) -> np.ndarray:
    """True where closed segments [a0,a1] and [b0,b1] share a point (robust to degenerate ones via the
    distance test the caller applies; here only proper and touching crossings by orientation)."""
    d1 = _cross(a1 - a0, b0 - a0)
    d2 = _cross(a1 - a0, b1 - a0)
    d3 = _cross(b1 - b0, a0 - b0)
    d4 = _cross(b1 - b0, a1 - b0)
    return (d1 * d2 <= 0) & (d3 * d4 <= 0) & ~((d1 == 0) & (d2 == 0))  # collinear: handled by distances


def segment_segment_distance(a0, a1, b0, b1) -> np.ndarray:
    """Euclidean distance between segments (broadcast over leading axes); 0 where they cross."""
    a0, a1, b0, b1 = (np.asarray(x, dtype=float) for x in (a0, a1, b0, b1))
    d = np.minimum(
        np.minimum(point_segment_distance(a0, b0, b1), point_segment_distance(a1, b0, b1)),
        np.minimum(point_segment_distance(b0, a0, a1), point_segment_distance(b1, a0, a1)),
    )
    return np.where(_segments_cross(a0, a1, b0, b1), 0.0, d)


def disc_disc_sd(c1, r1, c2, r2) -> np.ndarray:
    """Signed distance between discs: ``|c1 - c2| - r1 - r2`` (exact, negative = penetration depth)."""
    c1, c2 = np.asarray(c1, dtype=float), np.asarray(c2, dtype=float)
    return np.hypot(*np.moveaxis(c1 - c2, -1, 0)) - r1 - r2


# ---------------------------------------------------------------------------- hulls of discs
@lru_cache(maxsize=256)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(n, 1)


def _crossings(c, r, fill) -> np.ndarray:
    """Directions (..., 2P, 2) where two discs of one hull (centres c (..., n, 2), radii r (n,)) tie on
    its support function, ``<c_i - c_k, u> = r_k - r_i`` (both solutions of each pair that has them; a
    pair that has none gives ``fill`` (..., 1, 2), a harmless candidate)."""
    ii, kk = _pairs(c.shape[-2])
    if not len(ii):
        return c[..., :0, :]
    W = c[..., ii, :] - c[..., kk, :]
    dr = r[kk] - r[ii]
    wn = np.hypot(W[..., 0], W[..., 1])
    ok = wn > np.abs(dr)
    wsafe = np.where(wn > 0, wn, 1.0)
    what = W / wsafe[..., None]
    perp = np.stack([-what[..., 1], what[..., 0]], axis=-1)
    cth = np.where(ok, dr / wsafe, 0.0)
    sth = np.sqrt(np.clip(1.0 - cth * cth, 0.0, 1.0))
    Ua = cth[..., None] * what + sth[..., None] * perp
    Ub = cth[..., None] * what - sth[..., None] * perp
    return np.concatenate([np.where(ok[..., None], Ua, fill), np.where(ok[..., None], Ub, fill)], axis=-2)


def hull_sd(ca, ra, cb, rb) -> np.ndarray:
    """Exact signed distance between the hull of discs ``(ca (...,n,2), ra (n,))`` and
    ``(cb (...,m,2), rb (m,))`` (broadcast over leading axes).  See the module docstring.

    The envelope ``h_M(u) = h_A(u) + h_B(-u)`` changes its active pair only where ``h_A`` or ``h_B``
    changes its active disc, so its minimum is at one of: the minimum of a pair's sinusoid
    (``u = -(c_k - d_l)/|c_k - d_l|``, all n*m pairs), a tie of two discs of A, or a tie of two discs of
    B (their n(n-1) and m(m-1) directions). Extra candidates only evaluate the envelope where it is
    higher, so this superset gives the exact minimum; evaluating ``h_A`` and ``h_B`` separately costs
    n + m per direction instead of n*m."""
    ca, cb = np.asarray(ca, dtype=float), np.asarray(cb, dtype=float)
    ra, rb = np.asarray(ra, dtype=float), np.asarray(rb, dtype=float)
    lead = np.broadcast_shapes(ca.shape[:-2], cb.shape[:-2])
    n, m = ca.shape[-2], cb.shape[-2]
    if n == 1 and m == 1:
        return disc_disc_sd(ca[..., 0, :], ra[0], cb[..., 0, :], rb[0]) * np.ones(lead)
    ca = np.broadcast_to(ca, lead + (n, 2))
    cb = np.broadcast_to(cb, lead + (m, 2))
    E = (ca[..., :, None, :] - cb[..., None, :, :]).reshape(lead + (n * m, 2))  # (..., N, 2)
    # candidate directions 1: minimum of each pair's sinusoid, u = -e/|e|
    en = np.hypot(E[..., 0], E[..., 1])
    safe = np.where(en > 0, en, 1.0)
    U1 = np.where((en > 0)[..., None], -E / safe[..., None], np.array([1.0, 0.0]))
    # candidate directions 2: ties of two discs of A (h_A(u)) and of B (h_B(-u): the negated ties)
    fill = U1[..., :1, :]
    U = np.concatenate([U1, _crossings(ca, ra, fill), -_crossings(cb, rb, -fill)], axis=-2)
    # envelope at each candidate: h_A(u) + h_B(-u)
    hA = np.max(np.einsum("...id,...cd->...ci", ca, U) + ra, axis=-1)
    hB = np.max(rb - np.einsum("...jd,...cd->...cj", cb, U), axis=-1)
    return -np.min(hA + hB, axis=-1)


def stadium_sd(a0, a1, ra, b0, b1, rb) -> np.ndarray:
    """Signed distance between stadiums ``[a0,a1] (+) disc(ra)`` and ``[b0,b1] (+) disc(rb)``,
    broadcast over leading axes: segment distance minus radii, exact when the segments do not cross
    (crossing ones: exact penetration depth through :func:`hull_sd`)."""
    a0, a1, b0, b1 = (np.asarray(x, dtype=float) for x in (a0, a1, b0, b1))
    lead = np.broadcast_shapes(a0.shape[:-1], a1.shape[:-1], b0.shape[:-1], b1.shape[:-1])
    A0, A1, B0, B1 = (np.broadcast_to(x, lead + (2,)) for x in (a0, a1, b0, b1))
    out = np.array(segment_segment_distance(A0, A1, B0, B1) - ra - rb, dtype=float)
    cross = np.broadcast_to(_segments_cross(A0, A1, B0, B1), lead)
    if np.any(cross):
        A = np.stack([A0[cross], A1[cross]], axis=-2)
        B = np.stack([B0[cross], B1[cross]], axis=-2)
        out[cross] = hull_sd(A, np.array([ra, ra]), B, np.array([rb, rb]))
    return out


def profile_sd(a: Shape, ca, b: Shape, cb) -> np.ndarray:
    """Signed distance between two profiles with (moved) centres ``ca (...,n,2)``, ``cb (...,m,2)``;
    dispatches to the fast exact kernel for the shapes at hand."""
    ca, cb = np.asarray(ca, dtype=float), np.asarray(cb, dtype=float)
    if a.n == 1 and b.n == 1:
        return disc_disc_sd(ca[..., 0, :], a.radii[0], cb[..., 0, :], b.radii[0])
    if a.is_stadium and b.is_stadium:
        a1 = ca[..., -1, :]
        b1 = cb[..., -1, :]
        if a.n == 1 and b.n == 2:
            return point_segment_distance(ca[..., 0, :], cb[..., 0, :], b1) - a.radii[0] - b.radii[0]
        if a.n == 2 and b.n == 1:
            return point_segment_distance(cb[..., 0, :], ca[..., 0, :], a1) - a.radii[0] - b.radii[0]
        return stadium_sd(ca[..., 0, :], a1, a.radii[0], cb[..., 0, :], b1, b.radii[0])
    return hull_sd(ca, a.radii, cb, b.radii)


def hole_fit(s: Shape, cs, hole_c, hole_r) -> np.ndarray:
    """``R - max_k(|c_k - c_h| + r_k)``: the gap of S inside hole (c_h, R), negative = into its wall."""
    cs = np.asarray(cs, dtype=float)
    hc = np.asarray(hole_c, dtype=float)
    d = np.hypot(*np.moveaxis(cs - hc[..., None, :], -1, 0)) + s.radii
    return hole_r - np.max(d, axis=-1)


def body_sd(a: Shape, ca, holes_a, b: Shape, cb, holes_b) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance between the materials ``profile - holes`` of two bodies.

    ``holes_*`` are sequences of ``(center (...,2), r)`` already moved like their profile.  Returns
    ``(value, in_hole)``: ``in_hole`` is True where the value is a hole fit (a pin in its bore)."""
    v = profile_sd(a, ca, b, cb)
    best = np.full(np.shape(v), -np.inf)
    for hc, hr in holes_b:
        best = np.maximum(best, hole_fit(a, ca, hc, hr))
    for hc, hr in holes_a:
        best = np.maximum(best, hole_fit(b, cb, hc, hr))
    use = (v < 0) & (best > v)
    return np.where(use, best, v), use


# ------------------------------------------------------------------------------------ 2.5D / 3D
def interval_sd(a0, a1, b0, b1) -> float:
    """Signed distance between z-intervals [a0,a1] and [b0,b1] (negative = overlap length)."""
    return max(b0 - a1, a0 - b1)


def combine_3d(sd_xy, sd_z) -> np.ndarray:
    """Signed distance between prisms ``A x I`` and ``B x J`` from the 2D and axial signed distances:
    ``hypot`` when both are apart, the positive one when only one is, else ``max`` (penetration)."""
    sd_xy = np.asarray(sd_xy, dtype=float)
    pos_xy, pos_z = sd_xy >= 0, sd_z >= 0
    return np.where(
        pos_xy & pos_z,
        np.hypot(np.maximum(sd_xy, 0), max(sd_z, 0.0)),
        np.where(pos_xy, sd_xy, np.where(pos_z, sd_z, np.maximum(sd_xy, sd_z))),
    )
