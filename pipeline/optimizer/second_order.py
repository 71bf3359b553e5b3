"""The mean-value (second-order) lower bound of the objective over boxes of pose variables."""
from __future__ import annotations

import math

import numpy as np

from .bounds import TWO_PI, _kf, witness_points, witness_terms

__all__ = ["second_order"]

ITERS = 20
"""Golden-section steps per multiplier or weight search (the bracket shrinks to 0.618^20 = 6.6e-5 of the
interval; was 30, 24 for the max mixture). Speed only: every evaluated multiplier gives a valid bound.
A multiplier off by d costs about d times the slope's jump times the box's width, first order, so the
runner-up weights at a D_max kink (where the minimax optimum of a single link sits) keep 30 steps
(:data:`TIE_ITERS`)."""
TIE_ITERS = 30


def second_order(P, lo, hi, br, ang_lo, ang_hi, status, scales=None, centres=None, slides=None,
                 linear_scales=True, weights_out=None):
    """Mean-value (second-order) lower bound of the objective over boxes.

    Per link l, V_l(q) >= sum_{p in l} [psi_p(phi_c) + psi_p'(phi_c) dphi_l - K_p dphi_l^2 / 2] with the
    witness functions psi_p <= V_p (fixed points of M, smooth, |psi''| <= K_p); side witnesses taken at
    other angles of each pair's range (the fan, :func:`_fan_gain`) raise the constant above
    psi_p(phi_c) - K_p dmax^2 / 2, the slope kept. For any weights W_l >= 0,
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
    over the box (rho * ds per joint) is subtracted (``linear_scales`` False, or the linear field's
    eliminated offset) or, with monotone scales (:attr:`Problem.monotone`: every region nested under
    its scales, so each pair's variability grows with them), held at the box's smallest scales with no
    penalty, or, with the offset a search variable, their change enters the mean-value bound
    linearly in the offset and the link angles (:mod:`.field_order`; the witnesses are then recomputed
    with their region points kept apart, and K from the centre's own scales). Only for boxes where every
    configuration closes (status 1) and, without field terms or sliders, for boxes with a toggle (status
    2) whose centre closes, the link angles' change then taken from their intervals link by link;
    -inf elsewhere. Every lower bound subtracts the pairs' rounding
    budget. Prismatic joints' rail offsets enter their rail link like pairs, with their own witnesses
    (:func:`.rails.line_witness_terms`; ``slides``: the slide dyads' station intervals (B, n_dyads) x 2).
    ``weights_out`` (a dict, or None) receives "W" (B, nl): each box's link weights in its bound (NaN
    where there is none), for the split rule (:func:`.problem.contenders`).
    """
    from ..kinematics import angle_jacobian_intervals

    B = lo.shape[0]
    out = np.full(B, -np.inf)
    if weights_out is not None:
        weights_out["W"] = np.full((B, len(P.links)), np.nan)
    # boxes with a toggle (status 2: some configuration does not close) get the bound too, their link
    # angles' change taken from the angle intervals (below), where the scales are not linearised
    # (field_order) and there are no sliders
    toggles = P.m > 0 and not P.line_terms and not (scales is not None and not P.corner and linear_scales)
    idx = np.flatnonzero((status == 1) | ((status == 2) & toggles))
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
    if toggles:
        # a toggle box whose centre does not close: the expansion point's link angles are the angle
        # intervals' midpoints. The bound there takes every link's angle change from its interval
        # (below), and the witnesses' Taylor bounds hold about any angle, so the point need not be a
        # configuration (psi kept at the centre); a box with no closing configuration needs no valid bound.
        fin = np.all(np.isfinite(ang_lo) & np.isfinite(ang_hi), axis=1)
        mid = np.flatnonzero(~ok & (status[idx] == 2) & fin)
        a_c[mid] = 0.5 * (ang_lo[mid] + ang_hi[mid])
        ok[mid] = True
    n = len(idx)
    nl = len(P.links)
    Fl = np.zeros((n, nl))
    Sl = np.zeros((n, nl))
    Ql = np.zeros((n, nl))
    Pl = np.zeros((n, nl))
    Rl = np.zeros(nl)
    # under a field (the offset a search variable) the scales' change enters linearly (field_order)
    field = scales is not None and not P.corner and linear_scales
    if scales is not None:
        # scales at the centre pose, and how far they can move over the box (Hausdorff penalty)
        s_lo, s_hi = scales[0][idx], scales[1][idx]
    if scales is not None and P.monotone and not field:
        s_c = s_lo  # the witnesses at the box's smallest scales minorise V at every pose (no penalty)
    elif scales is not None:
        if P.corner or P.tau:
            bed = P.lk.place(pos, c[:, 0], np.zeros((len(c), 2)))
            bed = bed + P.offset(bed, c)[:, None, :]
        else:
            bed = P.lk.place(pos, c[:, 0], c[:, -2:])
        s_c = P.field.scale(bed.reshape(-1, 2)).reshape(bed.shape)
        ds = np.maximum(s_hi - s_c, s_c - s_lo).max(axis=2)  # (B, J)
        if not field:
            for p in P.pairs:
                if not p.monotone:  # a monotone pair's witnesses are taken at the smallest scales
                    Pl[:, p.link_index] += 2.0 * (P.rho[p.i] * ds[:, p.ii] + P.rho[p.j] * ds[:, p.jj])
    rates = None
    if P.line_terms and slides is None:  # the stations' intervals (evaluate_boxes passes its own)
        iv = P.lk.intervals(lo[:, 1:1 + P.m], hi[:, 1:1 + P.m], np.asarray(br, int))
        slides = (np.full((B, P.lk.n_dyads), np.nan), np.full((B, P.lk.n_dyads), np.nan))
        slides[0][idx], slides[1][idx] = iv.slide_lo, iv.slide_hi
    npr = len(P.pairs)
    lpair = np.array([p.link_index for p in P.pairs], int)
    J = len(P.joints)
    Tp = np.zeros((n, npr, J, 2)) if field else None  # per pair, the scales' coefficients (field_order)
    if field:
        Dl = np.zeros((n, nl))
        phis = []
    if P.m:
        if P.line_terms:
            wlo, whi, valid, rates = angle_jacobian_intervals(P.lk, ang_lo, ang_hi, slide_rates=True,
                                                              slides=(slides[0][idx], slides[1][idx]),
                                                              branches=np.asarray(br, int))
            ok &= valid
        else:
            wlo, whi, valid = angle_jacobian_intervals(P.lk, ang_lo, ang_hi)
            # no finite Jacobian (a toggle within reach) or some configuration that does not close: the
            # links' angle changes from their intervals instead, each link on its own (a relaxation:
            # dphi_l = dpsi + dalpha_l with dalpha_l in [ang_lo_l, ang_hi_l] - alpha_l(centre)), which
            # holds for every configuration of the box that closes
            imode = ~valid | (status[idx] == 2)
            wlo = np.where(imode[:, None, None], 0.0, wlo)
            whi = np.where(imode[:, None, None], 0.0, whi)
            mid_l = 0.5 * (ang_lo + ang_hi)
            acl = a_c + TWO_PI * np.round((mid_l - a_c) / TWO_PI)
            Dlo = np.where(imode[:, None], ang_lo - acl, 0.0)
            Dhi = np.where(imode[:, None], ang_hi - acl, 0.0)
    # D_max kinks (.kinks): per pair, the runner-up branch's value and slope differences (and scale
    # coefficients), and where it can overtake within the box
    dF = np.zeros((n, npr))
    dS = np.zeros((n, npr))
    tie = np.zeros((n, npr), bool)
    dTp = np.zeros((n, npr, J, 2)) if field else None
    for e, p in enumerate(P.pairs):
        li = p.link_index
        phi = a_c[:, li] + c[:, 0] + p.offset
        # largest |dphi| over the box: angle interval vs the centre's angle (same 2 pi branch)
        mid = 0.5 * (ang_lo[:, li] + ang_hi[:, li])
        ac = a_c[:, li] + TWO_PI * np.round((mid - a_c[:, li]) / TWO_PI)
        hp = 0.5 * (hi[:, 0] - lo[:, 0])
        dlo, dhi = ang_lo[:, li] - ac - hp, ang_hi[:, li] - ac + hp  # dphi's range over the box
        dmax = np.maximum(dhi, -dlo)
        Rl[li] += p.round
        si = sj = None
        if scales is not None:
            s_p = s_lo if (p.monotone and not field) else s_c
            si, sj = s_p[:, p.ii], s_p[:, p.jj]
        sides = []  # the fan's side witnesses (_fan_gain): (delta, value, slope, penalty)
        if field:
            val, slope, good, K, a1, Ti, Tj, pen = _field_pair(P, p, phi, s_c, ds, dmax)
            Tp[:, e, p.ii] += Ti
            Tp[:, e, p.jj] += Tj
            Pl[:, li] += pen
            for delta in _fan(dlo, dhi):
                v_, s_, g_, _, _, Ti_, Tj_, pen_ = _field_pair(P, p, phi + delta, s_c, ds, dmax + np.abs(delta))
                # held at the centre witness's scale coefficients: the difference over the scales' range
                mis = (_spread(Ti_ - Ti, s_lo[:, p.ii] - s_c[:, p.ii], s_hi[:, p.ii] - s_c[:, p.ii])
                       + _spread(Tj_ - Tj, s_lo[:, p.jj] - s_c[:, p.jj], s_hi[:, p.jj] - s_c[:, p.jj]))
                sides.append((delta, np.where(g_, v_, -np.inf), s_, pen_ - pen + mis))
        else:
            val, slope, good, m1 = witness_terms(p.wit, phi, si, sj, with_point=True)
            K = p.wit.K if si is None else _centre_k(P, p, si, sj)
            a1 = (None, m1)
            for delta in _fan(dlo, dhi):
                v_, s_, g_ = witness_terms(p.wit, phi + delta, si, sj)
                sides.append((delta, np.where(g_, v_, -np.inf), s_, 0.0))
        ok &= good
        gain = _fan_gain(val, slope, K, dlo, dhi, sides)
        Fl[:, li] += val
        Sl[:, li] += slope
        Ql[:, li] += 0.5 * K * dmax ** 2 - gain
        _runner_up(P, p, e, phi, si, sj, a1, dmax, K, dF, dS, tie, dTp)
        dF[:, e] -= gain  # the runner-up's own minorant does not gain (_fan_gain)
        if field:
            Dl[:, li] = dmax
            phis.append(phi)
    Xl = None  # per link and input: extra slope intervals (the sliders' stations, not a link angle)
    if P.line_terms:
        from .rails import line_witness_terms

        Xl = (np.zeros((n, nl, P.m)), np.zeros((n, nl, P.m)))
        line_witness_terms(P, c, pos, a_c, ang_lo, ang_hi, lo, hi, (slides[0][idx], slides[1][idx]),
                           rates, Fl, Sl, Ql, Rl, Xl)
    hpsi = 0.5 * (hi[:, 0] - lo[:, 0])
    t = 0.5 * (hi[:, 1:1 + P.m] - lo[:, 1:1 + P.m])
    if field:
        from .field_order import GridTerms, chains, cone, grid_gradients, one_sided, scale_linearization

        root, paths = chains(P)
        pr = pos[:, root]
        cp, sp = np.cos(c[:, 0]), np.sin(c[:, 0])
        Ur = np.stack([-(sp * pr[:, 0] + cp * pr[:, 1]), cp * pr[:, 0] - sp * pr[:, 1]], -1)  # perp(R p_root)
        eps = np.zeros((n, J))
        U = np.zeros((n, J, nl, 2))
        for k, path in enumerate(paths):
            if path is None:  # not connected to the ground: no chain (never for a valid linkage)
                ok[:] = False
                continue
            eps[:, k] = np.hypot(pr[:, 0], pr[:, 1]) * 0.5 * hpsi ** 2
            for e, sg in path:
                p = P.pairs[e]
                eps[:, k] += 0.5 * p.length * Dl[:, p.link_index] ** 2
                U[:, k, p.link_index] += sg * p.length * np.stack([-np.sin(phis[e]), np.cos(phis[e])], -1)
        Gf, Clo, Chi, more = scale_linearization(P, bed, s_c, s_lo, s_hi, scales[2][idx], scales[3][idx], eps)
        near = more if P.field.kind == "radial" else None
        grid = more if P.field.kind == "grid" else None
        iso = Gf.shape[2] == 1
        # the offset's half-widths; with tau (.placement) its one coordinate, g.do = dtau, as the ends of
        # its feasible part (``scales[4:6]``, :func:`.placement.tau_classify`) less the centre: every
        # feasible pose of the box has tau there (one-sided where the box straddles the bed's limit, at
        # which an optimum under a linear field sits)
        if P.tau:
            hxy = np.stack([scales[4][idx] - c[:, -1], scales[5][idx] - c[:, -1]], -1)
        else:
            hxy = 0.5 * (hi[:, -2:] - lo[:, -2:])

    D = dict(Fl=Fl, Sl=Sl, Ql=Ql, Pl=Pl, t=t, hpsi=hpsi)
    if P.m:
        D.update(wlo=wlo, whi=whi)
        if not P.line_terms:
            D.update(Dlo=Dlo, Dhi=Dhi)
    if Xl is not None:
        D.update(Xl=Xl)
    if field:
        D.update(Tp=Tp, Gf=Gf, Clo=Clo, Chi=Chi, U=U, Ur=Ur, eps=eps, hxy=hxy, dTp=dTp)
        if grid is not None:  # the arrays, so that _rows slices them with the rest
            D.update(grid=grid.arrays())
        if near is not None:
            D.update(near=near[0], wn=near[1])
    E = np.eye(nl)[lpair]  # pair -> link incidence (npr, nl)
    D.update(dF=dF, dS=dS, mu=np.zeros((n, npr)), nu=np.zeros((n, BED_TERMS)))

    def bound(W, lam=None, d=None, mu=None, nu=None, offset=False, adapt=False):
        """The bound for link weights W (n, nl) >= 0; ``lam`` (n,): multiplier of the most active
        link-angle constraint (see below); ``d``: the per-box arrays (default ``D``, every box); ``mu``
        (n, npr) in [0, 1]: the pairs' runner-up weights (.kinks; default ``d["mu"]``); ``nu``
        (n, BED_TERMS) >= 0: the bed margin terms' multipliers (under a field with the offset searched;
        default ``d["nu"]``);
        ``offset``: return the offset's coefficients (n, 2) instead (under a field); ``adapt``: under a
        grid field, each joint's gradient chosen for these weights (field_order.grid_gradients; dearer,
        so the searches below hold the centre cells' gradients and the result gets one such call)."""
        d = D if d is None else d
        mu = d["mu"] if mu is None else mu
        Fl_ = d["Fl"] + (mu * d["dF"]) @ E
        Sl_ = d["Sl"] + (mu * d["dS"]) @ E
        A = W * Sl_
        if lam is not None:
            A = A + lam[:, None] * d["Cg"]
        extra = 0.0
        hpsi_ = d["hpsi"]
        if field:
            T = np.einsum("bp,bpjx->bjx", W[:, lpair], d["Tp"] + mu[:, :, None, None] * d["dTp"])
            if iso:
                T = T.sum(-1, keepdims=True)
            nu_ = d["nu"] if nu is None else nu
            bt = _bed_term(d, nu_) if "bed_k" in d else None
            if adapt and "grid" in d:  # each joint's gradient chosen to cancel the offset's coefficient
                gt = GridTerms(*d["grid"])
                g = grid_gradients(gt, T, np.zeros((len(T), 2)) if bt is None else bt.sum(1))
                tau = np.einsum("bje,bjex->bjx", T, g)
                pen = one_sided(T, *gt.penalties(g)).sum((1, 2))
            else:
                tau = np.einsum("bje,bjex->bjx", T, d["Gf"])
                if near is not None:
                    tau, pen = cone(P, T, tau, d["Clo"], d["Chi"], d["near"], d["wn"], d["eps"],
                                    None if bt is None else bt.sum(1))
                else:
                    pen = one_sided(T, d["Clo"], d["Chi"]).sum((1, 2))
            if bt is not None:  # the bed margin's Lagrangian term (below): its joint's displacement
                tau = tau + bt
                pen = pen + np.sum(nu_ * (np.take_along_axis(d["eps"], d["bed_k"], 1) + d["bed_g"]), axis=1)
            if offset:
                return tau.sum(1)
            A = A + np.einsum("bjx,bjlx->bl", tau, d["U"])
            if P.tau:  # linear field: tau.sum(1) = (sum_k T_k) g, and (sum_k T_k) is d tau's coefficient
                g = np.asarray(P.field.gradient, float)
                ct = (tau.sum(1) @ g) / float(g @ g)  # the smallest of ct * dtau over the feasible part
                xy = -np.minimum(ct * d["hxy"][:, 0], ct * d["hxy"][:, 1])
            else:
                xy = np.sum(np.abs(tau.sum(1)) * d["hxy"], axis=1)
            extra = -pen - xy
            lin = -np.abs(A.sum(1) + np.einsum("bjx,bx->b", tau, d["Ur"])) * hpsi_
        else:
            lin = -np.abs(A.sum(1)) * hpsi_
        if P.m:
            t_, wlo_, whi_ = d["t"], d["wlo"], d["whi"]
            glo = np.einsum("bl,blk->bk", A, np.where(A[..., None] >= 0, wlo_, whi_))
            ghi = np.einsum("bl,blk->bk", A, np.where(A[..., None] >= 0, whi_, wlo_))
            if "Xl" in d:  # W >= 0: the sliders' stations
                glo = glo + np.einsum("bl,blk->bk", W, d["Xl"][0])
                ghi = ghi + np.einsum("bl,blk->bk", W, d["Xl"][1])
            lin += np.sum(np.minimum.reduce([glo * -t_, glo * t_, ghi * -t_, ghi * t_]), axis=1)
            if "Dlo" in d:  # the links' angle intervals where the Jacobian does not serve (0 elsewhere)
                lin += np.sum(np.minimum(A * d["Dlo"], A * d["Dhi"]), axis=1)
        val = ((W * (Fl_ - d["Ql"] - d["Pl"])).sum(1) + lin + extra) - W @ Rl
        return val if lam is None else val - lam * d["g_c"]

    if P.kind != "max":
        Wb = np.broadcast_to(P.weights, (n, nl))
        lb = bound(Wb)
    else:
        eye = np.eye(nl)
        singles = np.stack([bound(np.broadcast_to(eye[l], (n, nl))) for l in range(nl)])
        lb = np.max(singles, axis=0)
        Wb = eye[np.argmax(singles, axis=0)]
        if nl > 1:
            order = np.argsort(-Fl, axis=1)
            e1, e2 = eye[order[:, 0]], eye[order[:, 1]]
            best, xb = _golden(lambda x: bound(x[:, None] * e1 + (1.0 - x[:, None]) * e2),
                               np.zeros(n), np.ones(n), ITERS)
            Wb = np.where((best > lb)[:, None], xb[:, None] * e1 + (1.0 - xb[:, None]) * e2, Wb)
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
    lam = None  # the link-angle term's multiplier per box (None: no term)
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
            D.update(Cg=Cg, g_c=g_c)
            top = 2.0 * np.sum(np.abs(Wl * Sl), axis=1) + 1e-300
            best, xl = _golden(lambda x: bound(Wl, lam=x), np.zeros(n), top, ITERS)
            better = use & (best > lb)
            Wb = np.where(better[:, None], Wl, Wb)
            lam = np.where(better, xl, 0.0)
            lb = np.where(use, np.maximum(lb, best), lb)
    if tie.any():  # D_max kinks: each tied pair's runner-up weight, the rest held (.kinks)
        lb = _mix_ties(bound, D, Wb, lam, lb, tie)
    if field and not P.tau and ok.any():  # the bed margin, the runner-up weights held
        lb = _bed_lagrangian(P, bound, D, Wb, lam, lb, bed, scales[2][idx], scales[3][idx], ok)
    if field and grid is not None and ok.any():  # the weights and multipliers found, the gradients chosen
        lb = np.maximum(lb, bound(Wb, lam=lam, adapt=True))
    out[idx] = np.where(ok, lb, -np.inf)
    if weights_out is not None:
        weights_out["W"][idx] = np.where(ok[:, None], Wb, np.nan)
    return out


