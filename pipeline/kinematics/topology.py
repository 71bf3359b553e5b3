"""Structure of a linkage: links, joints, Grubler mobility and the dyad decomposition.

:class:`Topology` validates the links (two joints per moving link, no coincident joints, connected
to the ground), counts the mobility, and decomposes the mechanism into solve steps: an
:class:`Input` per degree of freedom, an RRR :class:`Dyad` per pair of links closing a loop (an RRP or
RPR :class:`Slide` where a prismatic joint closes it), and a
:class:`Rigid` step placing the remaining joints of a link whose frame angle is known. It also
recognises a four-bar (:class:`FourBar`, for the "open"/"crossed" branch names and Grashof) and
compiles the steps into the numeric data the solvers iterate over (``compiled``)."""
from __future__ import annotations

import itertools
import math
from typing import Iterable, Mapping, NamedTuple, Sequence

import numpy as np

from ..errors import KinematicsError

__all__ = ["Input", "Dyad", "Slide", "Rigid", "FourBar", "Topology", "grubler", "DYAD_KINDS"]

#: Step kinds that close a loop and carry a branch sign.
DYAD_KINDS = ("dyad", "rrp", "rpr")


class Input(NamedTuple):
    """Free input: frame angle of ``link`` (pivoted at the placed joint ``pivot``), in ``ref_link``'s
    frame, which is always the ground frame."""

    link: str
    pivot: str
    ref_link: str
    kind: str = "input"


class Dyad(NamedTuple):
    """RRR dyad: joint ``joint`` of ``link_a`` (placed at ``p``) and ``link_b`` (placed at ``q``).

    ``sign_name`` names the branch ``s = +1`` ("open"/"crossed" for a four-bar, else
    ``"<joint>:left"``: the joint to the left of ``p -> q``)."""

    joint: str
    link_a: str
    p: str
    link_b: str
    q: str
    sign_name: str
    kind: str = "dyad"


class Slide(NamedTuple("_Slide", [(f, str) for f in Dyad._fields if f != "kind"]
                        + [("kind", str), ("rail", str), ("block", str)])):
    """A dyad with a prismatic joint ``joint`` (on ``block``, sliding on the line of ``rail``).

    ``kind`` "rrp": ``joint`` is on ``link_a`` (revolute, at distance a from its placed joint ``p``) and
    on the line of the placed ``rail`` (a circle-line intersection; ``link_b`` is the block, ``q`` the
    rail's first joint). ``kind`` "rpr": ``joint`` is placed and the ``rail`` (``link_a``), pivoted at
    its placed joint ``p``, turns until its line passes through it (``link_b`` the block, ``q`` the
    joint). Branch sign ``s = +1`` when the joint lies ahead of ``p`` along the rail's axis direction
    (``(C - P) . u > 0``), named ``"<joint>:ahead"`` (``"<joint>:behind"`` for -1)."""


class Rigid(NamedTuple):
    """Place the remaining ``joints`` of ``link`` (whose frame angle is known) from ``base`` joints
    already placed on it."""

    link: str
    base: tuple
    joints: tuple
    kind: str = "rigid"


class FourBar(NamedTuple):
    """Roles of a four-bar: links and the joints A (crank pivot), B, C, D (rocker pivot)."""

    ground: str
    crank: str
    coupler: str
    rocker: str
    A: str
    B: str
    C: str
    D: str
    lengths: dict  # link -> loop length


def grubler(n_links: int, joint_degrees: Iterable[int], n_prismatic: int = 0) -> int:
    """Grubler mobility ``3 (n - 1) - 2 sum (k - 1) - 2 p`` for revolute joints joining k links and p
    prismatic pairs (each a block sliding on a rail: one degree of freedom, like a revolute)."""
    return 3 * (n_links - 1) - 2 * sum(max(k - 1, 0) for k in joint_degrees) - 2 * int(n_prismatic)


