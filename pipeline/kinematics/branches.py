"""Branches: the dyads' sign vectors, their names, and which of them close.

A dyad's sign is +1 when its joint lies left of ``P -> Q``; a four-bar's are named "open" /
"crossed" (see the package docstring). ``closing_branches`` scans the inputs for the sign vectors
that close somewhere, and raises when none does."""
from __future__ import annotations

import itertools
import math
from typing import Any, Mapping

import numpy as np

from ..errors import KinematicsError

__all__ = ["branch_combinations", "as_branches", "branch_of", "branch_names", "branch_report",
           "branch_signs_for", "closing_branches"]


def branch_combinations(lk, spec_branch: Any = None) -> list[np.ndarray]:
    """All sign vectors compatible with ``spec_branch`` (None: all 2^n_dyads)."""
    fixed = lk.branch_signs_for(spec_branch) if spec_branch is not None else None
    out = []
    for signs in itertools.product((1, -1), repeat=lk.n_dyads):
        s = np.array(signs, int)
        if fixed is not None and np.any((fixed != 0) & (fixed != s)):
            continue
        out.append(s)
    return out


def as_branches(lk, branches):
    """Dyad signs (n_dyads,) of +-1 as floats (default all +1; names accepted, see
    :func:`branch_signs_for`)."""
    if branches is None:
        return np.ones(lk.n_dyads, int)
    b = np.asarray(branches)
    if b.dtype.kind in "US" or b.dtype == object:
        b = lk.branch_signs_for(branches if not isinstance(branches, np.ndarray) else branches.tolist())
    b = np.asarray(b, float).reshape(-1)
    if b.shape[0] != lk.n_dyads or np.any(np.abs(b) != 1):
        raise KinematicsError(
            f"branches must be {lk.n_dyads} signs of +-1, got {b.tolist()}",
            [d.link_a for d in lk.dyads] + [d.link_b for d in lk.dyads],
        )
    return b


def branch_of(lk, pos) -> np.ndarray:
    """Dyad signs (K, n_dyads) of poses (K, J, 2): +1 when the dyad joint is to the left of
    P -> Q, -1 to the right, 0 exactly at a toggle."""
    pos = np.asarray(pos, float)
    if pos.ndim == 2:
        pos = pos[None]
    out = np.zeros((pos.shape[0], lk.n_dyads), int)
    ang = lk.link_angles(pos) if lk.topology.prismatic else None
    for i, d in enumerate(lk.dyads):
        if d.kind != "dyad":  # ahead (+1) or behind (-1) the placed joint along the rail's axis
            lr, u = lk.topology.slide_axis(i)
            phi = ang[:, lr]
            U = np.stack([np.cos(phi) * u[0] - np.sin(phi) * u[1], np.sin(phi) * u[0] + np.cos(phi) * u[1]], -1)
            v = pos[:, lk.jidx[d.joint]] - pos[:, lk.jidx[d.p]]
            out[:, i] = np.sign(np.einsum("ki,ki->k", v, U)).astype(int)
            continue
        P, Q, C = pos[:, lk.jidx[d.p]], pos[:, lk.jidx[d.q]], pos[:, lk.jidx[d.joint]]
        u, v = Q - P, C - P
        out[:, i] = np.sign(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]).astype(int)
    return out


def branch_names(lk, signs) -> list[str]:
    """Names of a sign vector: "open"/"crossed" for a four-bar, else "<joint>:left|right"."""
    signs = np.asarray(signs).reshape(-1)
    out = []
    for d, s in zip(lk.dyads, signs):
        if lk.fourbar is not None:
            plus = d.sign_name
            other = "crossed" if plus == "open" else "open"
            out.append(plus if s > 0 else other)
        elif d.kind != "dyad":
            out.append(f"{d.joint}:{'ahead' if s > 0 else 'behind'}")
        else:
            out.append(f"{d.joint}:{'left' if s > 0 else 'right'}")
    return out


def branch_report(lk, pos_row) -> dict:
    """{joint: {sign, name, links, p, q}} of one pose (J, 2), for the JSON pose."""
    signs = lk.branch_of(np.asarray(pos_row)[None])[0]
    names = lk.branch_names(signs)
    return {
        d.joint: {"sign": int(s), "name": n, "links": [d.link_a, d.link_b], "p": d.p, "q": d.q}
        for d, s, n in zip(lk.dyads, signs, names)
    }


