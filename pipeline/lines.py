"""Placing a line: the extremal signed distance from a placed joint to a rail placed by two points.

A prismatic joint's rail is the segment between its two axis points E0, E1 on the rail link; the
machine places each of them, and every joint J, anywhere in its tolerance region (the regions keep the
machine's axes). The signed distance of J to the line through the placed points,
``h = cross(E1' - E0', J' - E0') / |E1' - E0'|``, then ranges over [h_min, h_max]:
:func:`offset_range` computes both exactly for polygonal regions (boxes, polygons; connected, so a
line meets one exactly when it meets its convex hull).

Why the candidates below are complete: for a line of direction alpha, the largest h puts J' at its
support vertex in the normal direction n and the line as low as it can pass through both end
regions, c = max(lo0, lo1) (lo_k, hi_k: the region's projection on n). As a function of alpha this
is piecewise a single sinusoid, so its maximum lies (a) where the line passes through a vertex of
each end region (the ends of the feasible directions and the switch between lo0 and lo1),
(b) at a direction of a region's edge (where a support vertex changes), or (c) at the stationary
point of a piece, n parallel to J' - E_k' for vertices J', E_k': the line through E_k' perpendicular
to J' - E_k', value +-|J' - E_k'|, kept when it meets the other end region. Every candidate is an
achievable placement, so the largest (smallest) is the exact maximum (minimum).
"""
from __future__ import annotations

import numpy as np

__all__ = ["offset_range", "offset_witnesses", "direction_range", "polygon_vertices", "boundary_vertices",
           "offset_gradients"]


def polygon_vertices(R) -> np.ndarray:
    """The convex hull vertices (n, 2) of a box or polygon region (its placed points' hull)."""
    v = R.hull()
    if v is None:
        raise TypeError(f"{type(R).__name__}: the rail's offset is computed for polygonal regions only")
    return np.asarray(v, float)


def boundary_vertices(R) -> np.ndarray:
    """The boundary vertices (n, 2) of a box or polygon region, in order (a non-convex polygon's own)."""
    v = getattr(R, "vertices", None)
    return np.asarray(v if v is not None else polygon_vertices(R), float)


def _proj(n, V):
    """Range of n . v over vertices V (m, 2) for normals n (K, L, 2): (lo, hi) (K, L)."""
    p = np.einsum("klj,mj->klm", n, V)
    return p.min(-1), p.max(-1)


def _edges(V):
    if len(V) < 2:
        return np.zeros((0, 2))
    e = np.roll(V, -1, axis=0) - V
    e = e[np.hypot(e[:, 0], e[:, 1]) > 0]
    return e / np.hypot(e[:, 0], e[:, 1])[:, None]


def offset_range(J, E0, E1, VJ, V0, V1):
    """Exact (h_min, h_max) (K,) of the signed distance of J' to the line E0' E1' over the regions.

    ``J, E0, E1`` (K, 2): nominal points in the machine frame; ``VJ, V0, V1``: the hull vertices of
    their regions (relative to the nominal point, machine axes). The regions must be small next to
    |E1 - E0| (every placed line has a direction within 90 degrees of the nominal one)."""
    return _extremes(J, E0, E1, VJ, V0, V1)


def offset_witnesses(J, E0, E1, VJ, V0, V1, B0, B1):
    """Placements realising h_max and h_min: two (K, 3, 2) arrays of placed points (J', E0', E1'), each
    point in its region (``B0, B1``: the end regions' boundary vertices, for the point where a line
    crosses a region)."""
    return _extremes(J, E0, E1, VJ, V0, V1, (B0, B1))[2:]


def _on_line(E, B, n, c):
    """A point (K, L, 2) of the region E + B (boundary vertices B, in order) on the line n . x = c (the
    line must meet it: then an edge of the boundary crosses it)."""
    P = E[:, None, None, :] + B[None, None]                  # (K, 1, nb, 2)
    f = np.einsum("klj,kvj->klv", n, P[:, 0]) - c[..., None]  # (K, L, nb)
    g = np.roll(f, -1, axis=-1)
    cross = ((f <= 0) & (g >= 0)) | ((f >= 0) & (g <= 0))
    i = np.argmax(cross, axis=-1)
    fi = np.take_along_axis(f, i[..., None], -1)[..., 0]
    gi = np.take_along_axis(g, i[..., None], -1)[..., 0]
    den = fi - gi
    t = np.where(den != 0, fi / np.where(den != 0, den, 1.0), 0.0)
    a = P[:, 0][np.arange(len(E))[:, None], i]
    b = P[:, 0][np.arange(len(E))[:, None], (i + 1) % len(B)]
    return a + np.clip(t, 0.0, 1.0)[..., None] * (b - a)


