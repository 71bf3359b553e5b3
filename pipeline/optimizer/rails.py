"""The variability of prismatic joints in the objective: rails placed as lines (see README, Design).

A prismatic joint's rail is the segment between its axis points E0, E1 on the rail link, each placed
by the machine within the joint's tolerance region. Its variability is the sum, over the rail link's
revolute joints J and the slider's joint C, of h_max - h_min: the range of the signed distance from
the placed joint to the placed line (:func:`pipeline.lines.offset_range`, exact for polygonal regions).
These offsets are the kinematic dimensions a line adds to its link (a slider-crank's eccentricity is
the offset of the crank pivot minus that of the slider's pin); the line's direction error relative to
the rail link's joints is in them too (two joints' offsets fix it), and is reported on its own.

The terms belong to the rail link's variability. Over a box of pose variables each term is bounded
to first order: it depends only on the rail's angle on the bed and, for C, on its station s along the
axis, with certified Lipschitz constants (:class:`LineTerm`), and to second order in the rail's angle
like the pairs (:func:`line_witness_terms`)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import KinematicsError, SpecError
from ..lines import boundary_vertices, direction_range, offset_gradients, offset_range, offset_witnesses, polygon_vertices
from .bounds import EPS, ROUND_FACTOR, TWO_PI

__all__ = ["LineTerm", "line_terms", "line_values", "line_box_bounds", "line_witness_terms", "prismatic_json"]


@dataclass
class LineTerm:
    """The offset of joint ``joint`` (index ``jj``) from prismatic joint ``pj``'s rail (link index ``li``).

    ``slider``: the joint is the slider's (its station varies, dyad ``dyad``), else a joint of the rail.
    ``jr``/``r_loc``: the rail's reference joint and its local coordinates; ``a0, a1``: the axis points
    in the rail's frame. ``lip``: Lipschitz constant of h_max - h_min in the rail's angle on the bed,
    2 (rho_J + rho_E (G0 + G1)) with G0 = (|J - E1| + rho_J + rho_E) / (L - 2 rho_E) (and G1 likewise):
    the regions turn by the angle relative to the link, moving each placed point by at most rho times it,
    and h is 1-Lipschitz in J' and G-Lipschitz in E0', E1'. ``lip_s``: in the station, 2 * 2 rho_E / L
    (the placed line's direction is within asin(2 rho_E / L) of the axis). ``K``: a bound of the second
    derivative in the rail's angle of a witness difference h(X + m) - h(X + m') (fixed placements m, m'):
    2 [(rho_J + rho_E) + 2 rho_E R / Lm + 4 rho_E (rho_J + rho_E) / Lm + 12 rho_E^2 R / Lm^2], with
    Lm = L - 2 rho_E and R = |J - E0| + rho_J + rho_E: the points turn on circles of radius rho relative
    to the link; |dh/dr| = 1, |dh/dd| <= |r| / |d| (r = J' - E0', d = E1' - E0'), |d2h/dr dd| <= 1 / |d|,
    |d2h/dd2| <= 3 |r| / |d|^2 (the unit vector's second derivative), d2h/dr2 = 0."""

    pj: object
    joint: str
    jj: int
    li: int
    slider: bool
    dyad: int
    jr: int
    r_loc: np.ndarray
    a0: np.ndarray
    a1: np.ndarray
    VJ: np.ndarray
    VE: np.ndarray
    lip: float
    lip_s: float
    round: float
    K: float = 0.0
    lip_k: float = 0.0  # the change of a witness pair's station slope per radian: 4 rho_E / (L - 2 rho_E)
    BE: np.ndarray | None = None  # the end regions' boundary vertices (a crossing line's point)


def line_terms(P) -> list:
    """Every prismatic joint's offset terms; refuses (SpecError naming the stroke) a rail shorter than
    twice its regions' size (the placed line's direction would be unbounded)."""
    mech, lk = P.mech, P.lk
    out = []
    for name, pj in getattr(mech, "prismatic", {}).items():
        rail = pj.rail
        li = P.links.index(rail)
        js = list(mech.links[rail].joints)
        shp = mech.links[rail].shape
        a0, a1 = (np.asarray(p, float) for p in pj.axis)
        L = float(np.hypot(*(a1 - a0)))
        VE = polygon_vertices(mech.regions[name])
        rhoE = float(mech.regions[name].circumradius)
        if L <= 4.0 * rhoE:
            raise SpecError(getattr(mech, "source", mech.name), f"joints.{name}.axis",
                            f"the rail is {L:.6g} mm long, not more than four times its region's size "
                            f"{rhoE:.3g} mm: its direction is not defined by its placed ends", obj=mech)
        dy = next(i for i, d in enumerate(lk.dyads) if d.joint == name)
        for j in js + [name]:
            rhoJ = float(mech.regions[j].circumradius)
            if j == name:
                far0 = far1 = L
            else:
                q = np.asarray(shp[j], float)
                far0, far1 = float(np.hypot(*(q - a0))), float(np.hypot(*(q - a1)))
            G0 = (far1 + rhoJ + rhoE) / (L - 2 * rhoE)
            G1 = (far0 + rhoJ + rhoE) / (L - 2 * rhoE)
            Lm, Rr = L - 2 * rhoE, far0 + rhoJ + rhoE
            K = 2.0 * ((rhoJ + rhoE) + 2 * rhoE * Rr / Lm + 4 * rhoE * (rhoJ + rhoE) / Lm + 12 * rhoE ** 2 * Rr / Lm ** 2)
            out.append(LineTerm(pj, j, P.jindex[j], li, j == name, dy, P.jindex[js[0]],
                                np.asarray(shp[js[0]], float), a0, a1, polygon_vertices(mech.regions[j]), VE,
                                2.0 * (rhoJ + rhoE * (G0 + G1)), 4.0 * rhoE / L,
                                ROUND_FACTOR * EPS * (L + far0 + far1 + rhoJ + 2 * rhoE + max(P.bed)),
                                K, 4.0 * rhoE / Lm, boundary_vertices(mech.regions[name])))
    return out


def _rot(th, v):
    c, s = np.cos(th), np.sin(th)
    return np.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]], -1)