BED_TERMS = 2
"""Bed margin terms per box (:func:`_bed_lagrangian`): an optimum under a field often has two joints on
the margin (one at the low x edge, another at the low y edge: the scales grow away from a corner), and
one multiplier cancels the objective's slope across one edge only (random field four-bar 17, joints C
and D on the low y and low x edges: gap 1.3e-3 at 60k boxes with one term, 1.7e-5 with two)."""


def _bed_term(d, nu):
    """Per joint the bed terms' coefficients (n, J, 2) of the displacement DP_k: -nu_t sigma_t at each
    term's joint and axis (:func:`_bed_lagrangian`; ``nu`` (n, BED_TERMS))."""
    n = len(nu)
    bt = np.zeros((n,) + d["eps"].shape[1:] + (2,))
    np.add.at(bt, (np.arange(n)[:, None], d["bed_k"], d["bed_e"]), -nu * d["bed_s"])
    return bt


def _bed_lagrangian(P, bound, D, W, lam, lb, bed, clo, chi, ok, iters: int = ITERS):
    """Raise ``lb`` by Lagrangian terms for the bed margin, where an optimum under a field often sits (the
    scales grow towards one edge: the objective's slope in the offset does not vanish there, and a plain
    bound stays first order in x, y). For a feasible pose every joint has g = sigma (P_k,e - edge) + 1e-9
    >= 0 (the feasibility test's tolerance; sigma = +1 for the low edge m, -1 for the high edge X_e - m),
    so F >= F - sum_t nu_t g_t for all nu_t >= 0, and along the chains (:mod:`.field_order`)
    g(q) = g(c) + sigma DP_k,e(q) with DP_k = do + dpsi perp(R p_root) + sum_l U_kl dphi_l + rho_k,
    |rho_k| <= eps_k: each term adds -nu_t sigma_t to its joint's coefficient of DP_k (beside the scales'
    own) and the constant -nu_t g_t(c) - nu_t eps_k. :data:`BED_TERMS` terms per box: the joints and
    edges of least slack at the centre among the joint boxes that reach the edge (``clo``/``chi``:
    clipped there). The multipliers by coordinate ascent (the bound is concave in nu; every nu >= 0 is
    valid for the feasible poses): per term in turn, the others held, golden-section search on [0, 2 |the
    offset's coefficient along its axis|], where the bound rises from the term's current nu at all. The
    best nu are kept in ``D["nu"]``."""
    X, Y = P.bed
    m = P.margin
    n = len(lb)
    lo_e, hi_e = np.array([m, m]), np.array([X - m, Y - m])
    # slack of every joint at both edges of both axes (n, J, 2 axes, 2 sides), inf where the box does not
    # reach that edge
    sl = np.stack([bed - lo_e, hi_e - bed], -1) + 1e-9
    reach = np.stack([clo <= lo_e, chi >= hi_e], -1)
    sl = np.where(reach, sl, np.inf).reshape(n, -1)
    T = min(BED_TERMS, sl.shape[1])
    kk = np.argsort(sl, axis=1)[:, :T]
    slt = np.take_along_axis(sl, kk, 1)
    use = ok[:, None] & np.isfinite(slt)
    if not use.any():
        return lb
    k, rest = np.divmod(kk, 4)
    e, side = np.divmod(rest, 2)
    pad = ((0, 0), (0, BED_TERMS - T))
    D.update(bed_k=np.pad(np.where(use, k, 0), pad), bed_e=np.pad(np.where(use, e, 0), pad),
             bed_s=np.pad(np.where(use, np.where(side == 0, 1.0, -1.0), 0.0), pad),
             bed_g=np.pad(np.where(use, slt, 0.0), pad))
    lb = lb.copy()
    for t in range(T):
        rows = np.flatnonzero(use[:, t])
        if not len(rows):
            continue
        d_ = _rows(D, rows)
        Wr, lr = W[rows], None if lam is None else lam[rows]
        base = d_["nu"]  # the multipliers found so far (lb holds their bound)
        probe = lb[rows]
        nu = base.copy()
        nu[:, t] += 1e-6 * (np.abs(probe) + 1.0)
        up = bound(Wr, lam=lr, d=d_, nu=nu) > probe  # concave: no rise from here, its maximum is here
        if not up.any():
            continue
        rows, d_, base = rows[up], _rows(d_, up), base[up]
        Wr, lr = W[rows], None if lam is None else lam[rows]
        nu = base.copy()
        nu[:, t] = 0.0
        # the offset's coefficient along the term's axis without it sets the search interval
        coef = bound(Wr, lam=lr, d=d_, nu=nu, offset=True)
        top = 2.0 * np.abs(coef[np.arange(len(rows)), d_["bed_e"][:, t]]) + 1e-300

        def f(x):
            nu_ = base.copy()
            nu_[:, t] = x
            return bound(Wr, lam=lr, d=d_, nu=nu_)
        best, xb = _golden(f, np.zeros(len(rows)), top, iters)
        better = best > lb[rows]
        lb[rows] = np.where(better, best, lb[rows])
        D["nu"][rows[better], t] = xb[better]
    return lb


