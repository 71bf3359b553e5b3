"""Kinematic model of the checks: the linkage seen from the build pose, and bodies moving with links.

:class:`_Kin` fits the ground link to the build pose, reads the build's inputs and dyad signs and
checks that the solver reproduces the pose; :func:`_movers` / :func:`_place` move a body rigidly
with its link (pins and caps with their owner link, an insert with the link of its pocket)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from .. import clearance as cl
from ..errors import CheckError
from ..parts import axis_key, rigid_fit
from .bodies import Body

__all__: list[str] = []  # package-internal: used by .circuits, .swept and .motion_layers


class _Kin:
    """The linkage seen from the build pose, in the ground frame."""

    def __init__(self, linkage: Any, pose_bed: Mapping[str, Sequence[float]], input_link: str | None = None):
        self.L = linkage
        if linkage.n_inputs < 1:
            raise CheckError(f"the mechanism has no input (mobility {linkage.mobility}): nothing moves",
                             linkage.n_inputs)
        names = [i.link for i in linkage.inputs]
        if input_link is not None and input_link not in names:
            raise CheckError(f"motion.input {input_link} is not an input of the linkage "
                             f"({', '.join(names)})", input_link)
        self.k = names.index(input_link) if input_link is not None else 0
        g = linkage.ground
        gj = list(linkage.shape[g])
        loc = [linkage.shape[g][j] for j in gj]
        bed = [pose_bed[j] for j in gj]
        for j, pj in (getattr(linkage, "prismatic", None) or {}).items():
            if pj.rail == g and axis_key(j) in pose_bed:  # a ground rail fixes the ground's rotation
                loc.extend(pj.axis)
                bed.extend(pose_bed[axis_key(j)])
        self.R, self.t = rigid_fit(np.array(loc, float), np.array(bed, float))
        bed = np.array([pose_bed[j] for j in linkage.joints], float)
        self.pos_b = (bed - self.t) @ self.R  # ground frame
        ang = linkage.link_angles(self.pos_b[None])[0]
        self.theta_vec = np.array([ang[linkage.lidx[i.link]] for i in linkage.inputs], float)
        self.theta_b = float(self.theta_vec[self.k])  # the swept input; the others are held
        self.signs_b = linkage.branch_of(self.pos_b[None])[0]
        self.ref = {l: linkage.jidx[next(iter(linkage.shape[l]))] for l in linkage.link_names}
        self.link_joints = {l: [linkage.jidx[j] for j in linkage.shape[l]] for l in linkage.link_names}

    def check_pose(self, scale: float) -> float:
        """Residual of the solver at the build input and signs against the pose (mm)."""
        if np.any(self.signs_b == 0):
            i = int(np.argmax(self.signs_b == 0))
            d = self.L.dyads[i]
            raise CheckError(f"build pose is at a toggle of the dyad at joint {d.joint} "
                             f"(links {d.link_a}, {d.link_b}): a branch point", [d.link_a, d.link_b])
        sol = self.L.solve(self.full([self.theta_b]), self.signs_b)
        if not sol.ok[0]:
            raise CheckError("build pose does not assemble on its own branch", None)
        res = float(np.abs(sol.pos[0] - self.pos_b).max())
        if res > 1e-6 * scale:
            raise CheckError(f"build pose is not a configuration of the linkage (error {res:.3g} mm)",
                             res)
        return res

    def full(self, t) -> np.ndarray:
        """Inputs (K, m): the swept one at ``t`` (K,), the others held at the build pose."""
        t = np.atleast_1d(np.asarray(t, float))
        th = np.repeat(self.theta_vec[None], len(t), 0)
        th[:, self.k] = t
        return th

    def to_ground(self, bodies: Sequence[Body]) -> list[Body]:
        return [b.moved(self.R.T, -self.R.T @ self.t) for b in bodies]


@dataclass
class _Mover:
    """Precomputed data of one body for the sweep."""

    body: Body
    li: int  # link index in the linkage
    ref: int  # reference joint index
    rad: dict  # joint index -> radius of the body's centres about it (build pose)


def _movers(kin: _Kin, bodies: Sequence[Body]) -> list[_Mover]:
    out = []
    for b in bodies:
        if b.link is None:
            raise CheckError(f"part {b.part} belongs to no link (an insert without a pocket contact)",
                             b.part)
        li = kin.L.lidx[b.link]
        rad = {j: cl.set_radius(b.centres, kin.pos_b[j]) for j in kin.link_joints[b.link]}
        out.append(_Mover(b, li, kin.ref[b.link], rad))
    return out


def _place(kin: _Kin, mv: _Mover, pos: np.ndarray, dang: np.ndarray):
    """Centres (K,n,2) and holes [(K,2), r] of a body at configurations (pos (K,J,2), dang (K,NL))."""
    piv = kin.pos_b[mv.ref]
    tgt = pos[:, mv.ref]
    c = cl.rigid(mv.body.shape.centers, dang[:, mv.li], piv, tgt)
    holes = [(cl.rigid(np.asarray(hc)[None], dang[:, mv.li], piv, tgt)[:, 0], hr)
             for hc, hr in mv.body.holes]
    return c, holes