class Topology:
    """Links, joints and solve steps of a planar linkage of revolute joints (no numbers solved).

    Parameters as :class:`~pipeline.kinematics.Linkage` (``links``, ``ground``, ``joint_order``,
    ``prefer_inputs``). Attributes: ``ground``, ``link_names``, ``shape`` ({link: {joint: (2,)}}),
    ``joints``, ``jidx``, ``lidx``, ``joint_links``, ``scale``, ``mobility``, ``steps``,
    ``inputs``, ``dyads``, ``fourbar``; ``compiled``: per step, in solve order, the numeric data
    (``("input", link index, input index)``, ``("dyad", i, jp, jq, jc, a, b, la, lb, alpha_a,
    alpha_b)``, ``("rigid", link index, targets)``); ``angle_refs``: per link the joint pair and
    shape angle that define its frame angle (None for a one-joint ground)."""

    def __init__(
        self,
        links: Mapping[str, Mapping[str, Sequence[float]]],
        ground: str,
        *,
        joint_order: Sequence[str] | None = None,
        prefer_inputs: Sequence[str] = (),
        prismatic: Mapping[str, object] | None = None,
    ):
        # prismatic joints: {joint: object with rail, block, axis ((x0, y0), (x1, y1)), stroke (lo, hi)}
        self.prismatic = dict(prismatic or {})
        self.blocks = {pj.block: j for j, pj in self.prismatic.items()}
        if ground not in links:
            raise KinematicsError(f"ground link {ground!r} is not one of the links", [ground])
        self.ground = ground
        self.link_names: list[str] = list(links)
        self.shape: dict[str, dict[str, np.ndarray]] = {}
        for name, sh in links.items():
            if not sh:
                raise KinematicsError(f"link {name} has no joints", [name])
            self.shape[name] = {j: np.asarray(xy, float).reshape(2) for j, xy in sh.items()}
        seen: list[str] = []
        for name in self.link_names:
            for j in self.shape[name]:
                if j not in seen:
                    seen.append(j)
        if joint_order is not None:
            order = [j for j in joint_order if j in seen]
            order += [j for j in seen if j not in order]
            seen = order
        self.joints: list[str] = seen
        self.jidx = {j: i for i, j in enumerate(self.joints)}
        self.lidx = {l: i for i, l in enumerate(self.link_names)}
        self.joint_links: dict[str, list[str]] = {j: [] for j in self.joints}
        for name in self.link_names:
            for j in self.shape[name]:
                self.joint_links[j].append(name)
        self.scale = max(
            [1.0]
            + [float(np.abs(v).max()) for sh in self.shape.values() for v in sh.values()]
            + [self._span(l) for l in self.link_names]
        )
        self._validate_links()
        self._check_connected()
        self.mobility = grubler(len(self.link_names), [len(v) for v in self.joint_links.values()],
                                len(self.prismatic))
        if self.mobility <= 0 and len(self.link_names) > 1:
            raise KinematicsError(
                f"over-constrained (Grubler mobility {self.mobility}): links "
                + ", ".join(self.link_names),
                self.link_names,
            )
        self.mobility = max(self.mobility, 0)
        self.steps: list = self._decompose(list(prefer_inputs))
        self.inputs: list[Input] = [s for s in self.steps if s.kind == "input"]
        self.dyads: list = [s for s in self.steps if s.kind in DYAD_KINDS]
        self.fourbar: FourBar | None = self._find_fourbar()
        if self.fourbar is not None:
            self._name_fourbar_dyad()
        self._compile()

    def _span(self, link):
        pts = list(self.shape[link].values())
        return max([0.0] + [float(np.linalg.norm(p - q)) for p in pts for q in pts])

    def _validate_links(self):
        for name, sh in self.shape.items():
            if name != self.ground and len(sh) < 2 and name not in self.blocks:
                raise KinematicsError(
                    f"link {name} has fewer than two joints (a moving link needs two)", [name]
                )
            pts = list(sh.items())
            for (j1, p1), (j2, p2) in itertools.combinations(pts, 2):
                if np.linalg.norm(p1 - p2) <= 1e-9 * self.scale:
                    raise KinematicsError(
                        f"link {name}: joints {j1} and {j2} coincide", [name]
                    )

    def _check_connected(self):
        reached = {self.ground}
        frontier = [self.ground]
        while frontier:
            l = frontier.pop()
            slid = [pj.rail if pj.block == l else pj.block for pj in self.prismatic.values()
                    if l in (pj.rail, pj.block)]
            for m in [m for j in self.shape[l] for m in self.joint_links[j]] + slid:
                if m not in reached:
                    reached.add(m)
                    frontier.append(m)
        lost = [l for l in self.link_names if l not in reached]
        if lost:
            raise KinematicsError(
                f"disconnected: links {', '.join(lost)} are not connected to the ground link "
                f"{self.ground}",
                lost,
            )

    def _decompose(self, prefer: list[str]):
        M = self.mobility
        gset = set(self.shape[self.ground])
        moving = [l for l in self.link_names if l != self.ground and l not in self.blocks]
        if M == 0:
            ok, steps, _ = self._try_inputs(())
            if ok:
                return steps
        pivoted = {l for l in moving if gset & set(self.shape[l])}
        combos = sorted(
            itertools.combinations(moving, M),
            key=lambda c: (
                sum(l not in prefer for l in c) if prefer else 0,
                sum(l not in pivoted for l in c),
                [self.lidx[l] for l in c],
            ),
        )
        best: set = set()
        for combo in combos:
            ok, steps, placed = self._try_inputs(combo)
            if ok:
                return steps
            if len(placed) > len(best):
                best = placed
        left = [l for l in self.link_names if l not in best]
        raise KinematicsError(
            f"not solvable by dyads with {M} input(s) (Grubler mobility {M}; an over-constrained "
            f"part or a higher-order loop): links {', '.join(left)} cannot be placed",
            left,
        )

    def _try_inputs(self, combo):
        """DFS over step orders for the input set ``combo``; returns (ok, steps, best placed)."""
        failed: set = set()
        best = [frozenset()]

        def placed_joints(placed):
            return {j for l in placed for j in self.shape[l]}

        def rec(placed: frozenset, remaining: frozenset, steps: list):
            if len(placed) > len(best[0]):
                best[0] = placed
            if len(placed) == len(self.link_names):
                return steps if not remaining else None
            key = (placed, remaining)
            if key in failed:
                return None
            pj = placed_joints(placed)
            unplaced = [l for l in self.link_names if l not in placed]
            on = {l: [j for j in self.shape[l] if j in pj] for l in unplaced}
            options = []
            # dyads
            for ia, A in enumerate(unplaced):
                if A in remaining or len(on[A]) != 1:
                    continue
                for B in unplaced[ia + 1:]:
                    if B in remaining or len(on[B]) != 1:
                        continue
                    P, Q = on[A][0], on[B][0]
                    if P == Q:
                        continue
                    for C in self.shape[A]:
                        if C in self.shape[B] and C not in pj:
                            options.append(("dyad", A, P, B, Q, C))
            options += self._slide_options(placed, remaining, unplaced, on, pj)
            for L in unplaced:
                if L in remaining and len(on[L]) == 1:
                    options.append(("input", L, on[L][0]))
            for opt in options:
                if opt[0] == "dyad":
                    _, A, P, B, Q, C = opt
                    new = [
                        Dyad(C, A, P, B, Q, f"{C}:left"),
                        Rigid(A, (P, C), tuple(j for j in self.shape[A] if j not in (P, C))),
                        Rigid(B, (Q, C), tuple(j for j in self.shape[B] if j not in (Q, C))),
                    ]
                    r = rec(placed | {A, B}, remaining, steps + new)
                elif opt[0] in ("rrp", "rpr"):
                    _, A, P, C = opt
                    pr = self.prismatic[C]
                    q = next(iter(self.shape[pr.rail])) if opt[0] == "rrp" else C
                    new = [Slide(C, A, P, pr.block, q, f"{C}:ahead", opt[0], pr.rail, pr.block),
                           Rigid(A, (P, C) if opt[0] == "rrp" else (P,),
                                 tuple(j for j in self.shape[A] if j not in (P, C)))]
                    r = rec(placed | {A, pr.block}, remaining, steps + new)
                else:
                    _, L, P = opt
                    new = [
                        Input(L, P, self.ground),
                        Rigid(L, (P,), tuple(j for j in self.shape[L] if j != P)),
                    ]
                    r = rec(placed | {L}, remaining - {L}, steps + new)
                if r is not None:
                    return r
            failed.add(key)
            return None

        steps = rec(frozenset([self.ground]), frozenset(combo), [])
        return steps is not None, steps, set(best[0])

    def _slide_options(self, placed, remaining, unplaced, on, pj):
        """RRP and RPR dyads available from the placed links (see :class:`Slide`)."""
        out = []
        for C, pr in self.prismatic.items():
            if pr.block in placed or pr.rail in remaining:
                continue
            if pr.rail in placed and C not in pj:  # RRP: a revolute link at C with one placed joint
                for A in unplaced:
                    if A != pr.block and A not in remaining and C in self.shape[A] and len(on[A]) == 1:
                        out.append(("rrp", A, on[A][0], C))
            elif pr.rail not in placed and C in pj and len(on[pr.rail]) == 1:  # RPR: the rail turns
                out.append(("rpr", pr.rail, on[pr.rail][0], C))
        return out

    def _find_fourbar(self):
        if len(self.link_names) != 4 or len(self.inputs) != 1 or len(self.dyads) != 1:
            return None
        if self.dyads[0].kind != "dyad":
            return None
        inp, dy = self.inputs[0], self.dyads[0]
        g = set(self.shape[self.ground])
        if inp.pivot not in g:
            return None
        crank = inp.link
        # B: the crank's joint used by the dyad
        if dy.p in self.shape[crank] and dy.q in g:
            coupler, B, rocker, D = dy.link_a, dy.p, dy.link_b, dy.q
        elif dy.q in self.shape[crank] and dy.p in g:
            coupler, B, rocker, D = dy.link_b, dy.q, dy.link_a, dy.p
        else:
            return None
        A, C = inp.pivot, dy.joint
        if A == D:
            return None
        sh = self.shape
        lengths = {
            self.ground: float(np.linalg.norm(sh[self.ground][D] - sh[self.ground][A])),
            crank: float(np.linalg.norm(sh[crank][B] - sh[crank][A])),
            coupler: float(np.linalg.norm(sh[coupler][C] - sh[coupler][B])),
            rocker: float(np.linalg.norm(sh[rocker][C] - sh[rocker][D])),
        }
        return FourBar(self.ground, crank, coupler, rocker, A, B, C, D, lengths)

    def _name_fourbar_dyad(self):
        fb = self.fourbar
        dy = self.dyads[0]
        # open <=> cross(D - B, C - B) > 0; the dyad sign is cross(Q - P, C - P)
        plus_is_open = dy.p == fb.B
        name = "open" if plus_is_open else "crossed"
        new = dy._replace(sign_name=name)
        self.steps = [new if s is dy else s for s in self.steps]
        self.dyads = [new]

    def _compile(self):
        """Numeric data per step."""
        self.compiled = []
        for st in self.steps:
            if st.kind == "input":
                self.compiled.append(("input", self.lidx[st.link], self.inputs.index(st)))
            elif st.kind == "dyad":
                sa, sb = self.shape[st.link_a], self.shape[st.link_b]
                va = sa[st.joint] - sa[st.p]
                vb = sb[st.joint] - sb[st.q]
                self.compiled.append(
                    (
                        "dyad",
                        self.dyads.index(st),
                        self.jidx[st.p],
                        self.jidx[st.q],
                        self.jidx[st.joint],
                        float(np.hypot(*va)),
                        float(np.hypot(*vb)),
                        self.lidx[st.link_a],
                        self.lidx[st.link_b],
                        float(math.atan2(va[1], va[0])),
                        float(math.atan2(vb[1], vb[0])),
                    )
                )
            elif st.kind in ("rrp", "rpr"):
                self.compiled.append(self._compile_slide(st))
            else:
                sh = self.shape[st.link]
                targets = []
                for j in st.joints:
                    srcs = []
                    for b in st.base:
                        v = sh[j] - sh[b]
                        srcs.append((self.jidx[b], v, float(np.hypot(*v)), float(math.atan2(v[1], v[0]))))
                    targets.append((self.jidx[j], srcs))
                self.compiled.append(("rigid", self.lidx[st.link], targets))
        # a block's frame angle is its rail's (block frames are parallel to their rails')
        self.block_refs = [(self.lidx[pr.block], self.lidx[pr.rail]) for pr in self.prismatic.values()]
        # reference pair for link_angles: first two joints of each shape
        self.angle_refs = []
        for l in self.link_names:
            js = list(self.shape[l])
            if len(js) >= 2 and l not in self.blocks:
                v = self.shape[l][js[1]] - self.shape[l][js[0]]
                self.angle_refs.append((self.jidx[js[0]], self.jidx[js[1]], math.atan2(v[1], v[0])))
            else:
                self.angle_refs.append(None)

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def n_dyads(self) -> int:
        return len(self.dyads)

    def _compile_slide(self, st):
        """("rrp", i, jp, jc, a, la, alpha_a, lr, jr, r_loc, a0, u, smin, smax, lb) or
        ("rpr", i, jq, jc, lr, q_loc, a0, u, smin, smax, lb): rail-frame axis a0 + s u (unit u)."""
        pr = self.prismatic[st.joint]
        a0 = np.asarray(pr.axis[0], float)
        a1 = np.asarray(pr.axis[1], float)
        u = (a1 - a0) / float(np.hypot(*(a1 - a0)))
        lo, hi = (float(v) for v in pr.stroke)
        i = self.dyads.index(st)
        lr, lb = self.lidx[pr.rail], self.lidx[pr.block]
        if st.kind == "rrp":
            sa = self.shape[st.link_a]
            va = sa[st.joint] - sa[st.p]
            jr = st.q
            return ("rrp", i, self.jidx[st.p], self.jidx[st.joint], float(np.hypot(*va)), self.lidx[st.link_a],
                    float(math.atan2(va[1], va[0])), lr, self.jidx[jr], self.shape[pr.rail][jr], a0, u, lo, hi, lb)
        return ("rpr", i, self.jidx[st.p], self.jidx[st.joint], lr, self.shape[pr.rail][st.p], a0, u, lo, hi, lb)

    def slide_axis(self, i: int):
        """(rail link index, unit axis direction in the rail's frame) of slide dyad ``i``."""
        c = [x for x in self.compiled if x[0] in DYAD_KINDS][i]
        return (c[7], c[11]) if c[0] == "rrp" else (c[4], c[7])

    def dyad_lengths(self, i: int):
        c = [x for x in self.compiled if x[0] in DYAD_KINDS][i]
        return (c[5], c[6]) if c[0] == "dyad" else ((c[4], 0.0) if c[0] == "rrp" else (0.0, 0.0))
