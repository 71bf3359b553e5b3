"""Second-order terms of the placement under a non-uniform field: the scales' change over a box enters
the mean-value bound as a linear term in the offset (x, y) and the link angles, not as a penalty.

Why: with the scales held at the centre pose and their change over the box paid as a Hausdorff
penalty (rho * ds per joint), the bound is first order in the box's x, y width whatever its other
widths: at a placement optimum (the objective's gradient in x, y vanishes) a box must be ~gap wide in
x and y to certify, and the search never splits x, y usefully (live boxes kept the initial quarter
bed in x, y while psi, theta went to 1/64).

The argument (one joint pair p = (i, j) of a link, weights W >= 0 over links; see
:func:`pipeline.optimizer.second_order.second_order`):

* Witnesses. At the centre pose c (scales S_c) fixed unscaled points r_i^a, r_i^b of R_i and r_j^a,
  r_j^b of R_j are chosen (:func:`.bounds.witness_points`). At any pose q with true scales S(q) > 0,
  P_j + S_j r_j^a and P_i + S_i r_i^a are points of the two placed regions, so with d = P_j - P_i,
  a(q) = d + S_j r_j^a - S_i r_i^a has |a| <= D_max(q) and b(q) (the b points) has |b| >= D_min(q):
  G(q) = |a(q)| - |b(q)| <= V_p(q).
* Split G(q) - G(c) = [G(phi, S_c) - G(phi_c, S_c)] + [G(phi, S) - G(phi, S_c)] (phi: the pair's
  direction). The first bracket is the uniform-field witness function with fixed points m = S_c r:
  >= psi' dphi - K dphi^2 / 2, K from |m| <= r_c = rho_i max S_c,i + rho_j max S_c,j (< L).
* Second bracket, exactly by convexity of the norm for a, and sqrt(A^2 + x) <= A + x / (2A) for b:
  |a(phi,S)| - |a(phi,S_c)| >= n_a(phi).Da and |b(phi,S)| - |b(phi,S_c)| <= n_b(phi).Db + |Db|^2 / (2 |b|)
  with Da = dS_j r_j^a - dS_i r_i^a (independent of phi), n = unit vectors. n(phi) turns by at most
  kappa |dphi| from n(c), kappa = L (L + r_c) / (L - r_c)^2 (and by at most 2): so
  bracket >= sum_{k in (i, j), axis e} T_{k,e} dS_{k,e} - min(2, kappa dphi)(|Da| + |Db|) - |Db|^2 / (2 (L - r_c)),
  T_{j,e} = n_a,e r^a_{j,e} - n_b,e r^b_{j,e}, T_{i,e} = -n_a,e r^a_{i,e} + n_b,e r^b_{i,e},
  |Da|, |Db| <= rho_i ds_i + rho_j ds_j (ds: the largest change of a scale over the box's feasible poses).
* The scales' change, per joint k (T summed over pairs with their link weights): with a gradient g,
  dS_{k,e} - g.DP_k = s_e(P_k(q)) - s_e(P_k(c)) - g.DP_k lies in [-Clo_{k,e}, Chi_{k,e}], so
  T dS >= T g.DP - T+ Clo - T- Chi (T+, T- the positive and negative parts; one-sided, because the
  scales curve one way):
  linear field: exact, Clo = Chi = 0; radial (g = grad s): |w + D| - |w| >= n.D and <= n.D + |D|^2 /
  (2|w|): the quadratic term on the rate's side only (w = P_k(c) - centre, used where |w| > 2 Dmax;
  nearer the centre, the cone tip, a subgradient bound: :func:`cone`); grid: any g, the penalties the
  exact extremes of the (piecewise bilinear) residual over the joint's box, from its values at the
  corners of the box's pieces between cell lines (:class:`GridTerms`), and g chosen per box to cancel
  the offset's coefficient within the cells' gradients (:func:`grid_gradients`: at a valley of the
  field, where an optimum puts its joints, the bound stays second order); for a big grid across cell
  lines ("crude") g = 0 and Clo, Chi the scale's fall and rise over the box.
* The joint's displacement DP_k = P_k(q) - P_k(c) is linear in the placement: along a chain of pairs
  from a ground joint (root), P_k = o + R(psi) p_root + sum_e sigma_e L_e u(phi_e), so
  DP_k = do + dpsi perp(R p_root) + sum_e sigma_e L_e u'(phi_e,c) dphi_e + rho_k, with
  |rho_k| <= eps_k = |p_root| hpsi^2 / 2 + sum_e L_e dphi_e^2 / 2 (|u(a+t) - u(a) - t u'(a)| <= t^2/2),
  dphi_e the largest change of the pair's link angle over the box. The terms g.rho_k add |g| eps_k to
  both penalties.
So sum_p W_p (G - G(c)) >= [linear in do, dpsi and each link's dphi_l] - penalties, and the linear part
joins the mean-value bound's slopes: do by -|coef| h per axis, the link angles with the interval
Jacobian of the link angles (dphi_l = dpsi + dalpha_l(theta)). The offset's coefficient sum_k tau_k
vanishes at a placement optimum, so the bound is second order in x, y there.
Only feasible poses matter (every joint inside the bed less its margin), which is why the joints'
boxes clipped to that rectangle bound their positions.

Cost: the recomputed witnesses and the per-joint terms make this bound dearer than the Hausdorff one;
:meth:`Problem.evaluate_boxes` computes both for every box (``problem.FIELD_LINEAR``) and keeps the
larger (both valid).
"""
from __future__ import annotations