def _extremes(J, E0, E1, VJ, V0, V1, bounds=None):
    """(h_min, h_max) and, with ``bounds`` (boundary vertices of the end regions), the placements."""
    J, E0, E1 = (np.asarray(x, float) for x in (J, E0, E1))
    wit = bounds is not None
    cands = []  # (values for the max, placements, values for the min, placements)
    K = J.shape[0]
    d0 = E1 - E0
    u0 = d0 / np.hypot(d0[:, 0], d0[:, 1])[:, None]
    # (a) lines through a vertex of each end region
    P0 = E0[:, :, None] + V0.T[None]                     # (K, 2, n0)
    P1 = E1[:, :, None] + V1.T[None]
    D = P1[:, :, None, :] - P0[:, :, :, None]            # (K, 2, n0, n1)
    D = D.reshape(K, 2, -1).transpose(0, 2, 1)           # (K, L, 2)
    n = np.stack([-D[..., 1], D[..., 0]], -1) / np.hypot(D[..., 0], D[..., 1])[..., None]
    base = np.repeat(P0.transpose(0, 2, 1), len(V1), axis=1)  # the line's point on E0' (K, L, 2)
    pj = np.einsum("klj,mj->klm", n, VJ)
    c = np.einsum("klj,klj->kl", n, J[:, None, :] - base)
    hmax = (c + pj.max(-1)).max(1)
    hmin = (c + pj.min(-1)).min(1)
    if wit:
        e1 = np.tile(P1.transpose(0, 2, 1), (1, len(V0), 1))
        for vals, k in ((c + pj.max(-1), pj.argmax(-1)), (c + pj.min(-1), pj.argmin(-1))):
            cands.append((vals, np.stack([J[:, None, :] + VJ[k], base, e1], 2)))
    # (b) directions of the regions' edges, oriented along the axis
    dirs = np.concatenate([_edges(VJ), _edges(V0), _edges(V1)])
    if len(dirs):
        dd = np.broadcast_to(dirs[None], (K,) + dirs.shape)
        sgn = np.sign(np.einsum("klj,kj->kl", dd, u0))
        dd = dd * np.where(sgn == 0, 1.0, sgn)[..., None]
        n = np.stack([-dd[..., 1], dd[..., 0]], -1)
        l0, h0 = _proj(n, V0)
        l1, h1 = _proj(n, V1)
        o0 = np.einsum("klj,kj->kl", n, E0)
        o1 = np.einsum("klj,kj->kl", n, E1)
        lo = np.maximum(o0 + l0, o1 + l1)
        hi = np.minimum(o0 + h0, o1 + h1)
        feas = (lo <= hi) & (sgn != 0)
        pj = np.einsum("klj,mj->klm", n, VJ)
        oj = np.einsum("klj,kj->kl", n, J)
        hmax = np.maximum(hmax, np.where(feas, oj + pj.max(-1) - lo, -np.inf).max(1))
        hmin = np.minimum(hmin, np.where(feas, oj + pj.min(-1) - hi, np.inf).min(1))
        if wit:
            for vals, k, cc in ((np.where(feas, oj + pj.max(-1) - lo, -np.inf), pj.argmax(-1), lo),
                                (np.where(feas, oj + pj.min(-1) - hi, np.inf), pj.argmin(-1), hi)):
                cands.append((vals, np.stack([J[:, None, :] + VJ[k], _on_line(E0, bounds[0], n, cc),
                                              _on_line(E1, bounds[1], n, cc)], 2)))
    # (c) the line through a vertex of one end region perpendicular to J' - E_k'
    for side, (Ek, Vk, Eo, Vo) in enumerate(((E0, V0, E1, V1), (E1, V1, E0, V0))):
        Pk = Ek[:, None, :] + Vk[None]                   # (K, nk, 2)
        PJ = J[:, None, :] + VJ[None]                    # (K, nJ, 2)
        r = (PJ[:, :, None, :] - Pk[:, None, :, :]).reshape(K, -1, 2)
        base = np.broadcast_to(Pk[:, None, :, :], (K, len(VJ), len(Vk), 2)).reshape(K, -1, 2)
        nr = np.hypot(r[..., 0], r[..., 1])
        good = nr > 0
        n = r / np.where(good, nr, 1.0)[..., None]
        dirn = np.stack([n[..., 1], -n[..., 0]], -1)     # n = perp(dir)
        flip = np.where(np.einsum("klj,kj->kl", dirn, u0) < 0, -1.0, 1.0)
        n = n * flip[..., None]
        h = nr * flip
        lo_o, hi_o = _proj(n, Vo)
        oo = np.einsum("klj,kj->kl", n, Eo)
        cc = np.einsum("klj,klj->kl", n, base)
        feas = good & (oo + lo_o <= cc) & (cc <= oo + hi_o)
        hmax = np.maximum(hmax, np.where(feas, h, -np.inf).max(1))
        hmin = np.minimum(hmin, np.where(feas, h, np.inf).min(1))
        if wit:
            other = _on_line(Eo, bounds[1 - side], n, cc)
            pjj = np.repeat(PJ, len(Vk), axis=1)
            pts = np.stack([pjj, base, other] if side == 0 else [pjj, other, base], 2)
            cands.append((np.where(feas, h, -np.inf), pts))
            cands.append((np.where(feas, h, np.inf), pts))
    if not wit:
        return hmin, hmax
    out = [hmin, hmax]
    for which in (0, 1):  # the max's placements, then the min's
        vals = np.concatenate([v for v, _ in cands[which::2]], 1)
        pts = np.concatenate([p for _, p in cands[which::2]], 1)
        k = np.argmax(vals, 1) if which == 0 else np.argmin(vals, 1)
        out.append(pts[np.arange(len(J)), k])
    return tuple(out)


