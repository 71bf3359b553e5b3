"""Continuation: follow a path of inputs with the branch held, stopping at toggles.

``sweep`` solves along a path and locates every toggle / branch point between samples by bisection
(a toggle: a dyad stops closing; a branch point: it touches a toggle and closes again).
``first_bad``, ``min_closure`` and ``dip`` are the probes it shares with :mod:`.circuits`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SweepEvent", "SweepResult", "sweep", "first_bad", "min_closure", "dip"]


@dataclass(frozen=True)
class SweepEvent:
    """A toggle / branch point met by :meth:`Linkage.sweep` between samples ``index`` and
    ``index + 1`` at fraction ``t`` (``theta`` there). ``kind``: "toggle" (the dyad stops closing:
    the input cannot go on, the motion would have to reverse or switch branch), "branch-point"
    (the dyad touches a toggle and closes again: both branches meet), "not-assembled" (the path
    starts outside the workspace)."""

    kind: str
    index: int
    t: float
    theta: np.ndarray
    joint: str
    links: tuple


@dataclass(frozen=True)
class SweepResult:
    """Continuation along a path: solutions with the branch held fixed, ``reached`` (True up to
    the first toggle/branch point), the events met."""

    pos: np.ndarray
    ok: np.ndarray
    margin: np.ndarray
    reached: np.ndarray
    events: list


def first_bad(lk, th, br):
    """Index of the first dyad whose closure fails at th (1, m), or -1."""
    sol = lk.solve(th, br)
    if sol.ok[0]:
        return -1, sol
    cl = sol.closure[0]
    bad = ~(cl >= -0) | ~np.isfinite(cl)
    return int(np.argmax(bad)), sol


def min_closure(lk, th, br):
    """Smallest dyad closure measure per row of th (-1 where a dyad is not reached)."""
    sol = lk.solve(th, br)
    cl = sol.closure
    cl = np.where(np.isfinite(cl), cl, -1.0)
    return cl.min(1) if lk.n_dyads else np.ones(len(th))


def sweep(lk, theta_path, branches=None, dip_tol: float = 1e-3) -> SweepResult:
    """Solve along a path of inputs (K, m) with the branch held fixed; report every toggle or
    branch point between samples (located by bisection) instead of switching branch."""
    th = lk.as_theta(theta_path)
    br = lk.as_branches(branches)
    sol = lk.solve(th, br)
    K = th.shape[0]
    events: list[SweepEvent] = []
    reached = np.zeros(K, bool)
    if K == 0:
        return SweepResult(sol.pos, sol.ok, sol.margin, reached, events)
    if not sol.ok[0]:
        i, _ = first_bad(lk, th[:1], br)
        d = lk.dyads[i]
        events.append(SweepEvent("not-assembled", 0, 0.0, th[0].copy(), d.joint, (d.link_a, d.link_b)))
        return SweepResult(sol.pos, sol.ok, sol.margin, reached, events)
    g = np.where(np.isfinite(sol.closure), sol.closure, -1.0)
    gmin = g.min(1) if lk.n_dyads else np.ones(K)
    stop = K
    for k in range(K - 1):
        if not sol.ok[k + 1]:
            # bisection for the crossing
            lo, hi = 0.0, 1.0
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                t = th[k] + mid * (th[k + 1] - th[k])
                if lk.solve(t[None], br).ok[0]:
                    lo = mid
                else:
                    hi = mid
            t = th[k] + hi * (th[k + 1] - th[k])
            i, _ = first_bad(lk, t[None], br)
            d = lk.dyads[max(i, 0)]
            events.append(SweepEvent("toggle", k, hi, t, d.joint, (d.link_a, d.link_b)))
            stop = k + 1
            break
        # tangency: a local minimum of the closure measure near 0 (both branches meet)
        if lk.n_dyads and k + 2 <= K - 1 and gmin[k + 1] <= gmin[k] \
                and gmin[k + 1] <= gmin[k + 2] and gmin[k + 1] < dip_tol:
            ev = dip(lk, th[k], th[k + 2], br, k)
            if ev is not None:
                events.append(ev)
                stop = k + 1
                break
    reached[:stop] = True
    return SweepResult(sol.pos, sol.ok, sol.margin, reached, events)


def dip(lk, t0, t1, br, k):
    """Ternary search of the closure minimum on [t0, t1]; an event if it reaches ~0."""
    lo, hi = 0.0, 1.0
    for _ in range(100):
        m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        f1 = min_closure(lk, (t0 + m1 * (t1 - t0))[None], br)[0]
        f2 = min_closure(lk, (t0 + m2 * (t1 - t0))[None], br)[0]
        if f1 < f2:
            hi = m2
        else:
            lo = m1
    tm = 0.5 * (lo + hi)
    t = t0 + tm * (t1 - t0)
    sol = lk.solve(t[None], br)
    cl = np.where(np.isfinite(sol.closure[0]), sol.closure[0], -1.0)
    if cl.min() > 1e-9 and sol.ok[0]:
        return None
    i = int(np.argmin(cl))
    d = lk.dyads[i]
    kind = "branch-point" if sol.ok[0] else "toggle"
    # index of the segment holding the event
    idx = k if tm < 0.5 else k + 1
    tt = tm * 2 if tm < 0.5 else tm * 2 - 1
    return SweepEvent(kind, idx, tt, t, d.joint, (d.link_a, d.link_b))

