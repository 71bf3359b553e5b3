"""Interval extension: conservative enclosures over boxes of inputs.

``intervals`` encloses joint positions and link angles over input boxes (the optimizer's bounds
and the swept checks rely on it); ``angle_jacobian_intervals`` encloses d(link angle)/d(input)
over the same boxes by interval velocity analysis (the optimizer's second-order bounds)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import KinematicsError
from .angles import TWO_PI, arc_box, cos_range, sin_range
from .slides import rpr_intervals, rrp_intervals, slide_velocity

__all__ = ["IntervalSolution", "intervals", "refine_unknown", "angle_jacobian_intervals"]


@dataclass(frozen=True)
class IntervalSolution:
    """Conservative enclosure over a box of inputs (see :meth:`Linkage.intervals`).

    ``status``: 0 no configuration in the box closes (enclosures then meaningless), 1 every one
    closes, 2 unknown. Angle intervals are unwrapped (``lo <= hi``); a width >= 2 pi means unknown."""

    pos_lo: np.ndarray
    pos_hi: np.ndarray
    ang_lo: np.ndarray
    ang_hi: np.ndarray
    status: np.ndarray
    slide_lo: np.ndarray | None = None  # (K, n_dyads): a slide dyad's station range (NaN for others)
    slide_hi: np.ndarray | None = None


def _box_norm_range(lo, hi):
    """Exact min / max of |x| over the boxes [lo, hi] (K, 2)."""
    near = np.clip(0.0, lo, hi)
    far = np.maximum(np.abs(lo), np.abs(hi))
    return np.hypot(near[..., 0], near[..., 1]), np.hypot(far[..., 0], far[..., 1])


def _box_angle_range(lo, hi):
    """Exact range of the direction angle over boxes excluding the origin; (-pi, pi) elsewhere."""
    excl = (lo[..., 0] > 0) | (hi[..., 0] < 0) | (lo[..., 1] > 0) | (hi[..., 1] < 0)
    cen = 0.5 * (lo + hi)
    c = np.arctan2(cen[..., 1], cen[..., 0])
    xs = np.stack([lo[..., 0], hi[..., 0], lo[..., 0], hi[..., 0]], -1)
    ys = np.stack([lo[..., 1], lo[..., 1], hi[..., 1], hi[..., 1]], -1)
    rel = np.arctan2(ys, xs) - c[..., None]
    rel = (rel + math.pi) % TWO_PI - math.pi
    alo = c + rel.min(-1)
    ahi = c + rel.max(-1)
    alo = np.where(excl, alo, -math.pi)
    ahi = np.where(excl, ahi, math.pi)
    return alo, ahi, excl


def _cos_law_range(a, b, dlo, dhi):
    """Range of f(d) = (a^2 + d^2 - b^2) / (2 a d) over d in [dlo, dhi] (extremes at the ends or
    at d^2 = a^2 - b^2); f(0) is +-inf (0 when a == b)."""
    k = a * a - b * b

    def f(d):
        with np.errstate(divide="ignore", invalid="ignore"):
            v = (k + d * d) / (2.0 * a * d)
        v0 = np.inf if k > 0 else (-np.inf if k < 0 else 0.0)
        return np.where(d > 0, v, v0)

    f_lo, f_hi = f(dlo), f(dhi)
    fmin = np.minimum(f_lo, f_hi)
    fmax = np.maximum(f_lo, f_hi)
    if k > 0:
        ds = math.sqrt(k)
        inside = (dlo < ds) & (ds < dhi)
        fmin = np.where(inside, np.minimum(fmin, ds / a), fmin)
    return fmin, fmax


def intervals(lk, theta_lo, theta_hi, branches=None) -> IntervalSolution:
    """Conservative enclosure of joint positions and link angles over input boxes.

    For every theta in [theta_lo, theta_hi] (K, m) that closes, the solved positions lie in
    [pos_lo, pos_hi] and each link's frame angle (mod 2 pi) in [ang_lo, ang_hi]; widths shrink
    linearly with the input box away from toggles (near one, like the square root).

    Axis-aligned joint boxes are propagated in the ground frame, step by step:
    input: the link's angle interval is the input's; rigid: each joint box is a placed joint's
    box plus the exact bounding box of the arc swept by the local vector over the link's angle
    interval (intersected over the placed joints of the link); dyad: with D = box(Q) - box(P),
    d in [min |D|, max |D|] (exact), the direction of Q - P over D (exact when D excludes the
    origin, else unknown), gamma = acos((a^2 + d^2 - b^2) / (2 a d)) over d (extremes at the
    ends or at d^2 = a^2 - b^2) and beta likewise; link A's angle = angle(Q-P) + s gamma - its
    shape angle, link B's = angle(P-Q) - s beta - its shape angle, and C's box the
    intersection of box(P) + a arc(angle A) and box(Q) + b arc(angle B). Status per dyad:
    0 if d's interval misses [|a-b| - eps, a+b + eps], 1 if it lies strictly inside
    (|a-b|, a+b). Outputs are padded by 1e-12 * scale (positions) and 1e-12 rad (angles)
    to absorb rounding; acos arguments by 1e-14."""
    tlo = lk.as_theta(theta_lo)
    thi = lk.as_theta(theta_hi)
    if tlo.shape != thi.shape or np.any(tlo > thi):
        raise KinematicsError(
            "intervals: theta_lo and theta_hi must have one shape with theta_lo <= theta_hi",
            [i.link for i in lk.inputs],
        )
    br = lk.as_branches(branches)
    K = tlo.shape[0]
    J, NL = len(lk.joints), len(lk.link_names)
    pad = 1e-12 * lk.scale
    plo = np.full((K, J, 2), -np.inf)
    phi_ = np.full((K, J, 2), np.inf)
    alo = np.full((K, NL), -math.pi)
    ahi = np.full((K, NL), math.pi)
    gi = lk.lidx[lk.ground]
    alo[:, gi] = 0.0
    ahi[:, gi] = 0.0
    for j, xy in lk.shape[lk.ground].items():
        plo[:, lk.jidx[j]] = xy
        phi_[:, lk.jidx[j]] = xy
    status = np.ones(K, int)
    slo = np.full((K, lk.n_dyads), np.nan)
    shi = np.full((K, lk.n_dyads), np.nan)
    for c in lk.topology.compiled:
        if c[0] in ("rrp", "rpr"):
            if c[0] == "rrp":
                st, slo[:, c[1]], shi[:, c[1]] = rrp_intervals(c, br[c[1]], plo, phi_, alo, ahi, lk.tol, pad, gi)
            else:
                st, slo[:, c[1]], shi[:, c[1]] = rpr_intervals(c, br[c[1]], plo, phi_, alo, ahi, lk.tol, pad,
                                                               _box_norm_range, _box_angle_range)
            status = np.where((status == 0) | (st == 0), 0, np.maximum(status, st))
        elif c[0] == "input":
            alo[:, c[1]] = tlo[:, c[2]]
            ahi[:, c[1]] = thi[:, c[2]]
        elif c[0] == "dyad":
            _, i, jp, jq, jc, a, b, la, lb, al_a, al_b = c
            s = br[i]
            Dlo = plo[:, jq] - phi_[:, jp]
            Dhi = phi_[:, jq] - plo[:, jp]
            dl, dh = _box_norm_range(Dlo, Dhi)
            dl = dl * (1 - 1e-15)
            dh = dh * (1 + 1e-15)
            eps = np.maximum(lk.tol, 1e-12 * np.maximum(np.maximum(dh, max(a, b)), 1.0))
            lo_d, hi_d = abs(a - b), a + b
            none = (dl > hi_d + eps) | (dh < lo_d - eps)
            allc = (dl > lo_d) & (dh < hi_d) & (dl > 0)
            # d range restricted to where closure is possible (solve clamps inside eps)
            dlc = np.clip(dl, lo_d, hi_d)
            dhc = np.clip(dh, lo_d, hi_d)
            th_lo, th_hi, _ = _box_angle_range(Dlo, Dhi)
            fa_lo, fa_hi = _cos_law_range(a, b, dlc, dhc)
            fb_lo, fb_hi = _cos_law_range(b, a, dlc, dhc)
            widen = 1e-14
            g_lo = np.arccos(np.clip(fa_hi + widen, -1, 1))
            g_hi = np.arccos(np.clip(fa_lo - widen, -1, 1))
            b_lo = np.arccos(np.clip(fb_hi + widen, -1, 1))
            b_hi = np.arccos(np.clip(fb_lo - widen, -1, 1))
            if s > 0:
                IA = (th_lo + g_lo, th_hi + g_hi)
                IB = (th_lo + math.pi - b_hi, th_hi + math.pi - b_lo)
            else:
                IA = (th_lo - g_hi, th_hi - g_lo)
                IB = (th_lo + math.pi + b_lo, th_hi + math.pi + b_hi)
            IA = (IA[0] - 1e-12, IA[1] + 1e-12)
            IB = (IB[0] - 1e-12, IB[1] + 1e-12)
            amin, amax = arc_box(np.full(K, a), *IA)
            bmin, bmax = arc_box(np.full(K, b), *IB)
            clo = np.maximum(plo[:, jp] + amin, plo[:, jq] + bmin) - pad
            chi = np.minimum(phi_[:, jp] + amax, phi_[:, jq] + bmax) + pad
            empty = np.any(clo > chi, -1)
            none |= empty
            chi = np.where(empty[:, None], clo, chi)
            plo[:, jc], phi_[:, jc] = clo, chi
            alo[:, la], ahi[:, la] = IA[0] - al_a, IA[1] - al_a
            alo[:, lb], ahi[:, lb] = IB[0] - al_b, IB[1] - al_b
            st = np.where(none, 0, np.where(allc, 1, 2))
            status = np.where((status == 0) | (st == 0), 0, np.maximum(status, st))
        else:
            _, l, targets = c
            for jt, srcs in targets:
                lo_acc = np.full((K, 2), -np.inf)
                hi_acc = np.full((K, 2), np.inf)
                for jb, _, r, al in srcs:
                    bmin, bmax = arc_box(np.full(K, r), alo[:, l] + al - 1e-12, ahi[:, l] + al + 1e-12)
                    lo_acc = np.maximum(lo_acc, plo[:, jb] + bmin)
                    hi_acc = np.minimum(hi_acc, phi_[:, jb] + bmax)
                hi_acc = np.maximum(hi_acc, lo_acc)
                plo[:, jt], phi_[:, jt] = lo_acc - pad, hi_acc + pad
    if lk.topology.prismatic:
        return IntervalSolution(plo, phi_, alo, ahi, status, slo, shi)
    return IntervalSolution(plo, phi_, alo, ahi, status)


def refine_unknown(lk, theta_lo, theta_hi, branches, sol: IntervalSolution, pieces: int,
                   depth: int = 1) -> IntervalSolution:
    """``sol`` (:func:`intervals` over the boxes) refined where its status is 2 (unknown: the box reaches
    a toggle, or its enclosure is too wide to tell): each such box's inputs in ``pieces`` equal parts per
    input (parts still unknown refined again, ``depth`` levels in all), the enclosure the hull of those
    of its closing parts, the status 0 when no part closes and 1 when every part does.

    Why: near a toggle the dyad's distance range comes from the difference of two joint boxes (the
    bounding boxes of arcs), wider than the distances the box reaches, so a box wholly past the toggle
    (nothing closes) keeps status 2 and a box before it keeps link-angle intervals several times too
    wide (their width grows like the square root of the input's there). Neither is then proved
    infeasible, and such boxes hold the gap of a search whose optimum sits near the toggle.

    Valid: every input of the box lies in some part; if it closes, that part's status is not 0 and the
    solution lies in its enclosure, so in the hull (angles are taken mod 2 pi: each part's interval is
    moved by a multiple of 2 pi next to the first closing part's before the hull; a hull of 2 pi or more
    is unknown, [-pi, pi])."""
    status = np.asarray(sol.status)
    rows = np.flatnonzero(status == 2)
    if pieces <= 1 or not len(rows):
        return sol
    tlo = lk.as_theta(theta_lo)[rows]
    thi = lk.as_theta(theta_hi)[rows]
    n, m = tlo.shape
    grid = np.array(np.meshgrid(*[np.arange(pieces)] * m, indexing="ij")).reshape(m, -1).T  # (pieces^m, m)
    w = (thi - tlo) / pieces
    plo = (tlo[:, None, :] + grid[None] * w[:, None, :]).reshape(-1, m)
    phi = np.where(grid[None] == pieces - 1, thi[:, None, :], tlo[:, None, :] + (grid[None] + 1) * w[:, None, :])
    phi = phi.reshape(-1, m)
    part = intervals(lk, plo, phi, branches)
    if depth > 1:
        part = refine_unknown(lk, plo, phi, branches, part, pieces, depth - 1)
    k = grid.shape[0]
    st = np.asarray(part.status).reshape(n, k)
    closes = st != 0

    def hull(lo_, hi_, shape):
        """Per box, the hull over its closing parts (NaN entries, e.g. a revolute dyad's station, stay NaN)."""
        lo_ = np.asarray(lo_, float).reshape((n, k) + shape)
        hi_ = np.asarray(hi_, float).reshape((n, k) + shape)
        mask = closes.reshape((n, k) + (1,) * len(shape))
        with np.errstate(invalid="ignore"):
            return (np.where(mask, lo_, np.inf).min(axis=1), np.where(mask, hi_, -np.inf).max(axis=1))

    p_lo, p_hi = hull(part.pos_lo, part.pos_hi, sol.pos_lo.shape[1:])
    # angles: each part's interval moved next to the first closing part's (mod 2 pi), then the hull
    alo = np.asarray(part.ang_lo, float).reshape(n, k, -1)
    ahi = np.asarray(part.ang_hi, float).reshape(n, k, -1)
    first = np.argmax(closes, axis=1)
    ref = 0.5 * (alo + ahi)[np.arange(n), first]  # (n, NL)
    shift = TWO_PI * np.round((ref[:, None, :] - 0.5 * (alo + ahi)) / TWO_PI)
    a_lo, a_hi = hull(alo + shift, ahi + shift, alo.shape[2:])
    full = a_hi - a_lo >= TWO_PI
    a_lo, a_hi = np.where(full, -math.pi, a_lo), np.where(full, math.pi, a_hi)
    new = np.where(~closes.any(1), 0, np.where((st == 1).all(1), 1, 2))
    pos_lo, pos_hi = sol.pos_lo.copy(), sol.pos_hi.copy()
    ang_lo, ang_hi = sol.ang_lo.copy(), sol.ang_hi.copy()
    st_out = status.copy()
    ok = new != 0
    r = rows[ok]
    # both enclosures are valid: positions intersected, each link's angle interval the narrower one
    pos_lo[r] = np.maximum(pos_lo[r], p_lo[ok])
    pos_hi[r] = np.minimum(pos_hi[r], p_hi[ok])
    narrower = (a_hi[ok] - a_lo[ok]) < (ang_hi[r] - ang_lo[r])  # per link, the narrower of the two
    ang_lo[r] = np.where(narrower, a_lo[ok], ang_lo[r])
    ang_hi[r] = np.where(narrower, a_hi[ok], ang_hi[r])
    st_out[rows] = new
    extra = {}
    if sol.slide_lo is not None:
        s_lo, s_hi = hull(part.slide_lo, part.slide_hi, (sol.slide_lo.shape[1],))
        slo_out, shi_out = sol.slide_lo.copy(), sol.slide_hi.copy()
        slo_out[r], shi_out[r] = s_lo[ok], s_hi[ok]
        extra = dict(slide_lo=slo_out, slide_hi=shi_out)
    return IntervalSolution(pos_lo, pos_hi, ang_lo, ang_hi, st_out, **extra)


def _imul(alo, ahi, blo, bhi):
    """Interval product, broadcasting."""
    p = np.stack(np.broadcast_arrays(alo * blo, alo * bhi, ahi * blo, ahi * bhi))
    return p.min(0), p.max(0)


def angle_jacobian_intervals(lk, ang_lo, ang_hi, slide_rates: bool = False, slides=None, branches=None):
    """Conservative enclosure of d(link frame angle)/d(theta) over boxes.

    ``ang_lo/ang_hi`` (K, n_links): link frame-angle intervals over the boxes (from
    :meth:`Linkage.intervals`). Returns ``(jlo, jhi, valid)``: (K, n_links, m) bounds and a (K,) mask,
    False where a dyad's transmission angle interval reaches a toggle (no finite enclosure).

    Velocity analysis step by step with interval arithmetic: an input link turns at unit rate about its
    pivot; a rigid step adds ``omega * R(phi + pi/2) v`` to a placed joint's velocity; a dyad with
    a = C - P, b = C - Q solves ``v_P + omega_A a_perp = v_Q + omega_B b_perp``:
    ``omega_A = (dv . b) / cross(a, b)``, ``omega_B = (dv . a) / cross(a, b)``, dv = v_Q - v_P,
    ``cross(a, b) = |a||b| sin(angle_b - angle_a)``; slide dyads: :func:`.slides.slide_velocity`
    (``slides``: their station intervals (lo, hi) (K, n_dyads) from :meth:`Linkage.intervals`, needed on
    a moving rail and for RPR, whose boxes are otherwise not ``valid``; ``branches`` their signs). With
    ``slide_rates``, also ``(slo, shi)`` (K, n_dyads, m): d(station)/d(theta) (0 for revolute dyads).
    """
    ang_lo = np.asarray(ang_lo, float)
    ang_hi = np.asarray(ang_hi, float)
    K = ang_lo.shape[0]
    m = lk.n_inputs
    J, NL = len(lk.joints), len(lk.link_names)
    vlo = np.zeros((K, J, 2, m))
    vhi = np.zeros((K, J, 2, m))
    wlo = np.zeros((K, NL, m))
    whi = np.zeros((K, NL, m))
    valid = np.ones(K, bool)
    slo = np.zeros((K, lk.n_dyads, m))
    shi = np.zeros((K, lk.n_dyads, m))
    br = lk.as_branches(branches)
    for c in lk.topology.compiled:
        if c[0] in ("rrp", "rpr"):
            sl = (None, None) if slides is None else (slides[0][:, c[1]], slides[1][:, c[1]])
            ok, (slo[:, c[1]], shi[:, c[1]]) = slide_velocity(c, br[c[1]], ang_lo, ang_hi, vlo, vhi, wlo, whi, *sl)
            valid &= ok
        elif c[0] == "input":
            wlo[:, c[1], c[2]] = 1.0
            whi[:, c[1], c[2]] = 1.0
        elif c[0] == "dyad":
            _, i, jp, jq, jc, a, b, la, lb, al_a, al_b = c
            ga = (ang_lo[:, la] + al_a, ang_hi[:, la] + al_a)
            gb = (ang_lo[:, lb] + al_b, ang_hi[:, lb] + al_b)
            ca, sa = cos_range(*ga), sin_range(*ga)
            cb, sb = cos_range(*gb), sin_range(*gb)
            s_lo, s_hi = sin_range(gb[0] - ga[1], gb[1] - ga[0])
            cr_lo, cr_hi = a * b * s_lo, a * b * s_hi
            bad = (cr_lo <= 0) & (cr_hi >= 0)
            valid &= ~bad
            cr_lo = np.where(bad, 1.0, cr_lo)
            cr_hi = np.where(bad, 1.0, cr_hi)
            inv = (1.0 / cr_hi, 1.0 / cr_lo)  # cross interval excludes 0
            dlo = vlo[:, jq] - vhi[:, jp]
            dhi = vhi[:, jq] - vlo[:, jp]
            # dv . b and dv . a  (b = b_len (cos gb, sin gb))
            bx = (b * cb[0], b * cb[1])
            by = (b * sb[0], b * sb[1])
            ax_ = (a * ca[0], a * ca[1])
            ay_ = (a * sa[0], a * sa[1])
            e = lambda iv: (iv[0][:, None], iv[1][:, None])  # noqa: E731  (K,) -> (K, 1)
            t1 = _imul(dlo[:, 0], dhi[:, 0], *e(bx))
            t2 = _imul(dlo[:, 1], dhi[:, 1], *e(by))
            db = (t1[0] + t2[0], t1[1] + t2[1])
            t1 = _imul(dlo[:, 0], dhi[:, 0], *e(ax_))
            t2 = _imul(dlo[:, 1], dhi[:, 1], *e(ay_))
            da = (t1[0] + t2[0], t1[1] + t2[1])
            oa = _imul(*db, *e(inv))
            ob = _imul(*da, *e(inv))
            wlo[:, la], whi[:, la] = oa
            wlo[:, lb], whi[:, lb] = ob
            # v_C = v_P + omega_A a_perp, a_perp = (-a sin ga, a cos ga)
            px = _imul(*oa, *e((-ay_[1], -ay_[0])))
            py = _imul(*oa, *e(ax_))
            vlo[:, jc, 0], vhi[:, jc, 0] = vlo[:, jp, 0] + px[0], vhi[:, jp, 0] + px[1]
            vlo[:, jc, 1], vhi[:, jc, 1] = vlo[:, jp, 1] + py[0], vhi[:, jp, 1] + py[1]
        else:
            _, l, targets = c
            olo, ohi = wlo[:, l], whi[:, l]
            for jt, srcs in targets:
                jb, v, r, beta = srcs[0]
                g = (ang_lo[:, l] + beta, ang_hi[:, l] + beta)
                cg, sg = cos_range(*g), sin_range(*g)
                e = lambda iv: (iv[0][:, None], iv[1][:, None])  # noqa: E731
                px = _imul(olo, ohi, *e((-r * sg[1], -r * sg[0])))
                py = _imul(olo, ohi, *e((r * cg[0], r * cg[1])))
                vlo[:, jt, 0], vhi[:, jt, 0] = vlo[:, jb, 0] + px[0], vhi[:, jb, 0] + px[1]
                vlo[:, jt, 1], vhi[:, jt, 1] = vlo[:, jb, 1] + py[0], vhi[:, jb, 1] + py[1]
    if not slide_rates:
        return wlo, whi, valid
    return wlo, whi, valid, (slo, shi)

