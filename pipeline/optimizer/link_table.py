"""Per-link certified lower bounds of a link's variability over any interval of its direction angle
(uniform field): :class:`LinkTable`.

Under a uniform field the variability of a rigid link depends on one number only, its direction angle
phi in the machine frame (each pair's joint vector is ``L_p u(phi + offset_p)``): V_l(phi) is a function
on the circle. A table of certified lower bounds over N cells of the circle, with a range-minimum
structure, gives ``min over [a, b] of V_l`` (to the table's resolution) for any angle interval in O(1),
however wide the interval. The optimizer uses it for every box: the link-angle enclosure over the box
maps into an interval of phi, and

* ``max`` objective: max_l V_l(q) >= max_l LB_l(I_l(box)) (each V_l(q) >= LB_l since phi_l(q) lies in
  I_l for every q of the box): the maximum of the per-link bounds, exact to the table's resolution
  where one link dominates at its own minimum (a whole curve of optima, which pointwise bounds of the
  max can only cover box by box), and valid for boxes whose angle enclosures are wide (toggles);
* ``sum`` / ``weighted``: sum_l w_l V_l(q) >= sum_l w_l LB_l(I_l) (w_l >= 0), a first-order bound
  exact per link.
"""
from __future__ import annotations

import math

import numpy as np

from .bounds import TWO_PI, witness_terms

__all__ = ["LinkTable", "cell_bounds", "refined_bounds"]


def cell_bounds(pairs, x0, x1):
    """Certified lower bounds (N,) of V_l over the cells [x0[k], x1[k]] of the link angle.

    Proof. For a pair p and any fixed points m, m' of M_p = R_j (+) (-R_i), the witness function
    psi(phi) = |L u(phi + off) + m| - |L u(phi + off) + m'| satisfies psi <= V_p everywhere (D_max is
    the largest |d + m|, D_min the smallest; bounds.Witness) and |psi''| <= K_p (bounds._kf). Take the
    witnesses of each cell end x0 (at the left end) and x1 (at the right end); by Taylor,
    psi_0(phi) >= psi_0(x0) + psi_0'(x0)(phi - x0) - K_p w^2 / 2 and likewise psi_1 about x1, for every
    phi in the cell (w = x1 - x0). So V_p(phi) >= max(l0(phi), l1(phi)) - K_p w^2 / 2 with the two lines
    l0, l1, and V_l(phi) = sum_p V_p(phi) >= f(phi) - sum_p K_p w^2 / 2 with f = sum_p max(l0_p, l1_p),
    convex piecewise linear with a breakpoint per pair: its minimum over the cell is attained at a cell
    end or at a breakpoint inside it, so minimising f over those points is exact. A kink of V_p inside
    the cell (two witnesses change, the minimum of a polygonal region's variability usually sits on
    one) is caught by the two ends' witnesses, so the bound stays second order in w there too. Each
    pair's rounding budget is subtracted. Where a witness is degenerate (``ok`` False: |d + m'| <= L/2,
    regions comparable to the link) the pair contributes 0 <= V_p.

    Returns (bounds, upper) with upper = the cell ends' witness sum, min over the two ends (a value V_l
    reaches, to rounding: how loose the bound can be).
    """
    x0 = np.asarray(x0, float)
    x1 = np.asarray(x1, float)
    w = x1 - x0
    N = len(x0)
    pts = [x0, x1]
    lines = []
    loss = np.zeros(N)
    e0 = np.zeros(N)
    e1 = np.zeros(N)
    # neighbouring cells share an end: the witnesses once per distinct angle
    ends, inv = np.unique(np.concatenate([x0, x1]), return_inverse=True)
    for p in pairs:
        v, sl, ok = (a[inv] for a in witness_terms(p.wit, ends + p.offset))
        a0, a1, s0, s1 = v[:N], v[N:], sl[:N], sl[N:]
        good = ok[:N] & ok[N:] & np.isfinite(p.wit.K)
        e0 += a0
        e1 += a1
        # breakpoint of max(l0, l1): l0(t) = a0 + s0 (t - x0), l1(t) = a1 + s1 (t - x1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (a1 - a0 + s0 * x0 - s1 * x1) / (s0 - s1)
        t = np.where(np.isfinite(t), np.clip(t, x0, x1), x0)
        pts.append(t)
        lines.append((np.where(good, a0, 0.0), np.where(good, s0, 0.0), np.where(good, a1, 0.0),
                      np.where(good, s1, 0.0)))
        loss += np.where(good, 0.5 * p.wit.K * w * w, 0.0) + p.round
    best = np.full(N, np.inf)
    for t in pts:
        f = np.zeros(N)
        for a0, s0, a1, s1 in lines:
            f += np.maximum(a0 + s0 * (t - x0), a1 + s1 * (t - x1))
        best = np.minimum(best, f)
    return np.maximum(best - loss, 0.0), np.minimum(e0, e1)