def _runner_up(P, p, e, phi, si, sj, a1, dmax, K, dF, dS, tie, dTp):
    """Pair e's runner-up D_max branch at the centre (.kinks): value and slope differences into dF, dS
    from the witness the bound uses (``a1``: its unscaled points (a1i, a1j), or (None, m_max)), the
    boxes where it can overtake into ``tie`` and, under a field (``dTp`` not None), the difference of
    the two a-terms' scale coefficients (as in :func:`_field_pair`)."""
    from .kinks import branch_terms, runner_up, tie_mask

    d = p.length * np.stack([np.cos(phi), np.sin(phi)], -1)
    one = np.ones_like(d)
    si_, sj_ = (one, one) if si is None else (si, sj)
    m1 = a1[1] if a1[0] is None else sj_ * a1[1] - si_ * a1[0]
    pts = runner_up(p.wit, d, m1, si, sj)
    if pts is None:
        return
    a2i, a2j = pts
    m2 = sj_ * a2j - si_ * a2i
    dval, dslope, n1, n2 = branch_terms(p.length, phi, m1, m2)
    dF[:, e] = dval
    dS[:, e] = dslope
    tie[:, e] = tie_mask(dval, dslope, dmax, K)
    if dTp is not None:
        a1i, a1j = a1
        dTp[:, e, p.jj] += n2 * a2j - n1 * a1j
        dTp[:, e, p.ii] += -n2 * a2i + n1 * a1i


