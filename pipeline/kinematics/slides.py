"""Interval extension and velocity enclosure of the dyads with a prismatic joint (RRP, RPR).

Called by :mod:`.intervals` for the compiled steps ``("rrp", ...)`` and ``("rpr", ...)`` of
:meth:`~pipeline.kinematics.topology.Topology._compile_slide`; the geometry is the one of
:func:`~pipeline.kinematics.solve._solve_slide` (the rail's axis ``a0 + s u`` in its frame, ``s`` the
stroke coordinate). Every enclosure is conservative: for every input in the box that assembles (the
dyad closes and ``s`` lies in the stroke), the solved value lies inside."""
from __future__ import annotations

import math

import numpy as np

from .angles import arc_box, cos_range, sin_range

__all__ = ["rrp_intervals", "rpr_intervals", "slide_velocity"]


def _imul(alo, ahi, blo, bhi):
    p = np.stack(np.broadcast_arrays(alo * blo, alo * bhi, ahi * blo, ahi * bhi))
    return p.min(0), p.max(0)


def _lin(al, be, xlo, xhi, ylo, yhi):
    """Exact range of al x + be y over the boxes (al, be scalars)."""
    lo = np.where(al >= 0, al * xlo, al * xhi) + np.where(be >= 0, be * ylo, be * yhi)
    hi = np.where(al >= 0, al * xhi, al * xlo) + np.where(be >= 0, be * yhi, be * ylo)
    return lo, hi


def _status(none, allc):
    return np.where(none, 0, np.where(allc, 1, 2))


def rrp_intervals(c, sign, plo, phi_, alo, ahi, tol, pad, ground_index):
    """RRP step over boxes, in place: the joint's box, the revolute link's and the block's angles.

    With the rail's frame angle in [f_lo, f_hi] and its joint box, P's box is moved into the rail's
    frame (interval rotation; exact for the ground, whose angle is 0), where t = (p - a0).u and
    h = cross(u, p - a0) have exact ranges; s = t + sign sqrt(a^2 - h^2) is bounded by the sum of the
    ranges, the angle of C - P relative to u is -asin(h/a) (sign +1) or pi + asin(h/a) (monotone in h,
    exact), and C's box is P's box plus the arc of radius a over that angle (intersected, on the
    ground, with the box of the axis over the stroke). Returns (status (K,), s_lo, s_hi)."""
    _, i, jp, jc, a, la, al_a, lr, jr, r_loc, a0, u, smin, smax, lb = c
    flo, fhi = alo[:, lr], ahi[:, lr]
    dlo = plo[:, jp] - phi_[:, jr]
    dhi = phi_[:, jp] - plo[:, jr]
    cr, sr = cos_range(flo, fhi), sin_range(flo, fhi)
    xa = _imul(*cr, dlo[:, 0], dhi[:, 0])
    xb = _imul(*sr, dlo[:, 1], dhi[:, 1])
    ya = _imul(*sr, dlo[:, 0], dhi[:, 0])
    yb = _imul(*cr, dlo[:, 1], dhi[:, 1])
    off = r_loc - a0  # p - a0 = Rot(-phi)(P - R) + r_loc - a0
    xlo, xhi = xa[0] + xb[0] + off[0], xa[1] + xb[1] + off[0]
    ylo, yhi = yb[0] - ya[1] + off[1], yb[1] - ya[0] + off[1]
    tl, th = _lin(u[0], u[1], xlo, xhi, ylo, yhi)
    hl, hh = _lin(-u[1], u[0], xlo, xhi, ylo, yhi)
    eps = np.maximum(tol, 1e-12 * np.maximum(np.maximum(np.abs(hl), np.abs(hh)), max(a, 1.0)))
    habs_lo = np.where((hl <= 0) & (hh >= 0), 0.0, np.minimum(np.abs(hl), np.abs(hh)))
    habs_hi = np.maximum(np.abs(hl), np.abs(hh))
    k_hi = np.sqrt(np.maximum(a * a - habs_lo ** 2, 0.0)) * (1 + 1e-15)
    k_lo = np.sqrt(np.maximum(a * a - np.minimum(habs_hi, a) ** 2, 0.0)) * (1 - 1e-15)
    if sign > 0:
        slo, shi = tl + k_lo, th + k_hi
    else:
        slo, shi = tl - k_hi, th - k_lo
    slo, shi = slo - pad, shi + pad
    none = (habs_lo > a + eps) | (shi < smin - eps) | (slo > smax + eps)
    allc = (habs_hi < a) & (slo > smin) & (shi < smax)
    q_lo = np.arcsin(np.clip(hl / a - 1e-14, -1, 1))
    q_hi = np.arcsin(np.clip(hh / a + 1e-14, -1, 1))
    au = math.atan2(u[1], u[0])
    if sign > 0:
        g_lo, g_hi = -q_hi, -q_lo
    else:
        g_lo, g_hi = math.pi + q_lo, math.pi + q_hi
    IA = (flo + au + g_lo - 1e-12, fhi + au + g_hi + 1e-12)
    amin, amax = arc_box(np.full(len(flo), a), *IA)
    clo = plo[:, jp] + amin - pad
    chi = phi_[:, jp] + amax + pad
    sc_lo, sc_hi = np.maximum(slo, smin - eps), np.minimum(shi, smax + eps)
    if lr == ground_index:  # the axis is fixed: C lies on its segment over the stroke
        A0 = plo[:, jr] + (a0 - r_loc)
        e0 = A0 + sc_lo[:, None] * u
        e1 = A0 + sc_hi[:, None] * u
        clo = np.maximum(clo, np.minimum(e0, e1) - pad)
        chi = np.minimum(chi, np.maximum(e0, e1) + pad)
    empty = np.any(clo > chi, -1) | (sc_lo > sc_hi)
    none |= empty
    chi = np.where(empty[:, None], clo, chi)
    plo[:, jc], phi_[:, jc] = clo, chi
    alo[:, la], ahi[:, la] = IA[0] - al_a, IA[1] - al_a
    alo[:, lb], ahi[:, lb] = flo, fhi
    return _status(none, allc), sc_lo, sc_hi


