"""The placement on the bed under a non-uniform field: which offset variables the search keeps, and the
joints' scales over boxes of pose variables.

A pose puts the linkage's ground-frame positions p_k turned by psi and translated by the offset t:
P_k = R(psi) p_k + t. Under a field the scale of joint k is s(P_k), so the offset matters; it is
feasible when every joint lies in the bed less its margin, per axis t_e in
[m - min_k (R p_k)_e, X_e - m - max_k (R p_k)_e] (the *offset box*, empty when the mechanism does not fit).

**Linear field** s(p) = 1 + g.(p - o): every joint's scale is s_k = 1 + g.(R p_k - o) + tau with the
one scalar tau = g.t, and nothing else in the objective or the constraints depends on t (the link
variabilities depend on the relative positions and the scales; angles, spacing and layers are
invariant under translation; the bed only asks that t lie in the offset box). So the objective is a
function of (psi, theta, tau) and the exact search space has one placement variable, not two:

* ``tau`` (:func:`tau_mode`): any regions. tau ranges over the offset box's projection
  [g.a, g.b], a and b its corners that minimise and maximise g.t (:func:`corner`); a pose
  (psi, theta, tau) is placed at t = a + lambda (b - a), g.t = tau (:func:`tau_offset`, feasible iff
  0 <= lambda <= 1). Over a box, the scales are exact intervals in tau and the turned positions
  (:func:`tau_scales`), and the box is surely infeasible when its tau interval misses every pose's
  projection, surely feasible (for the bed) when it lies inside all of them (:func:`tau_classify`).
* ``corner`` (star-shaped regions): tau at its smallest, t = a, eliminates even that variable; see
  :class:`.problem.Problem`.

Other fields (radial, grid) keep the offset (x, y) as two search variables.
"""
from __future__ import annotations

import numpy as np

from .bounds import EPS

__all__ = ["corner", "corner_offset", "tau_mode", "tau_domain", "tau_corners", "tau_offset", "tau_classify", "tau_scales",
           "clipped_scales", "into_offset_box"]


def corner(P, lo_min, lo_max, hi_min, hi_max, g=None):
    """Offset interval (t_lo, t_hi (K, 2)) of the offset box's corner that minimises g.t (default g: the
    field's gradient; pass -g for the maximising corner), for joint extents whose lowest coordinate lies
    in [lo_min, lo_max] and highest in [hi_min, hi_max] (per axis, (K, 2)): per axis the lowest
    coordinate on the margin where g is positive, the highest where it is negative, the extent centred
    where it is zero. The corner is non-increasing in both extents."""
    g = P.field.gradient if g is None else g
    m = P.margin
    X = np.array(P.bed)
    t_lo = np.where(g > 0, m - lo_max, np.where(g < 0, X - m - hi_max, 0.5 * X - 0.5 * (lo_max + hi_max)))
    t_hi = np.where(g > 0, m - lo_min, np.where(g < 0, X - m - hi_min, 0.5 * X - 0.5 * (lo_min + hi_min)))
    return t_lo, t_hi


def corner_offset(P, pos):
    """The corner offset (K, 2) (:func:`corner`) of turned ground-frame positions (K, J, 2)."""
    lo, hi = pos.min(axis=1), pos.max(axis=1)
    return corner(P, lo, lo, hi, hi)[0]


def tau_mode(P, eliminate_offset: bool) -> bool:
    """Whether the search's placement variable is tau (module doc): a linear field whose offset is not
    eliminated by the corner rule (some region not star-shaped)."""
    return (eliminate_offset and not P.uniform and getattr(P.field, "kind", "") == "linear" and not P.corner)


def tau_domain(P) -> tuple[float, float]:
    """An interval holding g.t for every feasible pose: t = P_r - R p_r for a ground joint r (fixed in the
    ground frame, P_r in the bed less its margin), so g.t lies in g.(bed less margin) widened by
    |g| |p_r| (the ground joint nearest the frame's origin)."""
    g = np.asarray(P.field.gradient, float)
    m = P.margin
    X = np.array(P.bed)
    ends = np.stack([g * m, g * (X - m)])
    r0 = min(float(np.hypot(*xy)) for xy in P.lk.shape[P.lk.ground].values())
    w = float(np.hypot(*g)) * r0
    return float(ends.min(0).sum()) - w, float(ends.max(0).sum()) + w