import numpy as np

__all__ = ["chains", "scale_linearization", "cone", "one_sided", "GridTerms", "grid_terms", "grid_gradients"]

GRID_CELLS = 256
"""Grids of at most this many cells bound a joint box straddling cell lines piece by piece
(:func:`grid_terms`); larger ones keep the crude penalty there (speed only)."""


def chains(P):
    """Root joint index and, per joint, its chain of pairs from the root: [(pair index, sign), ...]
    (sign +1 when the chain goes from the pair's joint i to j). Cached on the problem."""
    got = getattr(P, "_chains", None)
    if got is not None:
        return got
    ground = P.lk.ground
    root = P.jindex[P.mech.links[ground].joints[0]]
    path = {root: []}
    frontier = [root]
    while frontier:
        nxt = []
        for a in frontier:
            for pi_, p in enumerate(P.pairs):
                for u, v, sg in ((p.ii, p.jj, 1.0), (p.jj, p.ii, -1.0)):
                    if u == a and v not in path:
                        path[v] = path[a] + [(pi_, sg)]
                        nxt.append(v)
        frontier = nxt
    out = (root, [path.get(k) for k in range(len(P.joints))])
    P._chains = out
    return out


def scale_linearization(P, bed, s_c, s_lo, s_hi, clo, chi, eps):
    """Per joint and scale axis, the gradient G (n, J, E, 2) of the scales' linearisation at the centre
    positions ``bed`` (n, J, 2) and its one-sided penalties Clo, Chi (n, J, E): s_e(P) - s_e(c) -
    G.(P - c) lies in [-Clo, Chi] for the joint's positions P (module doc), so T dS >= T G.DP - T+ Clo -
    T- Chi (T+ and T- the positive and negative parts). E = 1 for isotropic fields (linear, radial), 2 for
    the grid. ``eps`` (n, J): the chains' remainders. Fourth: for a radial field, (mask of the joints near
    the centre, their offsets w from it) (see :func:`cone`); for a grid, the :class:`GridTerms` with which
    the bound picks another gradient per joint (:func:`grid_gradients`); else None."""
    n, J = bed.shape[:2]
    kind = P.field.kind
    dlo = np.maximum(bed - clo, 0.0)
    dhi = np.maximum(chi - bed, 0.0)
    dax = np.maximum(dlo, dhi)  # largest |DP| per axis over the feasible poses (n, J, 2)
    dabs = np.hypot(dax[..., 0], dax[..., 1])
    if kind == "linear":
        g = np.asarray(P.field.gradient, float)
        G = np.broadcast_to(g, (n, J, 1, 2)).copy()
        C = (np.hypot(*g) * eps)[..., None]
        return G, C, C, None
    if kind == "radial":
        k = P.field.rate
        w = bed - np.asarray(P.field.center, float)
        r = np.hypot(w[..., 0], w[..., 1])
        lin = r > 2.0 * dabs
        rs = np.where(lin, r, 1.0)
        G = np.where(lin[..., None], k * w / rs[..., None], 0.0)[:, :, None, :]
        # k (|w + D| - |w| - n.D) lies between 0 and k |D|^2 / (2 |w|): one-sided by the rate's sign
        quad = abs(k) * dabs ** 2 / (2.0 * rs)
        lo_ = np.where(lin, abs(k) * eps + (quad if k < 0 else 0.0), (s_c - s_lo).max(-1))
        hi_ = np.where(lin, abs(k) * eps + (quad if k > 0 else 0.0), (s_hi - s_c).max(-1))
        return G, lo_[..., None], hi_[..., None], (~lin, w)
    if kind == "grid":
        terms = grid_terms(P.field, bed, np.minimum(clo, bed), np.maximum(chi, bed), eps, s_c - s_lo, s_hi - s_c)
        return (terms.G,) + terms.penalties(terms.G) + (terms,)
    raise ValueError(f"no scale linearisation for a {kind!r} field")