def rpr_intervals(c, sign, plo, phi_, alo, ahi, tol, pad, box_norm_range, box_angle_range):
    """RPR step over boxes, in place: the rail's and the block's angle intervals.

    With D = box(C) - box(Q), d in [min |D|, max |D|] (exact) and the direction of D (exact when D
    excludes the origin): s = -w.u + sign sqrt(d^2 - e^2) and asin(e / d) are monotone in d, and the
    rail's angle is angle(D) - (angle(u) + asin(e/d)) for sign +1, angle(D) - (angle(u) + pi -
    asin(e/d)) for -1. Returns (status (K,), s_lo, s_hi)."""
    _, i, jq, jc, lr, q_loc, a0, u, smin, smax, lb = c
    w = a0 - q_loc
    wu = float(w @ u)
    e = float(u[0] * w[1] - u[1] * w[0])
    Dlo = plo[:, jc] - phi_[:, jq]
    Dhi = phi_[:, jc] - plo[:, jq]
    dl, dh = box_norm_range(Dlo, Dhi)
    dl, dh = dl * (1 - 1e-15), dh * (1 + 1e-15)
    eps = np.maximum(tol, 1e-12 * np.maximum(dh, max(abs(e), 1.0)))
    dlc = np.maximum(dl, abs(e))
    dhc = np.maximum(dh, abs(e))
    k_lo = np.sqrt(np.maximum(dlc * dlc - e * e, 0.0)) * (1 - 1e-15)
    k_hi = np.sqrt(np.maximum(dhc * dhc - e * e, 0.0)) * (1 + 1e-15)
    if sign > 0:
        slo, shi = -wu + k_lo, -wu + k_hi
    else:
        slo, shi = -wu - k_hi, -wu - k_lo
    slo, shi = slo - pad, shi + pad
    th_lo, th_hi, excl = box_angle_range(Dlo, Dhi)
    none = (dh < abs(e) - eps) | (shi < smin - eps) | (slo > smax + eps)
    allc = (dl > abs(e)) & excl & (slo > smin) & (shi < smax)
    if e == 0.0:
        q_lo = q_hi = np.zeros_like(dl)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            r1 = np.arcsin(np.clip(e / np.where(dlc > 0, dlc, np.inf), -1, 1))
            r2 = np.arcsin(np.clip(e / np.where(dhc > 0, dhc, np.inf), -1, 1))
        q_lo, q_hi = np.minimum(r1, r2), np.maximum(r1, r2)
    au = math.atan2(u[1], u[0])
    if sign > 0:
        b_lo, b_hi = au + q_lo, au + q_hi
    else:
        b_lo, b_hi = au + math.pi - q_hi, au + math.pi - q_lo
    flo = th_lo - b_hi - 1e-12
    fhi = th_hi - b_lo + 1e-12
    alo[:, lr], ahi[:, lr] = flo, fhi
    alo[:, lb], ahi[:, lb] = flo, fhi
    return _status(none, allc), np.maximum(slo, smin - eps), np.minimum(shi, smax + eps)