def _h(P):
    """Signed distance of P[..., 0, :] to the line P[..., 1, :] -> P[..., 2, :]."""
    d = P[..., 2, :] - P[..., 1, :]
    r = P[..., 0, :] - P[..., 1, :]
    return (d[..., 0] * r[..., 1] - d[..., 1] * r[..., 0]) / np.hypot(d[..., 0], d[..., 1])


def offset_gradients(P):
    """h of placements P (..., 3, 2) (J', A', B') and its gradients (..., 3, 2) in each point:
    dh/dJ = n, dh/dB = (r_y, -r_x) / |d| - h d / |d|^2 (d = B - A, r = J - A), dh/dA = -(the others)."""
    d = P[..., 2, :] - P[..., 1, :]
    r = P[..., 0, :] - P[..., 1, :]
    L = np.hypot(d[..., 0], d[..., 1])
    h = (d[..., 0] * r[..., 1] - d[..., 1] * r[..., 0]) / L
    gJ = np.stack([-d[..., 1], d[..., 0]], -1) / L[..., None]
    gB = np.stack([r[..., 1], -r[..., 0]], -1) / L[..., None] - (h / L ** 2)[..., None] * d
    return h, np.stack([gJ, -(gJ + gB), gB], -2)


def direction_range(E0, E1, V0, V1):
    """Exact range (K,) x 2 of the placed line's direction minus the nominal one (radians): the angular
    extremes of (E1 - E0) + (R1 (+) -R0) lie at vertices of the Minkowski difference."""
    E0, E1 = np.asarray(E0, float), np.asarray(E1, float)
    d = E1 - E0
    a0 = np.arctan2(d[:, 1], d[:, 0])
    M = (V1[None, :, :] - V0[:, None, :]).reshape(-1, 2)
    w = d[:, None, :] + M[None]
    rel = np.arctan2(w[..., 1], w[..., 0]) - a0[:, None]
    rel = (rel + np.pi) % (2 * np.pi) - np.pi
    return rel.min(1), rel.max(1)
