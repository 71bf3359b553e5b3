"""The mean-value (second-order) lower bound of the objective over boxes of pose variables."""
from __future__ import annotations

import math

import numpy as np

from .bounds import TWO_PI, witness_terms

__all__ = ["second_order"]

def second_order(P, lo, hi, br, ang_lo, ang_hi, status, scales=None, centres=None, slides=None):
    """Mean-value (second-order) lower bound of the objective over boxes.

    Per link l, V_l(q) >= sum_{p in l} [psi_p(phi_c) + psi_p'(phi_c) dphi_l - K_p dphi_l^2 / 2] with the
    witness functions psi_p <= V_p (fixed points of M, smooth, |psi''| <= K_p). For any weights W_l >= 0,
    sum_l W_l V_l(q) >= sum_l W_l F_l + lin(W) - sum_l W_l Q_l, where the linear term
    sum_l W_l A_l (dpsi + dalpha_l(theta)) is bounded with the interval enclosure of the link angles'
    Jacobian (mean value theorem) and dphi^2 with the angle intervals.

    * sum / weighted: W = the weights (the objective itself).
    * max: max_l V_l >= sum_l W_l V_l for every W in the simplex; the bound is the best of the single
      links (W = e_l) and of the mixture of the two links largest at the centre, whose weight is
      chosen by golden-section search (the bound is concave in W, and every W gives a valid bound).
      At a tie, where the optimum of a minimax sits, the mixture cancels the two links' slopes, so
      the bound stays second order there.

    Under a field the scales are held at the centre pose and the Hausdorff penalty of their change
    over the box (rho * ds per joint) is subtracted. Only for boxes where every configuration closes
    (status 1); -inf elsewhere. Every lower bound subtracts the pairs' rounding budget. Prismatic joints'
    rail offsets enter their rail link like pairs, with their own witnesses
    (:func:`.rails.line_witness_terms`; ``slides``: the slide dyads' station intervals (B, n_dyads) x 2).
    """
    from ..kinematics import angle_jacobian_intervals

    B = lo.shape[0]
    out = np.full(B, -np.inf)
    idx = np.flatnonzero(status == 1)
    if not len(idx):
        return out
    lo, hi = lo[idx], hi[idx]
    ang_lo, ang_hi = ang_lo[idx], ang_hi[idx]
    if centres is not None:
        c, ok, pos, a_c = (x[idx] for x in centres)
        ok = ok.copy()
    else:
        c = 0.5 * (lo + hi)
        sol = P.lk.solve(c[:, 1:1 + P.m], np.asarray(br, int))
        ok = np.asarray(sol.ok, bool).copy()
        pos = np.where(ok[:, None, None], sol.pos, 0.0)
        a_c = P.lk.link_angles(pos)  # local frame angles at the centres
    n = len(idx)
    nl = len(P.links)
    Fl = np.zeros((n, nl))
    Sl = np.zeros((n, nl))
    Ql = np.zeros((n, nl))
    Pl = np.zeros((n, nl))
    Rl = np.zeros(nl)
    if scales is not None:
        # scales at the centre pose, and how far they can move over the box (Hausdorff penalty)
        s_lo, s_hi = scales[0][idx], scales[1][idx]
        if P.corner:
            bed = P.lk.place(pos, c[:, 0], np.zeros((len(c), 2)))
            bed = bed + P.corner_offset(bed)[:, None, :]
        else:
            bed = P.lk.place(pos, c[:, 0], c[:, -2:])
        s_c = P.field.scale(bed.reshape(-1, 2)).reshape(bed.shape)
        ds = np.maximum(s_hi - s_c, s_c - s_lo).max(axis=2)  # (B, J)
        for p in P.pairs:
            Pl[:, p.link_index] += 2.0 * (P.rho[p.i] * ds[:, p.ii] + P.rho[p.j] * ds[:, p.jj])
    rates = None
    if P.line_terms and slides is None:  # the stations' intervals (evaluate_boxes passes its own)
        iv = P.lk.intervals(lo[:, 1:1 + P.m], hi[:, 1:1 + P.m], np.asarray(br, int))
        slides = (np.full((B, P.lk.n_dyads), np.nan), np.full((B, P.lk.n_dyads), np.nan))
        slides[0][idx], slides[1][idx] = iv.slide_lo, iv.slide_hi
    if P.m:
        if P.line_terms:
            wlo, whi, valid, rates = angle_jacobian_intervals(P.lk, ang_lo, ang_hi, slide_rates=True,
                                                              slides=(slides[0][idx], slides[1][idx]),
                                                              branches=np.asarray(br, int))
        else:
            wlo, whi, valid = angle_jacobian_intervals(P.lk, ang_lo, ang_hi)
        ok &= valid
    for p in P.pairs:
        li = p.link_index
        phi = a_c[:, li] + c[:, 0] + p.offset
        if scales is None:
            val, slope, good = witness_terms(p.wit, phi)
        else:
            val, slope, good = witness_terms(p.wit, phi, s_c[:, p.ii], s_c[:, p.jj])
        ok &= good
        Fl[:, li] += val
        Sl[:, li] += slope
        # largest |dphi| over the box: angle interval vs the centre's angle (same 2 pi branch)
        mid = 0.5 * (ang_lo[:, li] + ang_hi[:, li])
        ac = a_c[:, li] + TWO_PI * np.round((mid - a_c[:, li]) / TWO_PI)
        dmax = np.maximum(ang_hi[:, li] - ac, ac - ang_lo[:, li]) + 0.5 * (hi[:, 0] - lo[:, 0])
        Ql[:, li] += 0.5 * p.wit.K * dmax ** 2
        Rl[li] += p.round
    Xl = None  # per link and input: extra slope intervals (the sliders' stations, not a link angle)
    if P.line_terms:
        from .rails import line_witness_terms

        Xl = (np.zeros((n, nl, P.m)), np.zeros((n, nl, P.m)))
        line_witness_terms(P, c, pos, a_c, ang_lo, ang_hi, lo, hi, (slides[0][idx], slides[1][idx]),
                           rates, Fl, Sl, Ql, Rl, Xl)
    hpsi = 0.5 * (hi[:, 0] - lo[:, 0])
    t = 0.5 * (hi[:, 1:1 + P.m] - lo[:, 1:1 + P.m])

    def bound(W, Fl=Fl, Sl=Sl, lam=None):
        """The bound for link weights W (n, nl) >= 0 (Fl, Sl: the links' witness values and slopes);
        ``lam`` (n,): multiplier of the most active link-angle constraint (see below)."""
        A = W * Sl
        if lam is not None:
            A = A + lam[:, None] * Cg
        lin = -np.abs(A.sum(1)) * hpsi
        if P.m:
            glo = np.einsum("bl,blk->bk", A, np.where(A[..., None] >= 0, wlo, whi))
            ghi = np.einsum("bl,blk->bk", A, np.where(A[..., None] >= 0, whi, wlo))
            if Xl is not None:  # W >= 0
                glo = glo + np.einsum("bl,blk->bk", W, Xl[0])
                ghi = ghi + np.einsum("bl,blk->bk", W, Xl[1])
            lin += np.sum(np.minimum.reduce([glo * -t, glo * t, ghi * -t, ghi * t]), axis=1)
        val = ((W * (Fl - Ql - Pl)).sum(1) + lin) - W @ Rl
        return val if lam is None else val - lam * g_c

    if P.kind != "max":
        lb = bound(np.broadcast_to(P.weights, (n, nl)))
    else:
        eye = np.eye(nl)
        lb = np.max(np.stack([bound(np.broadcast_to(eye[l], (n, nl))) for l in range(nl)]), axis=0)
        if nl > 1:
            order = np.argsort(-Fl, axis=1)
            e1, e2 = eye[order[:, 0]], eye[order[:, 1]]
            g = 0.5 * (math.sqrt(5.0) - 1.0)

            def mix(x):
                return bound(x[:, None] * e1 + (1.0 - x[:, None]) * e2)

            a_, b_ = np.zeros(n), np.ones(n)
            x1, x2 = b_ - g, a_ + g
            f1, f2 = mix(x1), mix(x2)
            best = np.maximum(f1, f2)
            for _ in range(24):
                up = f1 < f2  # the maximum lies in [x1, b]
                a_ = np.where(up, x1, a_)
                b_ = np.where(up, b_, x2)
                xn = np.where(up, a_ + g * (b_ - a_), b_ - g * (b_ - a_))
                fn = mix(xn)
                x1, f1, x2, f2 = (np.where(up, x2, xn), np.where(up, f2, fn),
                                  np.where(up, xn, x1), np.where(up, fn, f1))
                best = np.maximum(best, fn)
            lb = np.maximum(lb, best)
    # Lagrangian term for the link-angle limits. Where the optimum lies on a limit the objective's slope
    # does not vanish there and a plain bound stays first order. For a feasible pose g(q) >= 0, so
    # F(q) >= F(q) - lam g(q) for every lam >= 0. Over a box whose angle difference x = phi_a + off_a -
    # phi_b - off_b stays inside one half turn (2 pi k, 2 pi k + pi) or (2 pi k - pi, 2 pi k), the
    # unsigned angle is sigma (x - 2 pi k), linear in the two links' angles (psi cancels), so
    # g(q) = g(c) + s (dphi_a - dphi_b) exactly (s = sigma for a minimum, -sigma for a maximum): the
    # term enters the same mean-value bound as extra slopes -lam s, +lam s and a constant -lam g(c).
    # One term per box (the most nearly active), lam by golden-section search on [0, 2 sum |slopes|]
    # (the bound is concave in lam; every lam >= 0 gives a valid bound for the feasible poses, and
    # infeasible poses do not count).
    if P.cons.active_angles and ok.any():
        C = P.cons
        xc = a_c[:, C._ta] + C._oa - a_c[:, C._tb] - C._ob
        xlo = ang_lo[:, C._ta] + C._oa - ang_hi[:, C._tb] - C._ob
        xhi = ang_hi[:, C._ta] + C._oa - ang_lo[:, C._tb] - C._ob
        k0 = np.floor(xlo / math.pi)
        one = (xhi < (k0 + 1) * math.pi) & (xlo > k0 * math.pi)  # strictly inside one half turn
        sigma = np.where(k0 % 2 == 0, 1.0, -1.0)  # even half turn: |wrap x| grows with x
        u_c = np.abs((xc + math.pi) % TWO_PI - math.pi)
        cand = []
        if C.min_angle > 0.0:
            cand.append((u_c - C.min_angle, sigma))
        if C.max_angle < math.pi:
            cand.append((C.max_angle - u_c, -sigma))
        gs = np.concatenate([g_ for g_, _ in cand], axis=1)
        ss = np.concatenate([s_ for _, s_ in cand], axis=1)
        valid = np.concatenate([one] * len(cand), axis=1)
        gs_m = np.where(valid, np.abs(gs), np.inf)
        kk = np.argmin(gs_m, axis=1)
        use = ok & np.isfinite(gs_m[np.arange(n), kk])
        if use.any():
            nt = len(C._ta)
            term = kk % nt
            sg = ss[np.arange(n), kk]
            Cg = np.zeros((n, nl))
            np.add.at(Cg, (np.arange(n), C._ta[term]), -sg)
            np.add.at(Cg, (np.arange(n), C._tb[term]), sg)
            g_c = np.where(use, gs[np.arange(n), kk], 0.0)
            Wl = (np.broadcast_to(P.weights, (n, nl)) if P.kind != "max"
                  else np.eye(nl)[np.argmax(Fl, axis=1)])
            top = 2.0 * np.sum(np.abs(Wl * Sl), axis=1) + 1e-300
            g = 0.5 * (math.sqrt(5.0) - 1.0)
            a_, b_ = np.zeros(n), top
            x1, x2 = b_ - g * (b_ - a_), a_ + g * (b_ - a_)
            f1, f2 = bound(Wl, lam=x1), bound(Wl, lam=x2)
            best = np.maximum(f1, f2)
            for _ in range(30):
                up = f1 < f2
                a_ = np.where(up, x1, a_)
                b_ = np.where(up, b_, x2)
                xn = np.where(up, a_ + g * (b_ - a_), b_ - g * (b_ - a_))
                fn = bound(Wl, lam=xn)
                x1, f1, x2, f2 = (np.where(up, x2, xn), np.where(up, f2, fn),
                                  np.where(up, xn, x1), np.where(up, fn, f1))
                best = np.maximum(best, fn)
            lb = np.where(use, np.maximum(lb, best), lb)
    out[idx] = np.where(ok, lb, -np.inf)
    return out