class GridTerms:
    """A grid field's scales over each joint's box, as the linearisation needs them (:func:`grid_terms`).

    Proof of the penalties. On every rectangle of the box between consecutive values of {box ends, grid
    lines inside} (per axis) the (clamped) field is one bilinear polynomial (one cell, or a strip or
    corner outside the grid where it is constant along an axis), so for any gradient g the residual
    r(P) = s(P) - s(c) - g.(P - c) is bilinear there, and its extremes lie at the rectangle's corners.
    Every such corner is a point of the product set ``pts``: max over the box of +-r is the max over
    these points, exact (not only an upper bound) for every g. The chain remainder rho_k (|rho_k| <=
    eps_k) adds |g| eps_k to both sides. So any g gives a valid linearisation, and the bound may choose
    it (:func:`grid_gradients`); at a joint on a valley of the field (a cell line where the scale's slope
    changes sign, where an optimum puts its joints) a gradient between the cells' cancels the offset's
    coefficient and leaves only a second-order penalty, where the centre cell's gradient left a first-order
    one (the scale rises on both sides)."""

    FIELDS = ("G", "A", "Dp", "gmin", "gmax", "eps", "fin", "fall", "rise")

    def __init__(self, *arrays):
        for k, a in zip(self.FIELDS, arrays):
            setattr(self, k, a)

    def arrays(self) -> tuple:
        """The per-box arrays (so that the bound's row slicing takes them with the rest)."""
        return tuple(getattr(self, k) for k in self.FIELDS)

    def penalties(self, g):
        """Clo, Chi (n, J, E) for gradients g (n, J, E, 2); a crude joint (``fin`` False, its gradient 0)
        keeps the scale's whole fall and rise over its box."""
        r = self.A - np.einsum("bjex,bjpx->bjep", g, self.Dp)  # the residual at the points (n, J, E, npts)
        pad = np.hypot(g[..., 0], g[..., 1]) * self.eps[..., None]
        fin = self.fin[..., None]
        return (np.where(fin, (-r).max(-1) + pad, self.fall), np.where(fin, r.max(-1) + pad, self.rise))