def rail_angle(P, t: LineTerm, pos, psi):
    """The rail's angle on the bed (K,): psi for the ground, else from the rail's joints."""
    if P.links[t.li] == P.mech.ground:
        if psi is None:
            raise KinematicsError(f"the offsets from the rail of {t.pj.joint} on the ground need the bed "
                                  "rotation psi (the ground's one joint does not give it)", [t.pj.rail])
        return np.broadcast_to(np.asarray(psi, float), pos.shape[:1])
    return P.lk.link_angles(pos)[:, P.lk.lidx[P.links[t.li]]]


def _ends(t: LineTerm, pos, th):
    R = pos[:, t.jr]
    return R + _rot(th, t.a0 - t.r_loc), R + _rot(th, t.a1 - t.r_loc)


def line_values(P, pos, psi=None):
    """Per term (h_min, h_max) (K,) each, and their variabilities summed per link (K, n_links), at bed
    positions (K, J, 2) (``psi``: the bed rotation, needed for a rail on the ground)."""
    per_link = np.zeros((pos.shape[0], len(P.links)))
    detail = []
    for t in P.line_terms:
        E0, E1 = _ends(t, pos, rail_angle(P, t, pos, psi))
        hmin, hmax = offset_range(pos[:, t.jj], E0, E1, t.VJ, t.VE, t.VE)
        per_link[:, t.li] += hmax - hmin
        detail.append((hmin, hmax))
    return per_link, detail


def line_box_bounds(P, lo, hi, cpos, cok, a_c, iv):
    """First-order lower bounds (B, n_links) of the terms over boxes, from the centre configurations
    (ground-frame positions ``cpos``, closing where ``cok``, link angles ``a_c``) and the interval
    solution ``iv`` (the rail's angle interval, the slider's station interval)."""
    B = lo.shape[0]
    out = np.zeros((B, len(P.links)))
    if not P.line_terms:
        return out
    cq = 0.5 * (lo + hi)
    pb = P.lk.place(cpos, cq[:, 0], np.zeros((B, 2)))
    for t in P.line_terms:
        rl = P.lk.lidx[P.links[t.li]]
        th_c = cq[:, 0] + a_c[:, rl]
        a_lo = lo[:, 0] + iv.ang_lo[:, rl]
        a_hi = hi[:, 0] + iv.ang_hi[:, rl]
        mid = 0.5 * (a_lo + a_hi)
        th_c = th_c + TWO_PI * np.round((mid - th_c) / TWO_PI)
        h = np.maximum(a_hi - th_c, th_c - a_lo)
        E0, E1 = _ends(t, pb, th_c)
        hmin, hmax = offset_range(pb[:, t.jj], E0, E1, t.VJ, t.VE, t.VE)
        lb = hmax - hmin - t.lip * h - t.round
        if t.slider:
            # the station at the centre, and how far it moves over the box
            d = pb[:, t.jj] - E0
            s_c = np.hypot(d[:, 0], d[:, 1])
            ds = np.maximum(iv.slide_hi[:, t.dyad] - s_c, s_c - iv.slide_lo[:, t.dyad])
            lb = lb - t.lip_s * np.where(np.isfinite(ds), ds, np.inf)
        lb = np.where(cok & (h < math.pi), np.maximum(lb, 0.0), 0.0)
        out[:, t.li] += lb
    return out


