"""Practical constraints of a build pose (paper eq. 7 and the 'practical considerations').

Each constraint is evaluated two ways, both vectorized:

* at points (actual poses): a value and a limit, for reports and for the incumbent of the optimizer;
* over boxes of pose variables: conservative intervals that classify a box as surely feasible, surely
  infeasible, or undecided (the branch-and-bound prunes the surely infeasible ones).

Link angle at a joint: the unsigned angle between two links meeting there, 0 folded, 180 stretched. For a
link with three or more joints every direction from the joint to another joint of that link counts.
Angles are radians here; the spec gives degrees.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .clearance import hull_sd

__all__ = [
    "AngleTerm",
    "ConstraintSet",
    "unsigned_angle",
    "unsigned_angle_interval",
    "box_distance_interval",
]

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class AngleTerm:
    """One link angle at a joint: direction of ``link_a`` towards ``to_a`` vs ``link_b`` towards ``to_b``.

    ``off_a``/``off_b`` are the directions in the links' local frames, so the absolute direction is the
    link's frame angle plus the offset.
    """

    joint: str
    link_a: str
    to_a: str
    off_a: float
    link_b: str
    to_b: str
    off_b: float

    @property
    def label(self) -> str:
        return f"{self.joint}:{self.link_a}/{self.link_b}"


def unsigned_angle(delta: np.ndarray) -> np.ndarray:
    """|wrap(delta)| in [0, pi]."""
    return np.abs((np.asarray(delta) + np.pi) % TWO_PI - np.pi)


def unsigned_angle_interval(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact range of ``unsigned_angle`` over [lo, hi] (a triangle wave: extremes at the ends,
    0 at multiples of 2 pi, pi at odd multiples of pi)."""
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    f_lo, f_hi = unsigned_angle(lo), unsigned_angle(hi)
    vmin = np.minimum(f_lo, f_hi)
    vmax = np.maximum(f_lo, f_hi)
    # contains a multiple of 2 pi -> 0 ; contains an odd multiple of pi -> pi
    k0 = np.ceil(lo / TWO_PI)
    has_zero = k0 * TWO_PI <= hi
    k1 = np.ceil((lo - np.pi) / TWO_PI)
    has_pi = k1 * TWO_PI + np.pi <= hi
    vmin = np.where(has_zero, 0.0, vmin)
    vmax = np.where(has_pi, np.pi, vmax)
    wide = (hi - lo) >= TWO_PI
    vmin = np.where(wide, 0.0, vmin)
    vmax = np.where(wide, np.pi, vmax)
    return vmin, vmax


def box_distance_interval(alo, ahi, blo, bhi) -> tuple[np.ndarray, np.ndarray]:
    """Exact min and max of |a - b| for a, b in axis-aligned boxes (arrays (..., 2))."""
    dlo = np.asarray(alo) - np.asarray(bhi)
    dhi = np.asarray(ahi) - np.asarray(blo)
    near = np.where(dlo > 0, dlo, np.where(dhi < 0, -dhi, 0.0))
    far = np.maximum(np.abs(dlo), np.abs(dhi))
    return np.hypot(near[..., 0], near[..., 1]), np.hypot(far[..., 0], far[..., 1])