def grid_terms(f, c, blo, bhi, eps, fall, rise):
    """:class:`GridTerms` of a grid field for points c (n, J, 2) in boxes [blo, bhi] (holding c; ``fall``,
    ``rise`` (n, J, 2): the scales' largest fall and rise over them, the crude penalties): the centre
    cell's gradient G at c (n, J, 2 axes, 2; 0 for crude joints), the scales' change A = s(P) - s(c) (n, J, 2, npts)
    and the displacements Dp = P - c (n, J, npts, 2) at the product points P, and per axis the range
    [gmin, gmax] (n, J, 2, 2) of the gradients of the cells meeting the box over it (where
    :func:`grid_gradients` clips its choice). Grids of more than ``GRID_CELLS`` cells take the box
    corners only, so a box across their cell lines has no bound (``fin`` False: crude)."""
    x, y = f.x, f.y
    nx, ny = len(x) - 1, len(y) - 1
    jx = np.clip(np.searchsorted(x, c[..., 0], side="right") - 1, 0, nx - 1)
    iy = np.clip(np.searchsorted(y, c[..., 1], side="right") - 1, 0, ny - 1)
    G = _cell_gradients(f, c, c)
    small = nx * ny <= GRID_CELLS
    lx, ly = (x, y) if small else (x[:0], y[:0])
    xs = np.concatenate([blo[..., :1], bhi[..., :1], np.broadcast_to(lx, blo.shape[:-1] + (len(lx),))], -1)
    xs = np.where((xs >= blo[..., :1]) & (xs <= bhi[..., :1]), xs, blo[..., :1])
    ys = np.concatenate([blo[..., 1:], bhi[..., 1:], np.broadcast_to(ly, blo.shape[:-1] + (len(ly),))], -1)
    ys = np.where((ys >= blo[..., 1:]) & (ys <= bhi[..., 1:]), ys, blo[..., 1:])
    pts = np.stack(np.broadcast_arrays(xs[..., :, None], ys[..., None, :]), -1)  # (n, J, nxs, nys, 2)
    pts = pts.reshape(pts.shape[:2] + (-1, 2))
    A = np.moveaxis(f.scale(pts) - f.scale(c)[..., None, :], -1, -2)  # (n, J, 2 axes, npts)
    Dp = pts - c[..., None, :]
    # gradients over the box: of every cell a product point's sub-rectangle lies in (the cell of each
    # point nudged towards the box's middle), at the point: bilinear gradients are linear in the other
    # coordinate, so their range over a sub-rectangle is that of its corners
    mid = 0.5 * (blo + bhi)[..., None, :]
    q = pts + 1e-9 * np.sign(mid - pts) * (np.abs(pts) + 1.0)
    gq = _cell_gradients(f, q, pts)  # (n, J, npts, 2 axes, 2)
    gmin, gmax = gq.min(2), gq.max(2)
    one = ((blo[..., 0] >= x[jx]) & (bhi[..., 0] <= x[jx + 1]) & (blo[..., 1] >= y[iy]) & (bhi[..., 1] <= y[iy + 1]))
    fin = one | small
    G = np.where(fin[..., None, None], G, 0.0)
    return GridTerms(G, A, Dp, gmin, gmax, eps, fin, fall, rise)


def _cell_gradients(f, q, at):
    """Gradient (..., 2 axes, 2) at points ``at`` of the bilinear polynomial of the cell holding q (the
    clamped field's: 0 along an axis where q lies outside the grid)."""
    x, y, v = f.x, f.y, f._v
    nx, ny = len(x) - 1, len(y) - 1
    jx = np.clip(np.searchsorted(x, q[..., 0], side="right") - 1, 0, nx - 1)
    iy = np.clip(np.searchsorted(y, q[..., 1], side="right") - 1, 0, ny - 1)
    dx = (x[jx + 1] - x[jx])[..., None]
    dy = (y[iy + 1] - y[iy])[..., None]
    v00, v01, v10, v11 = v[iy, jx], v[iy, jx + 1], v[iy + 1, jx], v[iy + 1, jx + 1]
    wx = (np.clip(at[..., 0:1], x[0], x[-1]) - x[jx][..., None]) / dx
    wy = (np.clip(at[..., 1:2], y[0], y[-1]) - y[iy][..., None]) / dy
    inx = (q[..., 0:1] >= x[0]) & (q[..., 0:1] <= x[-1])
    iny = (q[..., 1:2] >= y[0]) & (q[..., 1:2] <= y[-1])
    gx = np.where(inx, ((1 - wy) * (v01 - v00) + wy * (v11 - v10)) / dx, 0.0)
    gy = np.where(iny, ((1 - wx) * (v10 - v00) + wx * (v11 - v01)) / dy, 0.0)
    return np.stack([gx, gy], -1)


