"""Layer assignment: links that conflict go on different Z layers (numpy only).

A conflict graph over links (pairs that may not share a layer) is coloured with as few layers as
possible by exact backtracking (mechanism graphs are small). ``static_conflicts`` gives the conflicts
of one pose; motion-aware conflicts (issue 5) use the same signature and are simply unioned in.

Besides pairwise conflicts, a pin (or insert shaft) and its cap form a *column*: the pin rises
from the lowest link at its joint to the topmost one, and the cap occupies the next layer(s) above.
A link that comes within clearance of the column in plan must not lie in that layer range
(:class:`Column`, from :func:`column_constraints`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterable, Mapping, Sequence

from ._access import spec_file as _file, joint_links as _joint_links
from .errors import FabricationError
from .parts import Disc, link_outlines, profile_distance

MAX_CANDIDATES = 12
"""Minimal colourings scored when a score is given (the search stops after this many)."""

__all__ = [
    "Column",
    "assign_layers",
    "static_conflicts",
    "column_constraints",
    "max_layers_for_height",
    "plan_layers",
    "same_layer_pairs",
    "rail_order",
    "rail_columns",
]


@dataclass(frozen=True)
class Column:
    """Links ``blockers`` must not have a layer in ``[min(layer of links), max(...) + above]``."""

    joint: str
    links: frozenset[str]
    blockers: frozenset[str]
    above: int = 1


def assign_layers(
    links: Sequence[str],
    conflicts: Iterable[frozenset],
    fixed: Mapping[str, int] | None = None,
    max_layers: int | None = None,
    columns: Iterable[Column] = (),
    file: str = "<spec>",
    score: Callable[[dict[str, int]], float] | None = None,
    candidates: int = MAX_CANDIDATES,
    order: Iterable[tuple[str, str]] = (),
) -> dict[str, int]:
    """Minimum colouring of the conflict graph (layers 0..k-1, k minimal), exact by backtracking.

    ``fixed`` layers are honoured (raises FabricationError when two fixed links conflict or no
    colouring extends them); ``max_layers`` bounds k (FabricationError when it cannot be met).
    Ties keep the order of ``links`` (pass the ground link first to put it on the bed); with
    ``score`` (e.g. the support the colouring needs, :func:`pipeline.supports.support_score`), the
    lowest-scoring of the first ``candidates`` minimal colourings in search order is taken (ties:
    the first), so the choice costs nothing in the number of layers. ``order``: pairs ``(lower,
    upper)`` whose layers must rise (a slider block above its rail, the links it carries above it).
    """
    links = list(links)
    fixed = dict(fixed or {})
    idx = {l: i for i, l in enumerate(links)}
    adj: dict[str, set[str]] = {l: set() for l in links}
    for pair in conflicts:
        a, b = tuple(pair) if len(pair) == 2 else (None, None)
        if a is None or a not in adj or b not in adj:
            continue
        adj[a].add(b)
        adj[b].add(a)
    cols = [c for c in columns if c.blockers]
    order = [tuple(p) for p in order]
    for l, v in fixed.items():
        if l not in adj:
            raise FabricationError(file, f"fabrication.layers.{l}", f"{l!r} is not a link")
        for m in adj[l]:
            if m in fixed and fixed[m] == v and idx[l] < idx[m]:
                raise FabricationError(
                    file, f"fabrication.layers.{l}",
                    f"links {l} and {m} conflict (shared joint or overlap in the build pose) "
                    f"and cannot both be on layer {v}",
                )

    def col_ok(lay: dict[str, int]) -> str | None:
        for c in cols:
            if not all(l in lay for l in c.links):
                continue
            lo = min(lay[l] for l in c.links)
            hi = max(lay[l] for l in c.links) + c.above
            for b in c.blockers:
                if b in lay and lo <= lay[b] <= hi:
                    return f"link {b} would cross the pin or cap column of joint {c.joint}"
        for lo_, hi_ in order:
            if lo_ in lay and hi_ in lay and not lay[lo_] < lay[hi_]:
                return f"link {hi_} must be on a layer above {lo_} (a slider block and its rail)"
        return None

    if fixed:
        why = col_ok(fixed)
        if why:
            raise FabricationError(file, "fabrication.layers", f"fixed layers: {why}")
    free = [l for l in links if l not in fixed]
    free.sort(key=lambda l: (-len(adj[l]), idx[l]))
    n = len(links)
    k_lo = max([v + 1 for v in fixed.values()] + [1 if links else 0])
    k_hi = max_layers if max_layers is not None else n + sum(c.above for c in cols) + k_lo + len(order)
    for k in range(k_lo, max(k_lo, k_hi) + 1):
        lay = dict(fixed)

        found: list[dict[str, int]] = []
        want = max(1, candidates) if score is not None else 1

        def rec(i: int, top: int) -> bool:
            if i == len(free):
                found.append({l: lay[l] for l in links})
                return len(found) >= want
            l = free[i]
            taken = {lay[m] for m in adj[l] if m in lay}
            # colours are interchangeable only without columns and score (stack order matters)
            for c in range(k if cols or order or score is not None else min(k, top + 2)):
                if c in taken:
                    continue
                lay[l] = c
                if col_ok(lay) is None and rec(i + 1, max(top, c)):
                    return True
                del lay[l]
            return False

        rec(0, max(fixed.values(), default=-1))
        if found:
            if score is None or len(found) == 1:
                return found[0]
            vals = [score(f) for f in found]
            return found[min(range(len(found)), key=lambda n: (vals[n], n))]
        if max_layers is not None and k >= max_layers:
            break
    what = "the fixed layers" if fixed else "the conflicts"
    lim = f" within {max_layers} layers (the process height)" if max_layers is not None else ""
    raise FabricationError(file, "fabrication.layers", f"no layer assignment satisfies {what}{lim}")


def static_conflicts(mech: Any, positions: Mapping[str, Sequence[float]], fab: Any) -> set[frozenset]:
    """Links sharing a joint, and links whose outlines come within ``fab.clearance`` in this pose
    (exact 2D distance between the hulls of discs)."""
    out: set[frozenset] = set()
    for j, ls in _joint_links(mech).items():
        for a in range(len(ls)):
            for b in range(a + 1, len(ls)):
                out.add(frozenset((ls[a], ls[b])))
    outl = link_outlines(mech, positions, fab)
    names = list(mech.links)
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            pair = frozenset((names[a], names[b]))
            if pair in out:
                continue
            if profile_distance(outl[names[a]], outl[names[b]]) < fab.clearance - 1e-12:
                out.add(pair)
    return out


def column_constraints(mech: Any, positions: Mapping[str, Sequence[float]], fab: Any) -> list[Column]:
    """Per joint: the links not at the joint that come within clearance of its pin/cap disc."""
    outl = link_outlines(mech, positions, fab)
    g, wall = fab.layer_grid, fab.process.min_wall
    # as built (whole layers): the thinnest link above the bed, the gap between slots
    tmin = min(g.span(1, g.material_layers(l.params.thickness, 1, wall)) for l in fab.links.values())
    slot_gap = g.span(1, g.gap_layers(fab.axial_gap))
    cols = []
    for j, ls in _joint_links(mech).items():
        if len(ls) < 2:
            continue
        f = fab.joints[j].feature
        ac = fab.joints[j].params.axial_clearance
        r = max(f.cap_r if getattr(f, "head", True) else 0.0, f.outer_r)
        disc = Disc(tuple(positions[j]), r)
        blockers = frozenset(
            l for l in mech.links
            if l not in ls and profile_distance(outl[l], disc) < fab.clearance - 1e-12
        )
        # layers above the topmost link whose z range the cap can reach: layer T+m starts at
        # least m gaps and m-1 thinnest links above the top of the joint's links
        reach = (g.span(1, g.gap_layers(ac)) + g.span(1, g.material_layers(f.cap_thickness, 1, wall))
                 if getattr(f, "head", True) else 0.0)
        above, m = 0, 1
        while m * slot_gap + (m - 1) * tmin < reach - 1e-12 and m < 64:
            above, m = m, m + 1
        cols.append(Column(j, frozenset(ls), blockers, above))
    return cols


def rail_order(mech: Any) -> list[tuple[str, str]]:
    """``(lower, upper)`` layer pairs of the prismatic joints: the block above its rail (its floor),
    every other link at the joint above the block (the block carries the pin)."""
    out = []
    for j, pj in (getattr(mech, "prismatic", None) or {}).items():
        out.append((pj.rail, pj.block))
        out.extend((pj.block, l) for l in mech.joint_links(j) if l != pj.block)
    return out


def rail_columns(mech: Any, positions: Mapping[str, Sequence[float]], fab: Any) -> list[Column]:
    """Per prismatic joint: the links that come within clearance of its rail in this pose may not
    lie between the rail's layer and the block's (the rail's walls rise through them)."""
    from .parts import rail_footprints

    outl = link_outlines(mech, positions, fab)
    cols = []
    for j, foot in rail_footprints(mech, positions, fab).items():
        pj = mech.prismatic[j]
        blockers = frozenset(l for l in mech.links if l not in (pj.rail, pj.block)
                             and profile_distance(outl[l], foot) < fab.clearance - 1e-12)
        cols.append(Column(j, frozenset((pj.rail, pj.block)), blockers, 0))
    return cols


def max_layers_for_height(fab: Any) -> int:
    """Most layers of the thickest link that fit the process height with gaps and caps."""
    from .fabrication import stack_height

    n = 0
    while stack_height(n + 1, fab) <= fab.process.max_height + 1e-9 and n < 10_000:
        n += 1
    return n


def plan_layers(
    mech: Any,
    positions: Mapping[str, Sequence[float]],
    fab: Any,
    extra_conflicts: Iterable[frozenset] = (),
) -> dict[str, int]:
    """Layers for this pose: static conflicts (plus ``extra_conflicts``, e.g. motion-aware ones),
    pin/cap columns, fixed layers from ``fab.layers``, height limit of the process; among the
    minimal colourings the one needing the least support (:func:`pipeline.supports.support_score`)."""
    from .supports import support_score

    conflicts = static_conflicts(mech, positions, fab) | set(extra_conflicts)
    fixed = fab.layers if isinstance(fab.layers, dict) else None
    links = list(mech.links)
    g = getattr(mech, "ground", None)
    if g in links:
        links.remove(g)
        links.insert(0, g)
    return assign_layers(
        links, conflicts, fixed, max_layers_for_height(fab),
        columns=column_constraints(mech, positions, fab) + rail_columns(mech, positions, fab),
        file=_file(mech), score=support_score(mech, positions, fab), order=rail_order(mech),
    )


def same_layer_pairs(mech, fab=None) -> list:
    """Pairs of links the spec puts in one layer (explicit ``fabrication.layers``) that share no joint,
    as the optimizer's ``same_layer`` data: ``(link_a, link_b, r_a, r_b, clearance)`` with ``r`` the
    link's largest outline disc radius and the process clearance of ``fab`` (resolved here when not
    given). Empty with ``layers: auto`` or ``constraints.layer_non_crossing`` off."""
    layers = mech.fabrication.layers
    if not isinstance(layers, dict) or not mech.constraints.layer_non_crossing:
        return []
    if fab is None:
        from .fabrication import resolve

        fab = resolve(mech, check=False)
    names = list(mech.links)
    out = []
    for ia in range(len(names)):
        for ib in range(ia + 1, len(names)):
            a, b = names[ia], names[ib]
            if layers[a] != layers[b] or set(mech.links[a].joints) & set(mech.links[b].joints):
                continue
            ra = float(max(fab.links[a].instance.outline.radii))
            rb = float(max(fab.links[b].instance.outline.radii))
            out.append((a, b, ra, rb, float(fab.clearance)))
    return out
