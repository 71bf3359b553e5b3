"""Circuits, Grashof and reachability: what a mechanism can reach without being taken apart.

``circuits`` cuts a one-input mechanism's configuration curve into runs of one sign vector and joins
them at toggles and branch points; ``circuit_of`` / ``same_circuit`` locate poses on them;
``reachable_interval`` is the input range reachable from a pose; ``grashof`` classifies a
four-bar."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import KinematicsError
from .angles import TWO_PI, wrap
from .sweep import SweepEvent, dip, first_bad

__all__ = ["GrashofInfo", "ReachableInterval", "Run", "Circuit", "grashof", "reachable_interval",
           "circuits", "circuit_of", "same_circuit"]


@dataclass(frozen=True)
class GrashofInfo:
    """Grashof classification of a four-bar: ``s + l <= p + q``.

    ``kind``: "crank-rocker", "double-crank", "double-rocker" (Grashof, coupler shortest),
    "triple-rocker" (non-Grashof) or "change-point" (``s + l == p + q``, relative 1e-9).
    ``cranks``: the links that rotate fully relative to the ground."""

    s: float
    l: float
    p: float
    q: float
    grashof: bool
    change_point: bool
    kind: str
    shortest: str
    longest: str
    cranks: tuple


@dataclass(frozen=True)
class ReachableInterval:
    """Input interval ``[lo, hi]`` (unwrapped, ``lo <= start <= hi``) reachable from ``start``
    without disassembly: one input, the whole circuit through the start pose; several inputs,
    the fixed-sign interval with the other inputs held. ``full``: the input rotates fully (then
    ``lo = start - pi``, ``hi = start + pi``). ``events``: the toggles / branch points met."""

    lo: float
    hi: float
    full: bool
    events: list = field(default_factory=list)


@dataclass
class Run:
    """A maximal input interval [lo, hi] (unwrapped, lo in [-pi, pi)) where the sign vector
    ``signs`` closes; ``ends``: (kind, theta, dyad index) of its toggles and branch points."""

    signs: tuple
    lo: float
    hi: float
    full: bool
    ends: list

    def contains(self, t: float, tol: float = 0.0) -> bool:
        if self.full:
            return True
        k = math.floor((t - self.lo + tol) / TWO_PI)
        t = t - k * TWO_PI
        return self.lo - tol <= t <= self.hi + tol


@dataclass(frozen=True)
class Circuit:
    """A circuit of a one-input mechanism: its runs, the input arc it covers (``lo..hi``
    unwrapped, or ``full``), and its toggles / branch points as events."""

    runs: list
    lo: float
    hi: float
    full: bool
    ends: list


def _merge_arcs(arcs):
    """Merge arcs (lo, hi) on the circle (lo normalised to [-pi, pi)); returns sorted arcs,
    possibly with hi beyond pi (wrapping)."""
    if not arcs:
        return []
    norm = []
    for lo, hi in arcs:
        k = math.floor((lo + math.pi) / TWO_PI)
        norm.append((lo - k * TWO_PI, hi - k * TWO_PI))
    norm.sort()
    merged = [list(norm[0])]
    for lo, hi in norm[1:]:
        if lo <= merged[-1][1] + 1e-6:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    # wrap: an arc reaching past pi may cover the first ones
    while len(merged) > 1 and merged[-1][1] - TWO_PI >= merged[0][0] - 1e-6:
        first = merged.pop(0)
        merged[-1][1] = max(merged[-1][1], first[1] + TWO_PI)
    if len(merged) == 1 and merged[0][1] - merged[0][0] >= TWO_PI - 1e-6:
        merged[0][1] = merged[0][0] + TWO_PI
    return [tuple(m) for m in merged]


def grashof(lk) -> GrashofInfo | None:
    """Grashof classification of a four-bar (None for other mechanisms)."""
    fb = lk.fourbar
    if fb is None:
        return None
    L = fb.lengths
    order = sorted(L, key=lambda k: L[k])
    s, l = L[order[0]], L[order[-1]]
    p, q = L[order[1]], L[order[2]]
    tot = s + l - (p + q)
    change = abs(tot) <= 1e-9 * max(l, 1.0)
    gra = tot <= 1e-9 * max(l, 1.0)
    short = order[0]
    if change:
        kind = "change-point"
        cranks = ()
    elif not gra:
        kind = "triple-rocker"
        cranks = ()
    elif short == fb.ground:
        kind = "double-crank"
        cranks = (fb.crank, fb.rocker)
    elif short in (fb.crank, fb.rocker):
        kind = "crank-rocker"
        cranks = (short,)
    else:
        kind = "double-rocker"
        cranks = ()
    return GrashofInfo(s, l, p, q, bool(gra), bool(change), kind, short, order[-1], cranks)


def reachable_interval(lk, branches=None, input_index: int = 0, start_theta=0.0,
                       n: int = 2048) -> ReachableInterval:
    """Interval of input ``input_index`` reachable from ``start_theta`` (m,) with dyad signs
    ``branches`` without taking the mechanism apart.

    One input: the projection on the input of the whole circuit through the start pose
    (:meth:`circuits`; the motion may pass a toggle where a dyad changes sign and the input
    reverses). Several inputs: the other inputs held, the interval between the nearest
    toggles of the fixed-sign solution. ``full`` when the input rotates fully."""
    br = lk.as_branches(branches)
    st = np.asarray(start_theta, float).reshape(-1)
    if st.shape[0] != lk.n_inputs:
        st = np.broadcast_to(st, (lk.n_inputs,)).copy()
    if not lk.solve(st[None], br).ok[0]:
        i, _ = first_bad(lk, st[None], br)
        d = lk.dyads[max(i, 0)]
        raise KinematicsError(
            f"start pose does not assemble: dyad at joint {d.joint} (links {d.link_a}, "
            f"{d.link_b}) does not close",
            [d.link_a, d.link_b],
        )
    c = float(st[input_index])
    if lk.n_inputs == 1:
        circ = lk.circuits()[lk.circuit_of(c, br)]
        if circ.full:
            return ReachableInterval(c - math.pi, c + math.pi, True, list(circ.ends))
        lo, hi = circ.lo, circ.hi
        k = math.floor((c - lo) / TWO_PI)
        lo, hi = lo + k * TWO_PI, hi + k * TWO_PI
        if c > hi + 1e-9:  # numerical guard
            lo, hi = lo + TWO_PI, hi + TWO_PI
        return ReachableInterval(float(lo), float(hi), False, list(circ.ends))
    ends = []
    res = []
    for direction in (+1, -1):
        steps = np.linspace(0.0, TWO_PI, n + 1)
        path = np.repeat(st[None], n + 1, 0)
        path[:, input_index] = c + direction * steps
        sw = lk.sweep(path, br)
        if not sw.events:
            res.append(None)
            continue
        ev = sw.events[0]
        ends.append(ev)
        res.append(float(ev.theta[input_index]))
    if res[0] is None or res[1] is None:
        return ReachableInterval(c - math.pi, c + math.pi, True, [])
    return ReachableInterval(float(res[1]), float(res[0]), False, ends)


def circuits(lk, n: int = 4096) -> list["Circuit"]:
    """Circuits of a one-input mechanism: connected components of its configuration curve.

    The curve is cut into *runs*: maximal input intervals where one sign vector closes. A run
    ends at a toggle of some dyad, where it joins the run of the sign vector with that dyad's
    sign flipped; runs also join at branch points (a dyad touching a toggle inside a run).
    Grashof crank-rocker driven by its crank: two circuits (open, crossed), each a full
    rotation; non-Grashof four-bar: one circuit through both branches between two toggles.
    Cached; ``n`` samples per sign vector, endpoints refined by bisection."""
    if lk.n_inputs != 1:
        raise KinematicsError(
            f"circuits need exactly one input (this mechanism has {lk.n_inputs})",
            [i.link for i in lk.inputs],
        )
    h = TWO_PI / n
    grid = -math.pi + h * np.arange(n)
    runs: list[Run] = []
    for s in lk.branch_combinations():
        sol = lk.solve(grid, s)
        ok = sol.ok
        if not ok.any():
            continue
        g = np.where(np.isfinite(sol.closure), sol.closure, -1.0)
        gmin = g.min(1) if lk.n_dyads else np.ones(n)
        if ok.all():
            r = Run(tuple(int(x) for x in s), -math.pi, math.pi, True, [])
            runs.append(r)
            ts = np.concatenate([[grid[-1] - TWO_PI], grid, [grid[0] + TWO_PI]])
            _run_branch_points(lk, r, ts, np.concatenate([gmin[-1:], gmin, gmin[:1]]), h)
            continue
        k0 = int(np.argmin(ok))  # a failing sample
        rolled = np.roll(ok, -k0)
        idx = np.arange(n) + k0  # unwrapped sample indices
        i = 0
        while i < n:
            if not rolled[i]:
                i += 1
                continue
            j = i
            while j + 1 < n and rolled[j + 1]:
                j += 1
            t_lo = _bisect_edge(lk, -math.pi + h * (idx[i] - 1), -math.pi + h * idx[i], s)
            t_hi = _bisect_edge(lk, -math.pi + h * (idx[j] + 1), -math.pi + h * idx[j], s)
            shift = TWO_PI * math.floor((t_lo + math.pi) / TWO_PI)
            r = Run(tuple(int(x) for x in s), t_lo - shift, t_hi - shift, False, [])
            for t in (t_lo, t_hi):
                out = t + (-1e-9 if t == t_lo else 1e-9)
                di, _ = first_bad(lk, np.array([[out]]), s)
                r.ends.append(("toggle", t - shift, max(di, 0)))
            sel = np.arange(i, j + 1)
            _run_branch_points(lk, r, -math.pi + h * idx[sel], gmin[(idx[sel]) % n], h)
            runs.append(r)
            i = j + 1
    # union-find over runs
    parent = list(range(len(runs)))

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for ri, r in enumerate(runs):
        for _, t, di in r.ends:
            flip = list(r.signs)
            flip[di] = -flip[di]
            for rj, q in enumerate(runs):
                if q.signs == tuple(flip) and q.contains(t, 1e-6):
                    parent[find(ri)] = find(rj)
    groups: dict[int, list[int]] = {}
    for ri in range(len(runs)):
        groups.setdefault(find(ri), []).append(ri)
    out = []
    for members in groups.values():
        rs = [runs[i] for i in members]
        arcs = _merge_arcs([(r.lo, r.hi) for r in rs if not r.full])
        full = any(r.full for r in rs) or (len(arcs) == 1 and arcs[0][1] - arcs[0][0] >= TWO_PI - 1e-9)
        lo, hi = (-math.pi, math.pi) if full else (arcs[0][0], arcs[-1][1])
        if not full and len(arcs) > 1:  # not expected for a connected circuit: take the hull
            lo, hi = arcs[0][0], max(a[1] for a in arcs)
        ends = []
        for r in rs:
            for kind, t, di in r.ends:
                d = lk.dyads[di]
                ends.append(SweepEvent(kind, -1, 0.0, np.array([t]), d.joint, (d.link_a, d.link_b)))
        out.append(Circuit(rs, float(lo), float(hi), bool(full), ends))
    return out


def circuit_of(lk, theta: float, branches) -> int:
    """Index in :meth:`circuits` of the circuit holding the pose (theta, branches)."""
    br = tuple(int(x) for x in lk.as_branches(branches))
    for ci, c in enumerate(lk.circuits()):
        for r in c.runs:
            if r.signs == br and r.contains(float(np.asarray(theta).reshape(-1)[0]), 1e-9):
                return ci
    raise KinematicsError(
        f"pose theta={float(np.asarray(theta).reshape(-1)[0]):.6g} on branch "
        f"{lk.branch_names(br)} does not assemble",
        [d.link_a for d in lk.dyads] + [d.link_b for d in lk.dyads],
    )


def same_circuit(lk, theta_a, branches_a, theta_b, branches_b) -> bool:
    """True when two poses of a one-input mechanism lie on one circuit (reachable without
    disassembly)."""
    return lk.circuit_of(theta_a, branches_a) == lk.circuit_of(theta_b, branches_b)


def _bisect_edge(lk, t_bad, t_ok, s, iters=60):
    for _ in range(iters):
        m = 0.5 * (t_bad + t_ok)
        if lk.solve(np.array([[m]]), s).ok[0]:
            t_ok = m
        else:
            t_bad = m
    return t_ok


def _run_branch_points(lk, r, ts, gmin, h, dip_tol=1e-3):
    """Record closure minima touching 0 inside a run as branch points."""
    for k in range(1, len(ts) - 1):
        if gmin[k] <= gmin[k - 1] and gmin[k] <= gmin[k + 1] and gmin[k] < dip_tol:
            ev = dip(lk, np.array([ts[k] - h]), np.array([ts[k] + h]), np.array(r.signs), k)
            if ev is not None:
                t = float(wrap(ev.theta[0]))
                di = next(i for i, d in enumerate(lk.dyads) if d.joint == ev.joint)
                if not any(abs(wrap(t - e[1])) < 1e-6 and e[2] == di for e in r.ends):
                    r.ends.append(("branch-point", t, di))