STEP = 1e-6
"""The runner-up weight at which :func:`_mix_ties` tests whether mixing raises a bound at all."""


def _mix_ties(bound, D, W, lam, lb, tie, iters: int = TIE_ITERS):
    """Raise the bounds ``lb`` (n,) at link weights W (and link-angle multipliers ``lam``, None: none)
    by the pairs' runner-up weights mu (.kinks): one
    golden-section search per tied pair over its boxes, the other pairs' mu held (coordinate ascent of
    a concave function; every mu in [0, 1] gives a valid bound, and mu = 0 is the bound ``lb``). The
    best mu is kept in ``D["mu"]`` for the later terms."""
    lb = lb.copy()
    for e in np.flatnonzero(tie.any(axis=0)):
        rows = np.flatnonzero(tie[:, e])
        # concave in mu: where the bound does not rise from mu = 0 its maximum is at 0 (no search there;
        # near a radial field's centre, whose cone subgradient is not affine in mu, a speed choice only:
        # every mu is valid)
        d_ = _rows(D, rows)
        m = d_["mu"].copy()
        m[:, e] = STEP
        rows = rows[bound(W[rows], lam=None if lam is None else lam[rows], d=d_, mu=m) > lb[rows]]
        if not len(rows):
            continue
        d_ = _rows(D, rows)
        Wr, lr = W[rows], None if lam is None else lam[rows]
        base = d_["mu"]

        def f(x):
            m = base.copy()
            m[:, e] = x
            return bound(Wr, lam=lr, d=d_, mu=m)
        best, xb = _golden(f, np.zeros(len(rows)), np.ones(len(rows)), iters)
        up = best > lb[rows]
        lb[rows] = np.where(up, best, lb[rows])
        D["mu"][rows[up], e] = xb[up]
    return lb