def tau_corners(P, lo, hi):
    """The offset box's g-minimising and g-maximising corners a, b (K, 2) of turned joint extents [lo, hi]
    (K, 2): tau = g.t is feasible (every joint in the bed less its margin) iff it lies in [g.a, g.b]."""
    return corner(P, lo, lo, hi, hi)[0], corner(P, lo, lo, hi, hi, -np.asarray(P.field.gradient, float))[0]


def tau_offset(P, pos, tau):
    """The offset t (K, 2) with g.t = tau (K,) for turned positions (K, J, 2): on the offset box's diagonal
    from its g-minimising corner a to its g-maximising corner b, t = a + lambda (b - a); inside the box
    (every joint in the bed less its margin) iff tau lies in [g.a, g.b]. Where the box has no extent
    along g (g.a = g.b), t = a + (tau - g.a) g / |g|^2 (outside the box unless tau = g.a)."""
    g = np.asarray(P.field.gradient, float)
    a, b = tau_corners(P, pos.min(axis=1), pos.max(axis=1))
    ta, tb = a @ g, b @ g
    span = tb - ta
    wide = span > 0.0
    lam = np.where(wide, (tau - ta) / np.where(wide, span, 1.0), 0.0)
    along = ((tau - ta) / float(g @ g))[:, None] * g
    return np.where(wide[:, None], a + lam[:, None] * (b - a), a + along)


def tau_classify(P, blo, bhi, tau_lo, tau_hi):
    """For boxes with turned joint boxes [blo, bhi] (B, J, 2, before the offset) and tau in
    [tau_lo, tau_hi] (B,): (surely infeasible (B,), tau feasible for every pose (B,), the offsets'
    enclosure t_lo, t_hi (B, 2), and the feasible part of the tau interval f_lo, f_hi (B,)). Per pose,
    tau must lie in [g.a, g.b] (:func:`tau_offset`); over the box a and b range over the intervals of
    :func:`corner`, so g.a and g.b over their g-projections. Infeasible: tau_lo above the largest g.b,
    or tau_hi below the smallest g.a, by more than the bed test's tolerance (1e-9 mm per axis: |g|_1
    1e-9 in tau); every feasible pose of the box has tau in [smallest g.a, largest g.b] widened by that
    tolerance (f_lo, f_hi, clipped to the box's interval). The offsets lie in the union of the offset
    boxes: per axis [m - max of the lowest coordinate, X - m - min of the highest]."""
    g = np.asarray(P.field.gradient, float)
    lmin, lmax = blo.min(axis=1), bhi.min(axis=1)
    hmin, hmax = blo.max(axis=1), bhi.max(axis=1)

    def proj(t_lo, t_hi):
        return np.minimum(t_lo * g, t_hi * g).sum(1), np.maximum(t_lo * g, t_hi * g).sum(1)
    a_lo, a_hi = proj(*corner(P, lmin, lmax, hmin, hmax))
    b_lo, b_hi = proj(*corner(P, lmin, lmax, hmin, hmax, -g))
    tol = 1e-9 * float(np.abs(g).sum()) * (1.0 + 1e-6)
    bad = (tau_lo > b_hi + tol) | (tau_hi < a_lo - tol)
    good = (tau_lo >= a_hi) & (tau_hi <= b_lo)
    m = P.margin
    X = np.array(P.bed)
    f_lo = np.minimum(np.maximum(tau_lo, a_lo - tol), tau_hi)
    f_hi = np.maximum(np.minimum(tau_hi, b_hi + tol), f_lo)
    return bad, good, m - lmax, X - m - hmin, f_lo, f_hi