class ConstraintSet:
    """The spec's constraints compiled against a joint order and link list.

    Parameters
    ----------
    joints: joint names in the kinematics' order.
    links: ``{link: {joint: (x, y)}}`` local shapes.
    min_angle, max_angle: link angle limits in radians.
    spacing: minimum distance between any two joints (mm).
    bed: (X, Y) in mm; ``margin`` how far inside the edges every joint must be (mm).
    """

    def __init__(self, joints, links, *, min_angle, max_angle, spacing, bed, margin, same_layer=()):
        self.joints = list(joints)
        self.index = {j: k for k, j in enumerate(self.joints)}
        self.link_names = list(links)
        self.min_angle = float(min_angle)
        self.max_angle = float(max_angle)
        self.spacing = float(spacing)
        self.bed = (float(bed[0]), float(bed[1]))
        self.margin = float(margin)
        terms: list[AngleTerm] = []
        for j in self.joints:
            at = [name for name in self.link_names if j in links[name]]
            for ia in range(len(at)):
                for ib in range(ia + 1, len(at)):
                    a, b = at[ia], at[ib]
                    for ta in links[a]:
                        if ta == j:
                            continue
                        for tb in links[b]:
                            if tb == j:
                                continue
                            terms.append(AngleTerm(j, a, ta, _dir(links[a], j, ta), b, tb, _dir(links[b], j, tb)))
        self.angle_terms = terms
        self._ta = np.array([self.link_names.index(t.link_a) for t in terms], int)
        self._tb = np.array([self.link_names.index(t.link_b) for t in terms], int)
        self._oa = np.array([t.off_a for t in terms], float)
        self._ob = np.array([t.off_b for t in terms], float)
        n = len(self.joints)
        self._pi, self._pj = np.triu_indices(n, 1)
        self.active_angles = bool(terms) and (self.min_angle > 0.0 or self.max_angle < np.pi)
        # links that share a layer must not cross or come within the clearance (paper's non-crossing
        # rule): (label, joint indices of a, outline radii of a, of b, radii of b, clearance)
        self.same_layer = []
        for a, b, ra, rb, clear in same_layer:
            ja = np.array([self.index[j] for j in links[a]], int)
            jb = np.array([self.index[j] for j in links[b]], int)
            self.same_layer.append((f"{a}/{b}", ja, np.full(len(ja), float(ra)), jb, np.full(len(jb), float(rb)), float(clear)))

    # ---------------------------------------------------------------- points
    def link_angle_values(self, link_angles: np.ndarray) -> np.ndarray:
        """(K, n_terms) unsigned link angles (radians) from the links' frame angles (K, n_links)."""
        if not self.angle_terms:
            return np.zeros((link_angles.shape[0], 0))
        da = link_angles[:, self._ta] + self._oa
        db = link_angles[:, self._tb] + self._ob
        return unsigned_angle(da - db)

    def evaluate(self, pos_bed: np.ndarray, link_angles: np.ndarray, uniform_field: bool) -> dict:
        """Values of every constraint at K poses: a dict name -> (value (K,), limit, sense, satisfied (K,)).

        ``pos_bed`` (K, J, 2) in bed coordinates (for a uniform field the bed test uses the extent, the
        mechanism being centred afterwards).
        """
        out: dict = {}
        if self.angle_terms:
            ang = self.link_angle_values(link_angles)
            vmin = ang.min(axis=1)
            vmax = ang.max(axis=1)
            out["min_link_angle"] = (np.degrees(vmin), np.degrees(self.min_angle), ">=", vmin >= self.min_angle - 1e-12)
            out["max_link_angle"] = (np.degrees(vmax), np.degrees(self.max_angle), "<=", vmax <= self.max_angle + 1e-12)
        if len(self._pi):
            d = np.linalg.norm(pos_bed[:, self._pi] - pos_bed[:, self._pj], axis=2).min(axis=1)
            out["min_joint_spacing"] = (d, self.spacing, ">=", d >= self.spacing - 1e-12)
        if self.same_layer:
            slack = np.full(pos_bed.shape[0], np.inf)
            for label, ja, ra, jb, rb, clear in self.same_layer:
                slack = np.minimum(slack, hull_sd(pos_bed[:, ja], ra, pos_bed[:, jb], rb) - clear)
            out["layer_non_crossing"] = (slack, 0.0, ">=", slack >= -1e-12)
        X, Y = self.bed
        m = self.margin
        if uniform_field:
            # the joints' bounding box is centred on the bed afterwards: its distance to the edges
            ext = pos_bed.max(axis=1) - pos_bed.min(axis=1)
            edge = np.minimum(0.5 * (X - ext[:, 0]), 0.5 * (Y - ext[:, 1]))
        else:
            lo = pos_bed.min(axis=1)
            hi = pos_bed.max(axis=1)
            edge = np.minimum.reduce([lo[:, 0], lo[:, 1], X - hi[:, 0], Y - hi[:, 1]])
        out["bed_margin"] = (edge, m, ">=", edge >= m - 1e-9)
        return out

    def feasible(self, pos_bed, link_angles, uniform_field) -> np.ndarray:
        ev = self.evaluate(pos_bed, link_angles, uniform_field)
        ok = np.ones(pos_bed.shape[0], bool)
        for v in ev.values():
            ok &= v[3]
        return ok

    # ---------------------------------------------------------------- boxes
    def classify(self, ang_lo, ang_hi, loc_lo, loc_hi, bed_lo, bed_hi, uniform_field, centre=None, diff=None):
        """Classify B boxes: returns (infeasible (B,), feasible (B,)) boolean arrays.

        ``ang_lo/hi`` (B, n_links) local frame-angle intervals; ``loc_lo/hi`` (B, J, 2) joint boxes in the
        ground frame (rotation-invariant quantities use these); ``bed_lo/hi`` (B, J, 2) joint boxes after
        rotation (uniform field: about the origin; with a field: in bed coordinates). ``diff``: (lo, hi)
        (B, n_terms) enclosures of the angle terms' differences (``angle_terms``, offsets included) to use
        instead of the difference of the link-angle intervals (see :meth:`Problem.box_frame`).
        """
        B = ang_lo.shape[0]
        bad = np.zeros(B, bool)
        good = np.ones(B, bool)
        if self.active_angles:
            if diff is not None:
                lo, hi = diff
            else:
                lo = ang_lo[:, self._ta] + self._oa - (ang_hi[:, self._tb] + self._ob)
                hi = ang_hi[:, self._ta] + self._oa - (ang_lo[:, self._tb] + self._ob)
            vmin, vmax = unsigned_angle_interval(lo, hi)
            bad |= np.any(vmax < self.min_angle - 1e-12, axis=1) | np.any(vmin > self.max_angle + 1e-12, axis=1)
            good &= np.all(vmin >= self.min_angle, axis=1) & np.all(vmax <= self.max_angle, axis=1)
        if len(self._pi) and self.spacing > 0:
            dmin, dmax = box_distance_interval(loc_lo[:, self._pi], loc_hi[:, self._pi], loc_lo[:, self._pj], loc_hi[:, self._pj])
            bad |= np.any(dmax < self.spacing - 1e-12, axis=1)
            good &= np.all(dmin >= self.spacing, axis=1)
        for label, ja, ra, jb, rb, clear in self.same_layer:
            # surely clear when the joint boxes' hulls, grown by the outline radii, stay apart
            dmin, _ = box_distance_interval(loc_lo[:, ja].min(1), loc_hi[:, ja].max(1), loc_lo[:, jb].min(1), loc_hi[:, jb].max(1))
            good &= dmin >= ra.max() + rb.max() + clear
            if centre is not None:
                # surely violated when even the most favourable motion inside the box cannot open the
                # gap: the outline distance is 1-Lipschitz in each outline's largest joint displacement
                cpos, cok = centre
                far = np.maximum(np.abs(loc_hi - cpos), np.abs(cpos - loc_lo))
                disp = np.hypot(far[..., 0], far[..., 1])
                ub = hull_sd(np.nan_to_num(cpos[:, ja]), ra, np.nan_to_num(cpos[:, jb]), rb) + disp[:, ja].max(1) + disp[:, jb].max(1)
                bad |= cok & (ub < clear - 1e-12)
        X, Y = self.bed
        m = self.margin
        if uniform_field:
            ext_hi = bed_hi.max(axis=1) - bed_lo.min(axis=1)
            ext_lo = np.maximum(bed_lo.max(axis=1) - bed_hi.min(axis=1), 0.0)
            lim = np.array([X - 2 * m, Y - 2 * m])
            bad |= np.any(ext_lo > lim + 1e-9, axis=1)
            good &= np.all(ext_hi <= lim, axis=1)
        else:
            lo_ok = np.array([m, m])
            hi_ok = np.array([X - m, Y - m])
            bad |= np.any(bed_hi < lo_ok - 1e-9, axis=(1, 2)) | np.any(bed_lo > hi_ok + 1e-9, axis=(1, 2))
            good &= np.all(bed_lo >= lo_ok, axis=(1, 2)) & np.all(bed_hi <= hi_ok, axis=(1, 2))
        return bad, good & ~bad


def _dir(shape, frm, to) -> float:
    a = np.asarray(shape[frm], float)
    b = np.asarray(shape[to], float)
    return float(np.arctan2(b[1] - a[1], b[0] - a[0]))
