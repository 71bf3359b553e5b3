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
* The scales' change, per joint k (T summed over pairs with their link weights):
  dS_{k,e} - grad s_e(P_k(c)).DP_k lies in [-Clo_{k,e}, Chi_{k,e}], so
  T dS >= T grad.DP - T+ Clo - T- Chi (T+, T- the positive and negative parts of T):
  linear field: exact, Clo = Chi = 0; radial: |w + D| - |w| >= n.D and <= n.D + |D|^2 / (2|w|), so
  |rate| Dmax^2 / (2|w|) on the rate's side only (Chi for a rate > 0: the scale is convex there; w =
  P_k(c) - centre, used where |w| > 2 Dmax; nearer the centre, the cone tip, a subgradient bound:
  :func:`cone`); grid (Clo = Chi = C): bilinear within the cell of the joint's centre position,
  exact up to e Dx Dy, C = |e| Dx Dy, plus, for a (clipped) box straddling cell lines, the largest
  difference of the neighbouring cells' bilinear polynomials from the centre cell's over the box
  (:func:`grid_linearization`); outside the grid's rectangle ("crude") grad = 0 and C = ds_{k,e}.
* The joint's displacement DP_k = P_k(q) - P_k(c) is linear in the placement: along a chain of pairs
  from a ground joint (root), P_k = o + R(psi) p_root + sum_e sigma_e L_e u(phi_e), so
  DP_k = do + dpsi perp(R p_root) + sum_e sigma_e L_e u'(phi_e,c) dphi_e + rho_k, with
  |rho_k| <= eps_k = |p_root| hpsi^2 / 2 + sum_e L_e dphi_e^2 / 2 (|u(a+t) - u(a) - t u'(a)| <= t^2/2),
  dphi_e the largest change of the pair's link angle over the box. The terms grad.rho_k add |grad| eps_k
  to both penalties.
So sum_p W_p (G - G(c)) >= [linear in do, dpsi and each link's dphi_l] - penalties, and the linear part
joins the mean-value bound's slopes: do by -|coef| h per axis, the link angles with the interval
Jacobian of the link angles (dphi_l = dpsi + dalpha_l(theta)). The offset's coefficient sum_k tau_k
vanishes at a placement optimum, so the bound is second order in x, y there.
Only feasible poses matter (every joint inside the bed less its margin), which is why the joints'
boxes clipped to that rectangle bound their positions.

Cost: the recomputed witnesses and the per-joint terms make this bound dearer than the Hausdorff one,
so :meth:`Problem.evaluate_boxes` computes it only for boxes where the cheaper bound is already nearly
tight (``problem.FIELD_TIGHT``) and keeps the larger of the two (both valid).
"""
from __future__ import annotations

import numpy as np

__all__ = ["chains", "scale_linearization", "cone", "one_sided", "grid_linearization"]

GRID_CELLS = 256
"""Grids of at most this many cells bound a joint box straddling cell lines cell by cell
(:func:`grid_linearization`); larger ones keep the crude penalty there (speed only)."""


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
    """Per joint and scale axis, the gradient G (n, J, E, 2) and the one-sided penalties Clo, Chi
    (n, J, E) of the scales' linearisation at the centre positions ``bed`` (n, J, 2) (module doc:
    s(P) - s(c) - G.DP lies in [-Clo, Chi]); E = 1 for isotropic fields (linear, radial), 2 for the
    grid. ``eps`` (n, J): the chains' remainders. Fourth: for a radial field, (mask of the joints near
    the centre, their offsets w from it), else None (see :func:`cone`)."""
    n, J = bed.shape[:2]
    kind = P.field.kind
    dlo = np.maximum(bed - clo, 0.0)
    dhi = np.maximum(chi - bed, 0.0)
    dax = np.maximum(dlo, dhi)  # largest |DP| per axis over the feasible poses (n, J, 2)
    dabs = np.hypot(dax[..., 0], dax[..., 1])
    ds = np.maximum(s_hi - s_c, s_c - s_lo)  # (n, J, 2)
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
        # k (|w + D| - |w| - n.D) lies between 0 and k |D|^2 / (2 |w|): on the rate's side only
        quad = abs(k) * dabs ** 2 / (2.0 * rs)
        Clo = np.where(lin, abs(k) * eps + (quad if k < 0 else 0.0), ds.max(-1))[..., None]
        Chi = np.where(lin, abs(k) * eps + (quad if k > 0 else 0.0), ds.max(-1))[..., None]
        return G, Clo, Chi, (~lin, w)
    if kind == "grid":
        G, C = grid_linearization(P.field, bed, np.minimum(clo, bed), np.maximum(chi, bed), dax)
        fin = np.isfinite(C)
        G = np.where(fin[..., None], G, 0.0)  # crude where no bound: no gradient, the whole change
        C = np.where(fin, C + np.hypot(G[..., 0], G[..., 1]) * eps[..., None], ds)
        return G, C, C, None
    raise ValueError(f"no scale linearisation for a {kind!r} field")


def grid_linearization(f, c, blo, bhi, dax):
    """Grid field: per point c (n, J, 2) and its box [blo, bhi] (holding c; ``dax`` (n, J, 2) the largest
    |P - c| per axis over it), the gradient G (n, J, 2 axes, 2) of the scales at c and C0 (n, J, 2) with
    |s_e(P) - s_e(c) - G_e.(P - c)| <= C0_e for every P of the box; C0 is inf where the box leaves the
    grid's rectangle (the clamped field is not bilinear there) or the grid has more than ``GRID_CELLS``
    cells.

    Proof. Let b_Q be the bilinear polynomial of cell Q (extended to the plane) and Q_c the cell of c,
    so s(c) = b_c(c) and, b_c being bilinear, b_c(P) = s(c) + G.(P - c) + e_c (Px - cx)(Py - cy) exactly
    with G = grad b_c(c) and e_c its cross coefficient. For P in a cell Q, s(P) = b_Q(P), so
    s(P) - s(c) - G.(P - c) = e_c (Px - cx)(Py - cy) + (b_Q - b_c)(P), at most |e_c| dax_x dax_y + the
    largest |b_Q - b_c| over the box's part in Q in absolute value. b_Q - b_c is bilinear, and a
    bilinear function's extremes over a rectangle lie at its corners: the corners of box and Q
    suffice. (Inside one cell this is the exact |e| Dx Dy term; across a cell line it grows with how
    far the box reaches past the line, where b_Q and b_c agree.)"""
    x, y, v = f.x, f.y, f._v
    nx, ny = len(x) - 1, len(y) - 1
    jx = np.clip(np.searchsorted(x, c[..., 0], side="right") - 1, 0, nx - 1)
    iy = np.clip(np.searchsorted(y, c[..., 1], side="right") - 1, 0, ny - 1)

    def bil(i, j, px, py):  # b of cell (i, j) at points (px, py): (..., 2 axes)
        dx, dy = x[j + 1] - x[j], y[i + 1] - y[i]
        u = ((px - x[j]) / dx)[..., None]
        w = ((py - y[i]) / dy)[..., None]
        return ((1 - w) * ((1 - u) * v[i, j] + u * v[i, j + 1]) + w * ((1 - u) * v[i + 1, j] + u * v[i + 1, j + 1]))

    dx = (x[jx + 1] - x[jx])[..., None]
    dy = (y[iy + 1] - y[iy])[..., None]
    v00, v01, v10, v11 = v[iy, jx], v[iy, jx + 1], v[iy + 1, jx], v[iy + 1, jx + 1]  # (n, J, 2 axes)
    wx = (c[..., 0:1] - x[jx][..., None]) / dx
    wy = (c[..., 1:2] - y[iy][..., None]) / dy
    gx = ((1 - wy) * (v01 - v00) + wy * (v11 - v10)) / dx
    gy = ((1 - wx) * (v10 - v00) + wx * (v11 - v01)) / dy
    e = (v11 - v10 - v01 + v00) / (dx * dy)
    G = np.stack([gx, gy], -1)
    C = np.abs(e) * (dax[..., 0] * dax[..., 1])[..., None]
    ingrid = (blo[..., 0] >= x[0]) & (bhi[..., 0] <= x[-1]) & (blo[..., 1] >= y[0]) & (bhi[..., 1] <= y[-1])
    one = ((blo[..., 0] >= x[jx]) & (bhi[..., 0] <= x[jx + 1]) & (blo[..., 1] >= y[iy]) & (bhi[..., 1] <= y[iy + 1]))
    strad = ingrid & ~one
    if strad.any():
        if nx * ny > GRID_CELLS:
            return G, np.where(one[..., None], C, np.inf)
        k = np.nonzero(strad)
        lo_, hi_, ic, jc = blo[k], bhi[k], iy[k], jx[k]
        extra = np.zeros((len(ic), 2))
        for i in range(ny):
            for j in range(nx):
                x0, x1 = np.maximum(lo_[:, 0], x[j]), np.minimum(hi_[:, 0], x[j + 1])
                y0, y1 = np.maximum(lo_[:, 1], y[i]), np.minimum(hi_[:, 1], y[i + 1])
                hit = (x0 <= x1) & (y0 <= y1) & ~((ic == i) & (jc == j))
                if not hit.any():
                    continue
                for px, py in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
                    dif = np.abs(bil(i, j, px, py) - bil(ic, jc, px, py))
                    extra = np.where(hit[:, None], np.maximum(extra, dif), extra)
        C[k] = C[k] + extra
    return G, np.where((one | strad)[..., None], C, np.inf)


def cone(P, T, tau, Clo, Chi, near, w, eps, other=None):
    """Radial field, joints near the centre (the cone tip of s = 1 + k |p - c|, where an optimum that
    puts the most sensitive joint at the centre sits): for T k >= 0 and any g with |g| <= 1,
    T k (|w + D| - |w|) >= T k (g.D - (|w| - g.w)) (|x| >= g.x), and g.rho_k >= -|g| eps_k. The
    subgradient g is chosen to cancel the offset coefficient of the other joints and of ``other`` (n, 2)
    (the bed margin's term, or None) (clipped to the unit disc), joint after joint; where T k < 0 the
    crude penalty stays. Returns tau (n, J, 2) and the penalty (n,) replacing those joints' crude terms."""
    Cj = one_sided(T, Clo, Chi)  # per joint and axis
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
        g = -other / np.where(u, tk[:, j], 1.0)[:, None]
        g = g / np.maximum(1.0, np.hypot(g[:, 0], g[:, 1]))[:, None]
        g = np.where(u[:, None], g, 0.0)
        alt = tk[:, j] * (r[:, j] - np.einsum("bx,bx->b", g, w[:, j]) + np.hypot(g[:, 0], g[:, 1]) * eps[:, j])
        pen = np.where(u, pen - Cj[:, j, 0] + alt, pen)
        tau[:, j] = np.where(u[:, None], tk[:, j, None] * g, tau[:, j])
        other = other + tau[:, j]
    return tau, pen