def branch_signs_for(lk, spec_branch: Any) -> np.ndarray:
    """Sign vector (n_dyads,) for a spec ``branch:``: "open"/"crossed" (four-bars), or
    {joint: +-1} (0 = free for dyads not named), or a sequence of signs."""
    links = [l for d in lk.dyads for l in (d.link_a, d.link_b)]
    if spec_branch is None:
        return np.zeros(lk.n_dyads, int)
    if isinstance(spec_branch, str):
        if spec_branch not in ("open", "crossed"):
            raise KinematicsError(
                f"branch {spec_branch!r}: must be 'open', 'crossed' or a sign per dyad joint",
                links,
            )
        if lk.fourbar is None:
            raise KinematicsError(
                f"branch {spec_branch!r} is only defined for a four-bar; give a sign per dyad "
                f"joint ({', '.join(d.joint for d in lk.dyads) or 'none'})",
                links,
            )
        d = lk.dyads[0]
        return np.array([1 if d.sign_name == spec_branch else -1], int)
    if isinstance(spec_branch, Mapping):
        out = np.zeros(lk.n_dyads, int)
        names = {d.joint: i for i, d in enumerate(lk.dyads)}
        for j, s in spec_branch.items():
            if j not in names:
                raise KinematicsError(
                    f"branch: {j} is not a dyad joint (dyad joints: "
                    f"{', '.join(names) or 'none'})",
                    lk.joint_links.get(j, []),
                )
            if s not in (1, -1):
                raise KinematicsError(f"branch: {j}: sign must be +1 or -1, got {s!r}", links)
            out[names[j]] = int(s)
        return out
    b = np.asarray(spec_branch, int).reshape(-1)
    if b.shape[0] != lk.n_dyads or np.any(np.abs(b) != 1):
        raise KinematicsError(f"branch: need {lk.n_dyads} signs of +-1", links)
    return b


def closing_branches(lk) -> list[np.ndarray]:
    """Raise unless some configuration closes; return the sign vectors (``closing_branches``)
    that close somewhere on a dense scan of the inputs: 3600 samples for one input, 128^2
    for two, 40^3 for three."""
    closing = lk.branch_combinations()
    if lk.n_dyads == 0:
        return closing
    fb = lk.fourbar
    if fb is not None:
        L = fb.lengths
        lmax = max(L, key=lambda k: L[k])
        rest = sum(v for k, v in L.items() if k != lmax)
        if L[lmax] >= rest * (1 - 1e-12):
            raise KinematicsError(
                f"cannot close: link {lmax} ({L[lmax]:g}) longer than the others together "
                f"({rest:g})" if L[lmax] > rest * (1 + 1e-12) else
                f"cannot move: link {lmax} ({L[lmax]:g}) as long as the others together "
                f"({rest:g}), closes only flat",
                [lmax],
            )
    m = lk.n_inputs
    n = {0: 1, 1: 3600, 2: 128, 3: 40}.get(m, max(4, int(60000 ** (1.0 / max(m, 1)))))
    grid = np.stack(
        np.meshgrid(*[np.linspace(-math.pi, math.pi, n, endpoint=False)] * m, indexing="ij"), -1
    ).reshape(-1, m) if m else np.zeros((1, 0))
    fails = np.zeros(lk.n_dyads)
    closing = []
    for signs in lk.branch_combinations():
        sol = lk.solve(grid, signs)
        if sol.ok.any():
            closing.append(signs)
            continue
        reached_fail = (sol.closure < 0) | ~np.isfinite(sol.closure)
        first = np.argmax(reached_fail, axis=1)
        np.add.at(fails, first, 1)
    if closing:
        return closing
    i = int(np.argmax(fails))
    d = lk.dyads[i]
    a, b = lk.dyad_lengths(i)
    if d.kind != "dyad":
        pr = lk.topology.prismatic[d.joint]
        raise KinematicsError(
            f"cannot close: prismatic joint {d.joint} (links {d.link_a}, {d.block} on rail {d.rail}) never "
            f"assembles over a scan of the inputs within its stroke [{pr.stroke[0]:g}, {pr.stroke[1]:g}]",
            [d.link_a, d.rail, d.block],
        )
    raise KinematicsError(
        f"cannot close: dyad at joint {d.joint} (links {d.link_a}, {d.link_b}; lengths "
        f"{a:g}, {b:g}) never closes over a scan of the inputs: |{d.p}-{d.q}| must lie in "
        f"[{abs(a - b):g}, {a + b:g}]",
        [d.link_a, d.link_b],
    )
