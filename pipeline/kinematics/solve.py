"""Position solving: joint positions and link angles for given inputs and branch signs.

``solve`` runs the compiled steps of a :class:`~pipeline.kinematics.topology.Topology` (inputs set
link angles, dyads intersect two circles, rigid steps place the rest); ``place`` puts ground-frame
poses on the bed; ``link_angles`` recovers link frame angles from joint positions. The functions
take the :class:`~pipeline.kinematics.Linkage` ``lk`` whose methods they implement."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ..errors import KinematicsError
from .angles import wrap

__all__ = ["Solution", "as_theta", "solve", "place", "link_angles", "positions_dict", "pose_array"]


@dataclass(frozen=True)
class Solution:
    """Result of :meth:`Linkage.solve`. ``pos`` is NaN where ``ok`` is False.

    ``margin`` is the smallest ``|sin|`` of the dyads' transmission angles (1 with no dyad);
    ``dyad_margin`` per dyad; ``closure`` per dyad the normalised distance to a toggle
    ``min(d - |a-b|, a+b - d) / max(a, b)`` (negative: does not close; NaN: not reached);
    ``ang`` the links' frame angles."""

    pos: np.ndarray
    ok: np.ndarray
    margin: np.ndarray
    dyad_margin: np.ndarray
    closure: np.ndarray
    ang: np.ndarray
    slide: np.ndarray | None = None  # (K, n_dyads): a slide dyad's station s along its axis (NaN else)


def _rot(phi, v):
    """Rotate local vector(s) v (2,) by angles phi (K,) -> (K, 2)."""
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]], -1)


def as_theta(lk, theta):
    """Inputs as a (K, m) array (one pose (m,) or, with one input, (K,) accepted)."""
    th = np.asarray(theta, float)
    if th.ndim == 1 and lk.n_inputs != 1 and th.shape[0] == lk.n_inputs:
        th = th[None, :]
    if th.ndim == 1 and lk.n_inputs == 1:
        th = th[:, None]
    if th.ndim == 0 and lk.n_inputs == 1:
        th = th.reshape(1, 1)
    if th.ndim != 2 or th.shape[-1] != lk.n_inputs:
        raise KinematicsError(
            f"theta of shape {th.shape}: need (K, {lk.n_inputs}), the mechanism has "
            f"{lk.n_inputs} input(s)",
            [i.link for i in lk.inputs],
        )
    return th


def solve(lk, theta, branches=None) -> Solution:
    """Joint positions (K, J, 2) in the ground frame (order ``lk.joints``) for inputs
    theta (K, m) and dyad signs ``branches`` (n_dyads,) of +-1 (default all +1; "open" /
    "crossed" accepted for a four-bar). Rows where a dyad does not close (within eps) have
    ``ok`` False and NaN positions."""
    th = lk.as_theta(theta)
    br = lk.as_branches(branches)
    K = th.shape[0]
    J, NL, ND = len(lk.joints), len(lk.link_names), lk.n_dyads
    pos = np.full((K, J, 2), np.nan)
    ang = np.full((K, NL), np.nan)
    ang[:, lk.lidx[lk.ground]] = 0.0
    for j, xy in lk.shape[lk.ground].items():
        pos[:, lk.jidx[j]] = xy
    ok = np.ones(K, bool)
    dmargin = np.ones((K, ND))
    closure = np.full((K, ND), np.nan)
    slide = np.full((K, ND), np.nan)
    for c in lk.topology.compiled:
        if c[0] in ("rrp", "rpr"):
            ok &= _solve_slide(lk, c, br, pos, ang, dmargin, closure, slide)
        elif c[0] == "input":
            ang[:, c[1]] = th[:, c[2]]
        elif c[0] == "dyad":
            _, i, jp, jq, jc, a, b, la, lb, al_a, al_b = c
            P, Q = pos[:, jp], pos[:, jq]
            D = Q - P
            d = np.hypot(D[:, 0], D[:, 1])
            eps = np.maximum(lk.tol, 1e-12 * np.maximum(np.maximum(d, max(a, b)), 1.0))
            lo_d, hi_d = abs(a - b), a + b
            with np.errstate(invalid="ignore"):
                closes = (d >= lo_d - eps) & (d <= hi_d + eps) & (d > 0)
                closure[:, i] = np.minimum(d - lo_d, hi_d - d) / max(a, b)
            dd = np.where(closes, d, 1.0)
            u = D / dd[:, None]
            x = (a * a - b * b + dd * dd) / (2.0 * dd)
            h2 = np.maximum(a * a - x * x, 0.0)
            h = np.sqrt(h2)
            nrm = np.stack([-u[:, 1], u[:, 0]], -1)
            C = P + x[:, None] * u + (br[i] * h)[:, None] * nrm
            C[~closes] = np.nan
            pos[:, jc] = C
            with np.errstate(invalid="ignore"):
                dmargin[:, i] = np.where(closes, dd * h / (a * b), 0.0)
            CP, CQ = C - P, C - Q
            ang[:, la] = np.arctan2(CP[:, 1], CP[:, 0]) - al_a
            ang[:, lb] = np.arctan2(CQ[:, 1], CQ[:, 0]) - al_b
            ok &= closes
        else:
            _, l, targets = c
            phi = ang[:, l]
            for jt, srcs in targets:
                jb, v, _, _ = srcs[0]
                pos[:, jt] = pos[:, jb] + _rot(phi, v)
    pos[~ok] = np.nan
    for lb, lr in lk.topology.block_refs:
        ang[:, lb] = ang[:, lr]
    ang = wrap(ang)
    ang[~ok] = np.nan
    margin = dmargin.min(1) if ND else np.ones(K)
    return Solution(pos, ok, margin, dmargin, closure, ang, slide if lk.topology.prismatic else None)