def _dot_dir(blo, bhi, vlo, vhi):
    """Range of (cos b, sin b) . v for b in [blo, bhi] (K,) and v in the boxes (K, 2, m)."""
    e = lambda iv: (iv[0][:, None], iv[1][:, None])  # noqa: E731  (K,) -> (K, 1)
    x = _imul(*e(cos_range(blo, bhi)), vlo[:, 0], vhi[:, 0])
    y = _imul(*e(sin_range(blo, bhi)), vlo[:, 1], vhi[:, 1])
    return x[0] + y[0], x[1] + y[1]


def _sub(alo, ahi, blo, bhi):
    return alo - bhi, ahi - blo


def slide_velocity(c, sign, ang_lo, ang_hi, vlo, vhi, wlo, whi, s_lo, s_hi):
    """Velocity enclosure of a slide step, in place; returns (valid (K,), rate (lo, hi) (K, m)): where
    ``valid`` the link rates and the station's rate ds/dtheta are enclosed (False near a toggle, or
    without station intervals ``s_lo, s_hi`` (K,) on a moving rail or an RPR step).

    With the rail's unit axis U and normal N (angles from the rail's interval), the joint C on link A
    (angle g of C - P, length a) and the rail's reference joint R:
    RRP: v_P + omega_A a perp(e_g) = v_R + omega_R perp(C - R) + s' U; along N:
    omega_A = (N . (v_R - v_P) + omega_R (s + u . (a0 - r))) / (a cos(g - angle(U))) and
    s' = U . (v_C - v_R) + omega_R n . (a0 - r) (n = u turned +90 deg, in the rail's frame).
    RPR: k = sign (s + w . u) = sqrt(|C - Q|^2 - e^2) > 0, D = C - Q; omega_R = sign (N . v_D) / k and
    s' = U . v_D + sign e (N . v_D) / k. The block turns with its rail."""
    K = ang_lo.shape[0]
    e = lambda iv: (iv[0][:, None], iv[1][:, None])  # noqa: E731  (K,) -> (K, 1)
    if c[0] == "rrp":
        _, i, jp, jc, a, la, al_a, lr, jr, r_loc, a0, u, smin, smax, lb = c
    else:
        _, i, jq, jc, lr, q_loc, a0, u, smin, smax, lb = c
    au = math.atan2(u[1], u[0])
    f = (ang_lo[:, lr] + au, ang_hi[:, lr] + au)  # the axis direction U
    fixed = np.all(ang_lo[:, lr] == 0.0) and np.all(ang_hi[:, lr] == 0.0) and np.all(wlo[:, lr] == 0) \
        and np.all(whi[:, lr] == 0)
    if s_lo is None and not (c[0] == "rrp" and fixed):
        return np.zeros(K, bool), (np.zeros((K, wlo.shape[-1])), np.zeros((K, wlo.shape[-1])))
    if c[0] == "rrp":
        rvl, rvh = vlo[:, jr], vhi[:, jr]
        dl, dh = _sub(rvl, rvh, vlo[:, jp], vhi[:, jp])
        t1 = _dot_dir(f[0] + 0.5 * math.pi, f[1] + 0.5 * math.pi, dl, dh)  # N . (v_R - v_P)
        if fixed:
            num = t1
        else:
            lev = (s_lo + float(u @ (a0 - r_loc)), s_hi + float(u @ (a0 - r_loc)))
            t2 = _imul(wlo[:, lr], whi[:, lr], *e(lev))
            num = (t1[0] + t2[0], t1[1] + t2[1])
        g = (ang_lo[:, la] + al_a, ang_hi[:, la] + al_a)
        cg_lo, cg_hi = cos_range(g[0] - f[1], g[1] - f[0])
        bad = (cg_lo <= 0) & (cg_hi >= 0)
        den = (a * np.where(bad, 1.0, cg_lo), a * np.where(bad, 1.0, cg_hi))
        oa = _imul(*num, *e((1.0 / den[1], 1.0 / den[0])))
        wlo[:, la], whi[:, la] = oa
        cs, sn = cos_range(*g), sin_range(*g)
        px = _imul(*oa, *e((-a * sn[1], -a * sn[0])))
        py = _imul(*oa, *e((a * cs[0], a * cs[1])))
        vlo[:, jc, 0], vhi[:, jc, 0] = vlo[:, jp, 0] + px[0], vhi[:, jp, 0] + px[1]
        vlo[:, jc, 1], vhi[:, jc, 1] = vlo[:, jp, 1] + py[0], vhi[:, jp, 1] + py[1]
        rate = _dot_dir(*f, *_sub(vlo[:, jc], vhi[:, jc], rvl, rvh))
        if not fixed:
            en = float(u[0] * (a0 - r_loc)[1] - u[1] * (a0 - r_loc)[0])
            rate = (rate[0] + np.minimum(wlo[:, lr] * en, whi[:, lr] * en),
                    rate[1] + np.maximum(wlo[:, lr] * en, whi[:, lr] * en))
        wlo[:, lb], whi[:, lb] = wlo[:, lr], whi[:, lr]
        return ~bad, rate
    w = a0 - q_loc
    wu = float(w @ u)
    ee = float(u[0] * w[1] - u[1] * w[0])
    k_lo, k_hi = (sign * (s_lo + wu), sign * (s_hi + wu)) if sign > 0 else (sign * (s_hi + wu), sign * (s_lo + wu))
    bad = ~(k_lo > 0)
    inv = (1.0 / np.where(bad, 1.0, k_hi), 1.0 / np.where(bad, 1.0, k_lo))
    dl, dh = _sub(vlo[:, jc], vhi[:, jc], vlo[:, jq], vhi[:, jq])
    nv = _dot_dir(f[0] + 0.5 * math.pi, f[1] + 0.5 * math.pi, dl, dh)
    q = _imul(*nv, *e(inv))  # (N . v_D) / k
    om = q if sign > 0 else (-q[1], -q[0])
    wlo[:, lr], whi[:, lr] = om
    wlo[:, lb], whi[:, lb] = om
    uv = _dot_dir(*f, dl, dh)
    se = sign * ee
    rate = (uv[0] + np.minimum(se * q[0], se * q[1]), uv[1] + np.maximum(se * q[0], se * q[1]))
    return ~bad, rate