def refined_bounds(pairs, x0, x1, rel: float = 1e-7, depth: int = 2, parts: int = 4, parent=None):
    """:func:`cell_bounds`, with every cell whose bound is looser than ``rel`` of its value split into
    ``parts`` sub-cells (recursively, ``depth`` times): a cell's bound is then the minimum of its
    sub-cells' bounds (each valid over its sub-cell, so their minimum over the cell). Where V_l curves
    strongly (a D_min whose nearest point slides along an edge curves like the link length) the end
    tangents of a cell lose more than K w^2 / 2; the split recovers it where needed only. A cell whose
    split did not halve its parent's looseness (``parent``) is not split further: its witnesses, not its
    width, limit it (speed only: every bound computed is valid)."""
    lb, up = cell_bounds(pairs, x0, x1)
    if depth <= 0:
        return lb
    gap = up - lb
    want = gap > rel * np.abs(up)
    if parent is not None:
        want &= gap < 0.5 * parent
    loose = np.flatnonzero(want)
    if len(loose):
        w = (x1[loose] - x0[loose]) / parts
        s0 = (x0[loose][:, None] + w[:, None] * np.arange(parts)).ravel()
        s1 = np.concatenate([s0.reshape(-1, parts)[:, 1:], x1[loose][:, None]], axis=1).ravel()
        sub = refined_bounds(pairs, s0, s1, rel, depth - 1, parts, np.repeat(gap[loose], parts)).reshape(-1, parts)
        lb[loose] = np.maximum(lb[loose], sub.min(axis=1))
    return lb


class LinkTable:
    """Range-minimum table of one link's certified cell bounds on the circle (see :func:`cell_bounds`).

    ``query(a, b)`` (arrays, a <= b, unwrapped radians) is a lower bound of V_l over [a, b]: the minimum
    of the bounds of every cell meeting [a, b] (one cell of margin each side against rounding in the
    cell index); an interval of a full turn or more gives the global minimum."""

    def __init__(self, pairs, n: int = 8192):
        self.n = int(n)
        self.w = TWO_PI / self.n
        edges = np.arange(self.n + 1) * self.w
        cells = refined_bounds(pairs, edges[:-1], edges[1:])
        self.min = float(np.min(cells))
        # three turns of cells (index k + n is cell k mod n) so a query never wraps
        base = np.concatenate([cells, cells, cells])
        self.levels = [base]
        step = 1
        while 2 * step <= len(base):
            prev = self.levels[-1]
            self.levels.append(np.minimum(prev[:-step], prev[step:]))
            step *= 2

    def query(self, a, b):
        a = np.asarray(a, float)
        b = np.asarray(b, float)
        full = ~(b - a < TWO_PI - 4 * self.w) | ~np.isfinite(a) | ~np.isfinite(b)
        a = np.where(full, 0.0, a)
        b = np.where(full, 0.0, b)
        turns = np.floor(a / TWO_PI)
        a0 = a - turns * TWO_PI
        b0 = b - turns * TWO_PI
        i = np.floor(a0 / self.w).astype(np.int64) - 1 + self.n
        j = np.floor(b0 / self.w).astype(np.int64) + 1 + self.n
        i = np.clip(i, 0, 3 * self.n - 1)
        j = np.clip(j, i, 3 * self.n - 1)
        span = j - i + 1
        lev = np.floor(np.log2(span)).astype(np.int64)
        # guard the float log2 near powers of two
        lev = np.where((1 << (lev + 1)) <= span, lev + 1, lev)
        lev = np.where((1 << lev) > span, lev - 1, lev)
        out = np.empty(a.shape)
        flat_i, flat_j, flat_l = i.ravel(), j.ravel(), lev.ravel()
        res = out.ravel()
        for L in np.unique(flat_l):
            k = flat_l == L
            tab = self.levels[int(L)]
            res[k] = np.minimum(tab[flat_i[k]], tab[flat_j[k] - (1 << int(L)) + 1])
        out = res.reshape(a.shape)
        return np.where(full, self.min, out)