def _rows(D, rows):
    """The per-box arrays ``D`` (arrays, or tuples of arrays) at boxes ``rows`` (indices or a mask)."""
    return {k: (v[rows] if isinstance(v, np.ndarray) else tuple(x[rows] for x in v)) for k, v in D.items()}


def _centre_k(P, p, si, sj):
    """|psi''| bound K (per box) for a pair's witnesses taken at the centre pose's scales si, sj (B, 2):
    |m| <= rho_i max(si) + rho_j max(sj) for every witness m of the scaled regions, whatever the
    centre's position (a centre off the bed can have scales above the bed's largest, which the
    pair's bed-wide K assumes)."""
    rc = P.rho[p.i] * si.max(1) + P.rho[p.j] * sj.max(1)
    L = p.length
    return np.where(rc < L, 2.0 * _kf(L, np.where(rc < L, rc, 0.0)), np.inf)


def _field_pair(P, p, phi, s_c, ds, dmax):
    """One pair's witness value, slope, validity, curvature bound K and D_max points (ai, aj) at the centre
    scales, its scale coefficients T at joints i and j (n, 2) each and its cross and quadratic penalties
    (n,) for angle changes up to ``dmax``: see :mod:`.field_order`. The witnesses are recomputed here with
    their region points kept apart."""
    L = p.length
    u = np.stack([np.cos(phi), np.sin(phi)], -1)
    up = np.stack([-np.sin(phi), np.cos(phi)], -1)
    d = L * u
    si, sj = s_c[:, p.ii], s_c[:, p.jj]
    ai, aj, bi, bj = witness_points(p.wit, d, si, sj)
    a = d + sj * aj - si * ai
    b = d + sj * bj - si * bi
    na = np.linalg.norm(a, axis=1)
    nb = np.linalg.norm(b, axis=1)
    rc = P.rho[p.i] * si.max(1) + P.rho[p.j] * sj.max(1)
    good = (rc < 0.5 * L) & (nb > 0.5 * L) & (si.min(1) > 0) & (sj.min(1) > 0)
    rs = np.minimum(rc, 0.5 * L)
    nb = np.maximum(nb, 1e-300)
    val = na - nb
    slope = L * (np.einsum("ki,ki->k", up, a) / na - np.einsum("ki,ki->k", up, b) / nb)
    K = 2.0 * _kf(L, rs)
    ua, ub = a / na[:, None], b / nb[:, None]
    dab = P.rho[p.i] * ds[:, p.ii] + P.rho[p.j] * ds[:, p.jj]
    kappa = L * (L + rs) / (L - rs) ** 2
    pen = np.minimum(2.0, kappa * dmax) * 2.0 * dab + dab ** 2 / (2.0 * (L - rs))
    return val, slope, good, K, (ai, aj), -ua * ai + ub * bi, ua * aj - ub * bj, pen