def grid_gradients(terms, T, other):
    """The bound's choice of each joint's gradients under a grid field (any choice is valid:
    :class:`GridTerms`): joint after joint and axis after axis, the gradient that cancels the offset's
    coefficient of the rest (``other`` (n, 2): the other terms' coefficient, e.g. the bed margin's)
    clipped to the range of the cells' gradients over the joint's box; joints without a bound (crude)
    keep gradient 0. T (n, J, 2 axes): the scales' coefficients. Returns g (n, J, 2, 2)."""
    g = terms.G.copy()
    tot = np.einsum("bje,bjex->bx", T, g) + other
    J, E = T.shape[1:]
    for j in range(J):
        for e in range(E):
            t = T[:, j, e]
            use = terms.fin[:, j] & (t != 0.0)
            rest = tot - t[:, None] * g[:, j, e]
            want = -rest / np.where(use, t, 1.0)[:, None]
            ge = np.clip(want, terms.gmin[:, j, e], terms.gmax[:, j, e])
            ge = np.where(use[:, None], ge, g[:, j, e])
            g[:, j, e] = ge
            tot = rest + t[:, None] * ge
    return g


def cone(P, T, tau, Clo, Chi, near, w, eps, other=None):
    """Radial field, joints near the centre (the cone tip of s = 1 + k |p - c|, where an optimum that
    puts the most sensitive joint at the centre sits): for T k >= 0 and any g with |g| <= 1,
    T k (|w + D| - |w|) >= T k (g.D - (|w| - g.w)) (|x| >= g.x), and g.rho_k >= -|g| eps_k. The
    subgradient g is chosen to cancel the offset coefficient of the other joints and of ``other`` (n, 2)
    (the bed margin's term, or None) (clipped to the unit disc), joint after joint; where T k < 0 the
    crude penalty stays. Returns tau (n, J, 2) and the penalty (n,) replacing those joints' crude terms."""
    Cj = one_sided(T, Clo, Chi)
    pen = Cj.sum((1, 2))
    rows = np.flatnonzero(near.any(1))
    if not len(rows):
        return tau, pen
    tau = tau.copy()
    tau_r, pen_r = _cone_rows(P, T[rows], tau[rows], Cj[rows], near[rows], w[rows], eps[rows], pen[rows],
                              None if other is None else other[rows])
    tau[rows] = tau_r
    pen[rows] = pen_r
    return tau, pen


def one_sided(T, Clo, Chi):
    """The scales' penalties per joint and axis (n, J, E): T dS >= T G.DP - T+ Clo - T- Chi."""
    return np.maximum(T, 0.0) * Clo + np.maximum(-T, 0.0) * Chi


def _cone_rows(P, T, tau, Cj, near, w, eps, pen, extra):
    k = P.field.rate
    tk = T[..., 0] * k
    other = tau.sum(1) if extra is None else tau.sum(1) + extra
    r = np.hypot(w[..., 0], w[..., 1])
    for j in range(T.shape[1]):
        u = near[:, j] & (tk[:, j] > 0)
        if not u.any():
            continue
        rest = other - tau[:, j]  # the coefficient of every term but this joint's
        g = -rest / np.where(u, tk[:, j], 1.0)[:, None]
        g = g / np.maximum(1.0, np.hypot(g[:, 0], g[:, 1]))[:, None]
        g = np.where(u[:, None], g, 0.0)
        alt = tk[:, j] * (r[:, j] - np.einsum("bx,bx->b", g, w[:, j]) + np.hypot(g[:, 0], g[:, 1]) * eps[:, j])
        pen = np.where(u, pen - Cj[:, j, 0] + alt, pen)
        tau[:, j] = np.where(u[:, None], tk[:, j, None] * g, tau[:, j])
        other = rest + tau[:, j]
    return tau, pen