def _solve_slide(lk, c, br, pos, ang, dmargin, closure, slide):
    """One RRP or RPR step (see :class:`~pipeline.kinematics.topology.Slide`), in place; returns ``ok``.

    RRP: the rail's axis in the ground frame A0 + s U; P - A0 = t U + h N (N = U turned +90 deg); the
    joint is C = A0 + s U with s = t + sign sqrt(a^2 - h^2) (closes when |h| <= a + eps).
    RPR: in the rail's frame, w = a0 - q = (w.u) u + e n; |C - Q| = d gives s = -w.u + sign
    sqrt(d^2 - e^2) (closes when d >= |e| - eps) and the rail's angle angle(C - Q) - angle(w + s u).
    Both also need s within the stroke (to eps): outside it the mechanism does not assemble.
    ``closure``: min(toggle distance, stroke distance) / scale; ``dmargin`` the transmission |cos|."""
    if c[0] == "rrp":
        _, i, jp, jc, a, la, al_a, lr, jr, r_loc, a0, u, smin, smax, lb = c
        phi = ang[:, lr]
        A0 = pos[:, jr] + _rot(phi, a0 - r_loc)
        U = _rot(phi, u)
        P = pos[:, jp]
        v = P - A0
        t = np.einsum("ki,ki->k", v, U)
        h = U[:, 0] * v[:, 1] - U[:, 1] * v[:, 0]
        ref = max(a, 1.0)
        eps = np.maximum(lk.tol, 1e-12 * np.maximum(np.abs(h), ref))
        with np.errstate(invalid="ignore"):
            k = np.sqrt(np.maximum(a * a - h * h, 0.0))
            s = t + br[i] * k
            tog = (a - np.abs(h)) / a
        C = A0 + s[:, None] * U
        D = C - P
        ang[:, la] = np.arctan2(D[:, 1], D[:, 0]) - al_a
        closes = np.abs(h) <= a + eps
        with np.errstate(invalid="ignore"):
            dmargin[:, i] = np.where(closes, k / a, 0.0)
    else:
        _, i, jq, jc, lr, q_loc, a0, u, smin, smax, lb = c
        w = a0 - q_loc
        wu = float(w @ u)
        e = float(u[0] * w[1] - u[1] * w[0])
        Q, C = pos[:, jq], pos[:, jc]
        D = C - Q
        d = np.hypot(D[:, 0], D[:, 1])
        ref = max(abs(e), 1.0)
        eps = np.maximum(lk.tol, 1e-12 * np.maximum(d, ref))
        with np.errstate(invalid="ignore"):
            k = np.sqrt(np.maximum(d * d - e * e, 0.0))
            s = -wu + br[i] * k
            tog = (d - abs(e)) / np.maximum(d, ref)
        loc = w + s[:, None] * u  # C - Q in the rail's frame
        ang[:, lr] = np.arctan2(D[:, 1], D[:, 0]) - np.arctan2(loc[:, 1], loc[:, 0])
        closes = d >= abs(e) - eps
        with np.errstate(invalid="ignore"):
            dmargin[:, i] = np.where(closes, k / np.maximum(d, 1e-300), 0.0)
    ang[:, lb] = ang[:, lr]
    with np.errstate(invalid="ignore"):
        closes &= (s >= smin - eps) & (s <= smax + eps)
        closure[:, i] = np.minimum(tog, np.minimum(s - smin, smax - s) / (smax - smin))
    C = np.where(closes[:, None], C, np.nan)
    pos[:, jc] = C
    slide[:, i] = np.where(closes, s, np.nan)
    return closes


def place(pos, psi, offset) -> np.ndarray:
    """Rotate ground-frame positions (K, J, 2) by psi (K,) about the origin, then translate."""
    pos = np.asarray(pos, float)
    psi = np.broadcast_to(np.asarray(psi, float), pos.shape[:1])
    off = np.broadcast_to(np.asarray(offset, float), pos.shape[:1] + (2,))
    c, s = np.cos(psi)[:, None], np.sin(psi)[:, None]
    x, y = pos[..., 0], pos[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], -1) + off[:, None, :]


def link_angles(lk, pos) -> np.ndarray:
    """Frame angle (K, n_links) of each link, wrapped to [-pi, pi): angle of p[j1] - p[j0]
    minus that of the shape (first two joints); 0 for a one-joint ground."""
    pos = np.asarray(pos, float)
    out = np.zeros(pos.shape[:1] + (len(lk.link_names),))
    for i, ref in enumerate(lk.topology.angle_refs):
        if ref is None:
            continue
        j0, j1, a0 = ref
        v = pos[:, j1] - pos[:, j0]
        out[:, i] = np.arctan2(v[:, 1], v[:, 0]) - a0
    for lb, lr in lk.topology.block_refs:
        out[:, lb] = out[:, lr]
    return wrap(out)


def positions_dict(lk, pos_row) -> dict:
    """One pose (J, 2) -> {joint: (x, y)}."""
    return {j: (float(pos_row[i, 0]), float(pos_row[i, 1])) for i, j in enumerate(lk.joints)}


def pose_array(lk, pose: Mapping[str, Sequence[float]]) -> np.ndarray:
    """{joint: (x, y)} -> (1, J, 2) (every joint required)."""
    missing = [j for j in lk.joints if j not in pose]
    if missing:
        raise KinematicsError(f"pose lacks joints {', '.join(missing)}", [])
    return np.array([[pose[j] for j in lk.joints]], float)