FAN = (1.0 / 6.0, 5.0 / 6.0)
"""Where the fan's side witnesses sit in a pair's angle range [dlo, dhi] (:func:`_fan_gain`)."""


def _fan(dlo, dhi):
    """The side witnesses' angle offsets from the centre (:data:`FAN`)."""
    return [dlo + f * (dhi - dlo) for f in FAN]


def _spread(dT, lo, hi):
    """max over ds in [lo, hi] (n, 2) of -dT . ds (n,): the cost of holding coefficients dT off."""
    return np.sum(np.maximum(-dT * lo, -dT * hi), axis=1)


def _fan_gain(F0, S0, K, dlo, dhi, sides):
    """What a fan of witnesses adds to a pair's minorant over its angle range x in [dlo, dhi].

    The centre witness gives psi_0(x) >= F0 + S0 x - K x^2 / 2, so the bound charges K dmax^2 / 2. Each
    side witness, a fixed point pair taken at angle offset delta, gives another minorant of V,
    q(x) = F + S (x - delta) - K (x - delta)^2 / 2 - pen (``pen``: what holding it to the centre's scale
    terms costs), and V >= max_k q_k. With the bound's slope S0 kept, the best constant is
    F' = min_x [max_k q_k(x) - S0 x], exact: q_k(x) = c_k + m_k x - K x^2 / 2 (one K), so the function
    is a concave quadratic plus a convex piecewise-linear one, and its minimum lies at an end of the
    range or where two of the lines c_k + m_k x cross. The gain F' - (F0 - K dmax^2 / 2) >= 0 (the
    centre witness alone gives that much) is returned (0 where K is not finite)."""
    K = np.broadcast_to(K, np.shape(F0))
    fin = np.isfinite(K)
    K = np.where(fin, K, 0.0)
    c = [F0] + [F - pen - S * dl - 0.5 * K * dl ** 2 for dl, F, S, pen in sides]
    m = [S0] + [S + K * dl for dl, F, S, pen in sides]
    C, M = np.stack(c, 1), np.stack(m, 1)
    good = np.isfinite(C) & np.isfinite(M)  # a side witness that is not valid (or centre's: no gain)
    C, M = np.where(good, C, -np.inf), np.where(good, M, 0.0)
    fin &= good[:, 0]
    xs = [dlo, dhi]
    for a in range(len(c)):
        for b in range(a + 1, len(c)):
            dm = M[:, a] - M[:, b]
            x = np.divide(C[:, b] - C[:, a], dm, out=np.array(dlo, float), where=dm != 0.0)
            xs.append(np.clip(np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0), dlo, dhi))
    X = np.stack(xs, 1)
    H = np.max(C[:, None, :] + M[:, None, :] * X[..., None], axis=2) - (0.5 * K[:, None] * X + S0[:, None]) * X
    gain = H.min(1) - (F0 - 0.5 * K * np.maximum(dhi, -dlo) ** 2)
    return np.where(fin & np.isfinite(gain), np.maximum(gain, 0.0), 0.0)


def _golden(f, a, b, iters):
    """Golden-section search of a (per box) concave f over [a, b] (arrays): (best value, its argument).
    Every evaluated point is a valid bound; the best evaluated one is returned."""
    g = 0.5 * (math.sqrt(5.0) - 1.0)
    a_, b_ = a.copy(), b.copy()
    x1, x2 = b_ - g * (b_ - a_), a_ + g * (b_ - a_)
    f1, f2 = f(x1), f(x2)
    best = np.maximum(f1, f2)
    xb = np.where(f1 >= f2, x1, x2)
    for _ in range(iters):
        up = f1 < f2  # the maximum lies in [x1, b]
        a_ = np.where(up, x1, a_)
        b_ = np.where(up, b_, x2)
        xn = np.where(up, a_ + g * (b_ - a_), b_ - g * (b_ - a_))
        fn = f(xn)
        x1, f1, x2, f2 = (np.where(up, x2, xn), np.where(up, f2, fn),
                          np.where(up, xn, x1), np.where(up, fn, f1))
        xb = np.where(fn > best, xn, xb)
        best = np.maximum(best, fn)
    return best, xb

