"""Link floors: a proved lower bound of a ``max`` objective from one link alone, under a field.

Why. In a minimax pose the optimum sits either where two links' variabilities tie, or at one link's own
minimum with the others below it. In the second case the other pose variables are free wherever the
other links stay below: under a field the optimum is a continuum (random field four-bar 22, radial: the
ground link's two circular regions give it the same variability wherever joint D sits on the field's
centre, so every rotation is optimal, with a range of inputs), and a box search must cover all of it
with boxes whose bound is within the gap: 230,000 boxes, still 1.5e-5 short after 30 s.

The bound. Let ``P_l`` be the problem of link l alone: its joints and regions, the same field, bed and
bed margin, no other constraint (a single link has no link angle to limit; its joints are its length
apart), placed anywhere on the bed. In every feasible pose of the mechanism, link l's placement is a
feasible placement of ``P_l`` and its variability is the same function of it (same regions, same
scales at the same joint positions). So ``min P_l``, and any proved lower bound ``F_l`` of it, bounds
link l's variability at every feasible pose, and ``max_l F_l`` bounds the max over the links at every
feasible pose: each box's lower bound may be raised to it. When the optimum is link l's own minimum,
``F_l`` from ``P_l``'s certified search (to a quarter of the gap) closes the gap at once, continuum or
not; otherwise it is a valid, weaker bound and changes nothing.

:func:`floor_problems` builds the ``P_l``; the search (:func:`.search._search`) runs them as searches of
their own on the same worker pool when a search has not closed its gap after a few rounds, for the link
that is the largest at the incumbent (the candidate for a link's own minimum), and abandons one as soon
as its incumbent is below the main search's lower bound (then ``min P_l`` is too, and its floor can never
reach the optimum). Speed only: a floor only raises bounds that are already valid.
"""
from __future__ import annotations

import numpy as np

from ..mechanism import Objective
from .problem import Problem

__all__ = ["floor_problems", "largest_link"]


def floor_problems(P: Problem) -> dict:
    """{link: Problem of that link alone} (module doc) for the links of a ``max`` objective under a
    non-uniform field with two or more joints; empty where the floors do not apply (a sum, where one
    link's minimum bounds little; a uniform field, whose per-link tables are already exact
    (:class:`.link_table.LinkTable`); prismatic joints, whose rails add terms of several links; a single
    link, which is its own floor). The problems keep the main problem's bed margin and a quarter of its gap
    (a floor must come within the gap of the optimum); like the main problem they are maxima, whose
    search units are mm (``wscale`` 1)."""
    from ..kinematics import Linkage

    mech = P.mech
    if P.kind != "max" or P.uniform or P.m == 0 or getattr(mech, "prismatic", None):
        return {}
    out = {}
    for name, link in mech.links.items():
        js = list(link.joints)
        if len(js) < 2:
            continue
        sub = mech.model_copy(update=dict(
            name=f"{mech.name}:{name}", links={name: link}, joint_names=js, ground=name,
            regions={j: mech.regions[j] for j in js}, objective=Objective(kind="max", weights={name: 1.0}),
            branch=None, motion=None, prismatic={}, accuracy=None, drawn_pose=None))
        out[name] = Problem(sub, Linkage.from_mechanism(sub), margin=P.margin, gap=0.25 * P.gap)
    return out


def largest_link(P: Problem, q, br) -> str:
    """The link whose variability is the largest at pose ``q`` of branch set ``br``."""
    pos, ok = P.poses(np.asarray(q, float)[None, :], br)
    _, per_link, _ = P.objective_at(pos, q[None, 0])
    return P.links[int(np.argmax(per_link[0]))]
