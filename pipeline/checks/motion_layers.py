"""Motion-aware layers: which links may share a layer given the whole working motion.

Link outlines are swept on one plane; pairs that come within clearance anywhere in the motion (or
cannot be certified apart) conflict (:func:`swept_conflicts`), and links crossing a pin/cap disc
anywhere in the motion block its column (:func:`swept_columns`); ``layers.assign_layers`` colours
the graph (:func:`motion_aware_layers`)."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from .. import clearance as cl
from .bodies import Body, _scale
from .swept import _sweep_bodies

__all__ = ["swept_conflicts", "swept_columns", "swept_rail_columns", "motion_aware_layers"]


def _outline_bodies(mech: Any, positions, fab) -> list[Body]:
    from ..parts import link_outlines

    outl = link_outlines(mech, positions, fab)
    return [Body(l, l, 0, cl.as_shape(o), [], 0.0, 1.0) for l, o in outl.items()]


def swept_conflicts(mech: Any, positions: Mapping[str, Sequence[float]], fab: Any, *,
                    linkage: Any = None, branches: Any = None, motion: Mapping | None = None,
                    clearance: float | None = None) -> set[frozenset]:
    """Links that come within ``fab.clearance`` of each other anywhere in the working motion (or
    cannot be certified apart), plus links sharing a joint: same form as
    ``layers.static_conflicts`` (a set of frozenset pairs), to be unioned into the layer graph."""
    from ..kinematics import Linkage

    L = linkage or Linkage.from_mechanism(mech)
    req = float(clearance if clearance is not None else fab.clearance)
    out: set[frozenset] = set()
    for j in mech.joint_names:
        ls = [l for l, ln in mech.links.items() if j in ln.joints]
        for a in range(len(ls)):
            for b in range(a + 1, len(ls)):
                out.add(frozenset((ls[a], ls[b])))
    if L.n_inputs == 0:
        from ..layers import static_conflicts

        return out | static_conflicts(mech, positions, fab)
    bodies = _outline_bodies(mech, positions, fab)
    keep = [b for b in bodies]
    kin, rngd, pairs, constant, sw, res = _sweep_bodies(
        mech, L, positions, keep, None, req, branches, motion, same_z=True)
    if res is None:
        return out
    LO, HI, M, G, LB, SM, SG = res
    for p, sp in enumerate(pairs):
        pair = frozenset((sp.part_a, sp.part_b))
        if pair in out:
            continue
        if LB[p].min() < req - 1e-9 * _scale(bodies):
            out.add(pair)
    return out


def swept_columns(mech: Any, positions: Mapping[str, Sequence[float]], fab: Any, *,
                  linkage: Any = None, branches: Any = None, motion: Mapping | None = None):
    """Motion-aware ``layers.column_constraints``: the links not at a joint that come within
    clearance of its pin/cap disc anywhere in the motion (the disc moves with its joint)."""
    from ..kinematics import Linkage
    from ..layers import Column, column_constraints

    L = linkage or Linkage.from_mechanism(mech)
    cols = column_constraints(mech, positions, fab)
    if L.n_inputs == 0:
        return cols
    bodies = _outline_bodies(mech, positions, fab)
    out = []
    for c in cols:
        f = fab.joints[c.joint].feature
        r = max(f.cap_r if getattr(f, "head", True) else 0.0, f.outer_r)
        owner = sorted(c.links)[0]
        disc = Body(f"__column_{c.joint}", owner, 0,
                    cl.as_shape((np.asarray(positions[c.joint], float)[None], np.array([r]))),
                    [], 0.0, 1.0)
        others = [b for b in bodies if b.link not in c.links]
        if not others:
            out.append(c)
            continue
        _, _, pairs, _, _, res = _sweep_bodies(mech, L, positions, [disc] + others, None,
                                               fab.clearance, branches, motion, same_z=True)
        block = set(c.blockers)
        if res is not None:
            LB = res[4]
            for p, sp in enumerate(pairs):
                if sp.part_a == disc.part and LB[p].min() < fab.clearance - 1e-9 * _scale(bodies):
                    block.add(sp.part_b)
        out.append(Column(c.joint, c.links, frozenset(block), c.above))
    return out + swept_rail_columns(mech, positions, fab, linkage=L, branches=branches, motion=motion)


def swept_rail_columns(mech: Any, positions: Mapping[str, Sequence[float]], fab: Any, *,
                       linkage: Any = None, branches: Any = None, motion: Mapping | None = None):
    """Motion-aware ``layers.rail_columns``: the links that come within clearance of a prismatic
    joint's rail (moving with the rail link) anywhere in the motion, or cannot be certified apart."""
    from ..kinematics import Linkage
    from ..layers import Column, rail_columns
    from ..parts import rail_footprints

    L = linkage or Linkage.from_mechanism(mech)
    cols = rail_columns(mech, positions, fab)
    if L.n_inputs == 0 or not cols:
        return cols
    bodies = _outline_bodies(mech, positions, fab)
    feet = rail_footprints(mech, positions, fab)
    out = []
    for c in cols:
        pj = mech.prismatic[c.joint]
        foot = Body(f"__rail_{c.joint}", pj.rail, 0, cl.as_shape(feet[c.joint]), [], 0.0, 1.0)
        others = [b for b in bodies if b.link not in c.links]
        block = set(c.blockers)
        if others:
            _, _, pairs, _, _, res = _sweep_bodies(mech, L, positions, [foot] + others, None,
                                                   fab.clearance, branches, motion, same_z=True)
            if res is not None:
                for p, sp in enumerate(pairs):
                    if sp.part_a == foot.part and res[4][p].min() < fab.clearance - 1e-9 * _scale(bodies):
                        block.add(sp.part_b)
        out.append(Column(c.joint, c.links, frozenset(block), 0))
    return out


def motion_aware_layers(mech: Any, positions: Mapping[str, Sequence[float]], fab: Any, *,
                        linkage: Any = None, branches: Any = None,
                        motion: Mapping | None = None) -> dict[str, int]:
    """Layers for the build pose that stay clear through the whole working motion: the conflict
    graph of ``layers.static_conflicts`` plus :func:`swept_conflicts`, the pin/cap columns of
    :func:`swept_columns`, coloured with as few layers as possible by ``layers.assign_layers``
    (fixed layers honoured; FabricationError when it cannot be done within the process height)."""
    from ..kinematics import Linkage
    from ..layers import assign_layers, max_layers_for_height, static_conflicts

    L = linkage or Linkage.from_mechanism(mech)
    conf = static_conflicts(mech, positions, fab) | swept_conflicts(
        mech, positions, fab, linkage=L, branches=branches, motion=motion)
    cols = swept_columns(mech, positions, fab, linkage=L, branches=branches, motion=motion)
    links = list(mech.links)
    g = mech.ground
    if g in links:
        links.remove(g)
        links.insert(0, g)
    fixed = fab.layers if isinstance(fab.layers, dict) else None
    file = str(mech.source)
    from .. import supports as sup

    from ..layers import rail_order

    return assign_layers(links, conf, fixed, max_layers_for_height(fab), columns=cols, file=file,
                         score=sup.support_score(mech, positions, fab),  # least support on ties
                         order=rail_order(mech))