def line_witness_terms(P, c, pos, a_c, ang_lo, ang_hi, lo, hi, slides, rates, Fl, Sl, Ql, Rl, Xl):
    """Add the rail offsets to :func:`.second_order.second_order`'s per-link values, slopes, curvature
    terms and rounding budgets (in place), as the pairs do: at each box centre (``c``, ground-frame
    positions ``pos``, link angles ``a_c``) the placements realising h_max and h_min
    (:func:`pipeline.lines.offset_witnesses`) give w = h(X + m_max) - h(X + m_min) <= the term's
    variability everywhere, equal at the centre; its slope in the rail's angle is the gradient of h
    against the nominal points' rotation, |w''| <= ``K``. The slider's station s moves J along the axis,
    and w is affine in it: w(a, s) = w(a, s_c) + k(a) (s - s_c), k(a) = (n'_max - n'_min) . u, whose
    change with the rail's angle a is at most ``lip_k`` = 4 rho_E / Lm per radian (each witness's placed
    line turns relative to the axis at most 2 rho_E / Lm times as fast as the rail). So w >= [the
    rail-angle terms] + k_c (s - s_c) - ``lip_k`` |a - a_c| |s - s_c|, and s - s_c lies in the station's
    rate enclosure ``rates`` times the inputs' steps (mean value theorem): k_c times it goes to ``Xl``
    (slope intervals per link and input). Without rates it is bounded by ``lip_s`` |s - s_c|."""
    n = len(c)
    pb = P.lk.place(pos, c[:, 0], np.zeros((n, 2)))
    for t in P.line_terms:
        rl = P.lk.lidx[P.links[t.li]]
        E0, E1 = _ends(t, pb, c[:, 0] + a_c[:, rl])
        J = pb[:, t.jj]
        wmax, wmin = offset_witnesses(J, E0, E1, t.VJ, t.VE, t.VE, t.BE, t.BE)
        hx, gx = offset_gradients(wmax)
        hn, gn = offset_gradients(wmin)
        X = np.stack([J, E0, E1], 1)
        perp = np.stack([-X[..., 1], X[..., 0]], -1)
        slope = np.einsum("kpj,kpj->k", gx - gn, perp)
        val = hx - hn
        mid = 0.5 * (ang_lo[:, rl] + ang_hi[:, rl])
        ac = a_c[:, rl] + TWO_PI * np.round((mid - a_c[:, rl]) / TWO_PI)
        dmax = np.maximum(ang_hi[:, rl] - ac, ac - ang_lo[:, rl]) + 0.5 * (hi[:, 0] - lo[:, 0])
        if t.slider:
            d = J - E0
            s_c = np.hypot(d[:, 0], d[:, 1])
            ds = np.maximum(slides[1][:, t.dyad] - s_c, s_c - slides[0][:, t.dyad])
            ds = np.where(np.isfinite(ds), np.maximum(ds, 0.0), np.inf)
            if rates is None:
                val = val - t.lip_s * ds
            else:
                U = (E1 - E0) / np.hypot(*(E1 - E0).T)[:, None]
                kc = np.einsum("kj,kj->k", gx[:, 0] - gn[:, 0], U)
                val = val - t.lip_k * dmax * ds
                r_lo, r_hi = rates[0][:, t.dyad], rates[1][:, t.dyad]
                kk = kc[:, None]
                Xl[0][:, t.li] += np.where(kk >= 0, kk * r_lo, kk * r_hi)
                Xl[1][:, t.li] += np.where(kk >= 0, kk * r_hi, kk * r_lo)
        Fl[:, t.li] += val
        Sl[:, t.li] += slope
        Ql[:, t.li] += 0.5 * t.K * dmax ** 2
        Rl[t.li] += t.round


def prismatic_json(P, positions, psi) -> dict:
    """The ``prismatic`` section of the pose JSON: per prismatic joint its rail, each offset's nominal
    value, h_min, h_max and variability, the total, and the placed line's direction range (degrees)."""
    pos = np.array([[positions[j] for j in P.joints]], float)
    _, detail = line_values(P, pos, psi)
    out: dict = {}
    for t, (hmin, hmax) in zip(P.line_terms, detail):
        name = t.pj.joint
        E0, E1 = _ends(t, pos, rail_angle(P, t, pos, psi))
        e = out.setdefault(name, {"rail": t.pj.rail, "block": t.pj.block, "offsets": {}, "variability": 0.0})
        d = E1 - E0
        r = pos[:, t.jj] - E0
        nominal = float((d[0, 0] * r[0, 1] - d[0, 1] * r[0, 0]) / np.hypot(*d[0]))
        e["offsets"][t.joint] = {"nominal": nominal, "h_min": float(hmin[0]), "h_max": float(hmax[0]),
                                 "variability": float(hmax[0] - hmin[0])}
        e["variability"] += float(hmax[0] - hmin[0])
        if "direction_deg" not in e:
            a, b = direction_range(E0, E1, t.VE, t.VE)
            e["direction_deg"] = [float(np.degrees(a[0])), float(np.degrees(b[0]))]
    return out