def tau_scales(P, blo, bhi, tau_lo, tau_hi):
    """The scales' exact ranges (s_lo, s_hi (B, J, 2)) over boxes with turned joint boxes [blo, bhi]
    (B, J, 2, before the offset) and tau in [tau_lo, tau_hi]: s_k = s(R p_k) + tau, the field's own range
    over the turned boxes plus tau's, widened by a few units of rounding of the magnitudes involved."""
    B = blo.shape[0]
    s_lo, s_hi = P.field.scale_range(blo.reshape(-1, 2), bhi.reshape(-1, 2))
    s_lo, s_hi = s_lo.reshape(B, -1, 2), s_hi.reshape(B, -1, 2)
    t_lo, t_hi = tau_lo[:, None, None], tau_hi[:, None, None]
    pad = 8.0 * EPS * (1.0 + np.abs(s_lo) + np.abs(s_hi) + np.maximum(np.abs(t_lo), np.abs(t_hi)))
    return s_lo + t_lo - pad, s_hi + t_hi + pad


def clipped_scales(P, blo, bhi):
    """The field's scale ranges (s_lo, s_hi (B, J, 2)) over joint boxes (B, J, 2) on the bed clipped to the
    bed less its margin (a feasible pose has every joint there; an empty clip is already infeasible), and
    the clipped boxes."""
    B = blo.shape[0]
    X, Y = P.bed
    inner_lo = np.array([P.margin, P.margin])
    inner_hi = np.array([X - P.margin, Y - P.margin])
    clo = np.clip(blo, inner_lo, inner_hi)
    chi = np.clip(bhi, inner_lo, inner_hi)
    s_lo, s_hi = P.field.scale_range(clo.reshape(-1, 2), chi.reshape(-1, 2))
    return s_lo.reshape(B, -1, 2), s_hi.reshape(B, -1, 2), clo, chi


def into_offset_box(P, q, br):
    """Poses q (K, D) with the offset (x, y) moved to the nearest point of its offset box (module doc),
    where the offset is a search variable (radial and grid fields), or tau to the nearest point of its
    feasible interval [g.a, g.b] (:func:`tau_offset`; q unchanged otherwise, and where the box is empty or
    the pose does not close). The local solves' candidates (:func:`.search._polish`):
    at an optimum with joints on the bed margin along both axes (two edges active) a pattern search in
    (psi, theta, x, y) stalls, every step along an axis leaving the bed; with the offset kept in its box
    a change of shape or turn is tried with the offset that follows the edges. Feasibility is still
    decided by :meth:`.problem.Problem.evaluate_points`."""
    q = np.array(q, float)
    if P.uniform or P.corner:
        return q
    sol = P.lk.solve(q[:, 1:1 + P.m], np.asarray(br, int))
    ok = np.asarray(sol.ok, bool)
    if not ok.any():
        return q
    turned = P.lk.place(sol.pos[ok], q[ok, 0], np.zeros((int(ok.sum()), 2)))
    e_lo, e_hi = turned.min(axis=1), turned.max(axis=1)
    if P.tau:  # an optimum under a linear field sits at tau = g.a: a step of shape or turn follows it
        g = np.asarray(P.field.gradient, float)
        ta, tb = (c @ g for c in tau_corners(P, e_lo, e_hi))
        fits = ta <= tb
        rows = np.flatnonzero(ok)[fits]
        q[rows, -1] = np.clip(q[rows, -1], ta[fits], tb[fits])
        return q
    one = np.ones(2)  # the offset box's lowest and highest corners (corner's rule, per axis)
    lo = np.maximum(corner(P, e_lo, e_lo, e_hi, e_hi, one)[0], P.dlo[-2:])
    hi = np.minimum(corner(P, e_lo, e_lo, e_hi, e_hi, -one)[0], P.dhi[-2:])
    fits = np.all(lo <= hi, axis=1)
    t = q[ok, -2:]
    q[np.flatnonzero(ok)[fits], -2:] = np.clip(t[fits], lo[fits], hi[fits])
    return q
