"""The output-point accuracy model (issue 12): the output point's deviation from its nominal
path, from joint placement errors and joint clearance, as a proved worst case and by Monte Carlo.

The model (README "Accuracy"):

* **As built.** Each joint's centre is its nominal position ``W_j`` in the build pose (machine frame,
  on the bed) plus an error ``e_j`` in its tolerance region scaled by the field at ``W_j``. Every link
  is then rigid with the geometry it was built with: in the link's nominal build frame its joints sit at
  ``s_l[j] + R(-Phi_l) e_j`` (``Phi_l`` the link's angle in the build pose); the output point, link
  material and no joint, keeps its local coordinates ``at`` in that frame (so relative to the built
  joints it moves).
* **In use.** At a joint where links ``a`` (the ground if it carries the joint, else the first link in
  spec order: the reference) and ``b`` meet, ``b``'s copy of the joint sits at ``a``'s plus an offset
  ``delta`` with ``|delta| <= c``, the joint's radial clearance (``fabrication.joint.radial_clearance``
  for pins, the insert fit of the process data for SDM), expressed in the ground frame.
* **Input.** The angle ``theta`` of the input link relative to the ground link is the angle between
  their built first-joint-to-second-joint lines, as designed (``theta`` plus the designed angle between
  those lines; for binary links simply the angle between them).
* **Deviation** at ``theta``: ``|Y'(theta) - Y(theta)|`` with ``Y`` the point in the ground link's frame
  (origin at its first joint, x towards its second), built (``Y'``, the built ground's joints) and as
  designed (``Y``), on the build pose's circuit (the dyad branch signs of the build pose).

**Worst case** (:meth:`AccuracyModel.worst_case`): the range is cut into cells of width ``h``. At each
cell centre the loop-closure equations ``G(q, p, theta) = 0`` (``q``: every moving link's angle and
origin, ``p``: every placement error and clearance offset) are differentiated exactly (implicit
differentiation); the first-order deviation ``J p`` is maximised over the admissible errors by support
functions, ``max_u sum_j h_Rj(J_j^T u) + sum_k c_k |J_k^T u|``, over ``n_dirs`` directions ``u``, divided
by ``cos(pi / n_dirs)`` (a support function sampled every ``2 pi / n_dirs`` is within that factor of its
maximum). The remainder is bounded rigorously for every ``theta`` of the cell and every admissible error:
the second-order terms of each constraint (``|R(x + d) - R(x) - R'(x) d| <= d^2 / 2``,
``|R(x + d) - R(x)| <= |d|``, the Hessian of ``atan2`` at distance ``r`` has norm ``1 / r^2``) are pushed
through ``|G_q^-1|`` to a box of link-angle bounds that maps into itself (a contraction, checked; a cell
that is not, near a toggle, is refused), then through the output map as convex sets (segments whose
sign is known, symmetric segments, discs) whose support functions are added to the first order's
direction by direction before the maximum over directions. No sampling in ``theta``
is trusted: the linearisation at the cell centre covers the whole cell (the ``theta`` cross terms are in
the remainder). ``lower_bound_mm`` solves the built linkage exactly with the extreme errors of the
first-order maximiser at every cell centre: an admissible error, so a true lower bound.

**Monte Carlo** (:meth:`AccuracyModel.monte_carlo`): placement errors uniform in their scaled regions
(area-uniform; a measured point set's points equiprobable), each clearance offset uniform in its disc,
**one draw per sample held fixed in the ground frame for the whole motion** (a load of constant
direction); every sample's built linkage is solved exactly at every angle of a grid over the range; the
statistics are of each sample's largest deviation over the grid.

This module is the model alone, from a mechanism, a build pose and the joints' clearances given as
data (the optimizer's accuracy objective uses it, and reads no process data); :mod:`pipeline.accuracy`
resolves the clearances from the fabrication and writes the figures.

numpy only; errors are :class:`AccuracyError` (a :class:`~pipeline.errors.PipelineError`)."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import PipelineError

__all__ = ["AccuracyError", "AccuracyModel", "WorstCase", "MonteCarlo", "PoseTerms", "build_model", "sample_region"]


class AccuracyError(PipelineError):
    """The accuracy of this mechanism cannot be computed or certified (``obj``: what and where)."""


def _rot(c, s, v):
    """Rotate vectors v (..., 2) by angles given as cos c, sin s (broadcasting)."""
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def _R(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def _perp(v):
    """J v: v turned by +90 degrees (..., 2)."""
    return np.stack([-v[..., 1], v[..., 0]], -1)


def sample_region(region: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points (n, 2) uniform in ``region`` (area-uniform; a point set's points equiprobable)."""
    from .regions import BoxRegion, EllipseRegion, PointsRegion

    if isinstance(region, BoxRegion):
        p = rng.uniform(-1.0, 1.0, (n, 2)) * np.array([region.hx, region.hy])
        return p @ _R(region.angle).T if region.angle else p
    if isinstance(region, EllipseRegion):
        r, t = np.sqrt(rng.uniform(0.0, 1.0, n)), rng.uniform(0.0, 2 * math.pi, n)
        p = np.stack([region.a * r * np.cos(t), region.b * r * np.sin(t)], -1)
        return p @ _R(region.angle).T if region.angle else p
    if isinstance(region, PointsRegion):  # every measured point, also those the reduction dropped
        h = np.asarray(region.measured, float)
        return h[rng.integers(0, len(h), n)]
    tris = []
    for piece in region.convex_pieces():
        piece = np.asarray(piece, float)
        tris += [(piece[0], piece[i], piece[i + 1]) for i in range(1, len(piece) - 1)]
    T = np.array(tris)  # (m, 3, 2)
    u, v = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    area = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
    k = rng.choice(len(T), n, p=area / area.sum())
    a, b = rng.uniform(0.0, 1.0, (2, n))
    flip = a + b > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    return T[k, 0] + a[:, None] * (T[k, 1] - T[k, 0]) + b[:, None] * (T[k, 2] - T[k, 0])


@dataclass(frozen=True)
class WorstCase:
    """A proved upper bound of the deviation over the range and every admissible error (mm).

    ``bound_mm`` = max over cells of ``first_order + remainder``; ``worst_at_deg`` the centre of the
    cell attaining it; per cell: ``theta_deg`` (centres), ``first_order``, ``remainder``; ``n_dirs``,
    ``cell_deg`` the discretisation (both inside the bound, not beside it)."""

    bound_mm: float
    worst_at_deg: float
    first_order_mm: float
    remainder_mm: float
    theta_deg: np.ndarray
    first_order: np.ndarray
    remainder: np.ndarray
    directions: np.ndarray  # (K, 2) maximising direction of the first-order deviation per cell
    n_dirs: int
    cell_deg: float


@dataclass(frozen=True)
class MonteCarlo:
    """Per-sample largest deviation over ``theta_deg`` (``per_sample`` (N,) mm) and its statistics."""

    samples: int
    seed: int
    theta_deg: np.ndarray
    per_sample: np.ndarray
    curves: dict = field(default_factory=dict)  # p50 / p95 / p997 / max of the deviation per angle

    def quantile(self, q: float) -> float:
        return float(np.quantile(self.per_sample, q))


@dataclass(frozen=True)
class _RemSet:
    """A convex set of 2D vectors per cell: a disc ``radius`` (K,) + segments [0, w] (``seg``, (K, 2)
    each) + symmetric segments [-w, w] (``sym``) + images ``blk`` (K, 2, 2) of discs of radius r (K,)."""

    radius: np.ndarray
    seg: list
    sym: list
    discs: list

    def support(self, U: np.ndarray) -> np.ndarray:
        """h(u) (K, M) for directions U (M, 2)."""
        h = np.repeat(self.radius[:, None], len(U), 1)
        for w in self.seg:
            h += np.maximum(w @ U.T, 0.0)
        for w in self.sym:
            h += np.abs(w @ U.T)
        for blk, r in self.discs:
            V = (U[None] @ blk)
            h += r[:, None] * np.hypot(V[..., 0], V[..., 1])
        return h

    def bound(self) -> np.ndarray:
        """max |z| over the set (K,) (by norms)."""
        out = self.radius.copy()
        for w in self.seg + self.sym:
            out += np.hypot(w[:, 0], w[:, 1])
        for blk, r in self.discs:
            out += r * np.sqrt((blk ** 2).sum((1, 2)))
        return out


class AccuracyModel:
    """The built mechanism's perturbation model at one build pose.

    ``lk``: the nominal :class:`~pipeline.kinematics.Linkage` (one input, driven relative to the
    ground); ``branches``: the build pose's dyad signs; ``positions``: the build pose on the bed
    ``{joint: (x, y)}``; ``regions``: each joint's tolerance region already scaled by the field at its
    build position; ``clearance``: each joint's radial clearance (mm); ``link``, ``at``: the output
    point in the link's ``shape`` coordinates; ``range_deg``: the input range."""

    def __init__(self, lk: Any, branches: Sequence[int], positions: Mapping[str, Sequence[float]],
                 regions: Mapping[str, Any], clearance: Mapping[str, float], link: str,
                 at: Sequence[float], range_deg: Sequence[float]):
        if lk.n_inputs != 1:
            raise AccuracyError(f"accuracy needs one input (this linkage has {lk.n_inputs})",
                                [i.link for i in lk.inputs])
        if link not in lk.link_names:
            raise AccuracyError(f"accuracy.point.link: unknown link {link!r}", link)
        self.lk, self.br = lk, lk.as_branches(branches)
        self.ground, self.inp = lk.ground, lk.inputs[0].link
        self.out, self.at = link, np.asarray(at, float).reshape(2)
        self.range_deg = (float(range_deg[0]), float(range_deg[1]))
        self.joints = list(lk.joints)
        self.ji = {j: i for i, j in enumerate(self.joints)}
        self.shape = {l: {j: np.asarray(v, float) for j, v in lk.shape[l].items()} for l in lk.link_names}
        self.regions = {j: regions[j] for j in self.joints}
        self.rho = np.array([float(regions[j].circumradius) for j in self.joints])
        W = {j: np.asarray(positions[j], float) for j in self.joints}
        self.positions = {j: (float(w[0]), float(w[1])) for j, w in W.items()}
        self.Phi, self.first2, self.alpha = {}, {}, {}
        for l in lk.link_names:
            js = list(self.shape[l])
            if len(js) < 2:
                raise AccuracyError(f"link {l} has one joint: its frame is undefined", l)
            vs = self.shape[l][js[1]] - self.shape[l][js[0]]
            vw = W[js[1]] - W[js[0]]
            self.first2[l] = (js[0], js[1])
            self.alpha[l] = math.atan2(vs[1], vs[0])
            self.Phi[l] = math.atan2(vw[1], vw[0]) - self.alpha[l]
        # clearance offsets: at each joint, every link but the reference (ground first, else spec order)
        self.ref, self.offsets = {}, []
        for j in self.joints:
            ls = list(lk.joint_links[j])
            if self.ground in ls:
                ls = [self.ground] + [l for l in ls if l != self.ground]
            self.ref[j] = ls[0]
            self.offsets += [(j, ls[0], b, float(clearance.get(j, 0.0))) for b in ls[1:]]
        self.oi = {(j, b): k for k, (j, _, b, _) in enumerate(self.offsets)}
        #: (joint, link) for every link at every joint: the placement error as each link is built with it
        self.incidences = [(j, l) for j in self.joints for l in lk.joint_links[j]]
        self.c = np.array([o[3] for o in self.offsets])
        self.moving = [l for l in lk.link_names if l != self.ground]
        self._turned = {self.out} | {st.link for st in lk.steps if st.kind == "rigid"}
        self.mi = {l: k for k, l in enumerate(self.moving)}
        self.n = 3 * len(self.moving)
        self.P = 2 * len(self.joints) + 2 * len(self.offsets)
        if 2 * len(self.offsets) + 1 != self.n:
            raise AccuracyError("the loop-closure equations are not square (mobility is not 1)", lk.link_names)

    # -- exact solve of built linkages ------------------------------------------------------------
    def built_shapes(self, e: np.ndarray) -> dict:
        """{link: {joint: (N, 2)}} the built links' local joint coordinates for placement errors e (N, J, 2)."""
        out = {}
        for l, sh in self.shape.items():
            Rt = _R(-self.Phi[l]).T
            out[l] = {j: v + e[:, self.ji[j]] @ Rt for j, v in sh.items()}
        return out

    def point(self, theta: np.ndarray, e: np.ndarray | None = None, d: np.ndarray | None = None) -> np.ndarray:
        """The output point (N, K, 2) in the built ground link's frame, solved exactly, for input angles
        theta (K,) rad (or (N, K): each sample at its own angles), placement errors e (N, J, 2) (machine
        frame) and clearance offsets d (N, O, 2) (ground frame). NaN where the built linkage does not
        close on the build's branch."""
        Y = self._point(theta, e, d)
        return np.stack([Y.real, Y.imag], -1)

    def _point(self, theta, e=None, d=None) -> np.ndarray:
        """:meth:`point` as complex numbers (N, K): positions x + iy, rotations unit complex numbers."""
        N = 1 if e is None else e.shape[0]
        if e is None:
            e = np.zeros((N, len(self.joints), 2))
        sp = {l: {j: (v[:, 0] + 1j * v[:, 1])[:, None] for j, v in sh.items()}
              for l, sh in self.built_shapes(e).items()}
        dc = None if d is None else (d[..., 0] + 1j * d[..., 1])[:, :, None]  # (N, O, 1)
        theta = np.asarray(theta, float)
        th = np.exp(1j * theta) if theta.ndim == 2 else np.exp(1j * theta)[None, :]  # (N, K) or (1, K)

        def off(j, l):
            k = self.oi.get((j, l))
            return 0.0 if (k is None or dc is None) else dc[:, k]

        def unit(z):
            return z / np.abs(z)

        def dirn(l):
            j0, j1 = self.first2[l]
            return unit(sp[l][j1] - sp[l][j0])

        g = self.ground
        X = {j: v for j, v in sp[g].items()}
        rot = {g: 1.0}
        for st in self.lk.steps:
            if st.kind == "input":
                # built input-to-ground angle as designed: rot = theta * (designed / built) relative angle
                o = np.exp(1j * (self.alpha[st.link] - self.alpha[g])) * dirn(g) / dirn(st.link)
                rot[st.link] = th * o
            elif st.kind == "dyad":
                i = self.lk.dyads.index(st)
                la, lb, jc = st.link_a, st.link_b, st.joint
                va, vb = sp[la][jc] - sp[la][st.p], sp[lb][jc] - sp[lb][st.q]
                a, b = np.abs(va), np.abs(vb)
                P = X[st.p] + off(st.p, la) - off(jc, la)
                Q = X[st.q] + off(st.q, lb) - off(jc, lb)
                D = Q - P
                dd = np.abs(D)
                x = (a * a - b * b + dd * dd) / (2 * dd)
                with np.errstate(invalid="ignore"):
                    h = np.sqrt(a * a - x * x)  # NaN where the built dyad does not close
                C = P + (D / dd) * (x + (1j * self.br[i]) * h)
                X[jc] = C
                for l, base, v, r in ((la, P, va, a), (lb, Q, vb, b)):
                    if l in self._turned:  # else its angle places nothing later
                        rot[l] = (C - base) * np.conj(v) / (r * r)
            else:
                jb = st.base[0]
                base = X[jb] + off(jb, st.link)
                for jt in st.joints:
                    X[jt] = base + rot[st.link] * (sp[st.link][jt] - sp[st.link][jb]) - off(jt, st.link)
        o = self.out
        j0 = self.first2[o][0]
        Xo = X[j0] + off(j0, o) + rot[o] * ((self.at[0] + 1j * self.at[1]) - sp[o][j0])
        g0, _ = self.first2[g]
        return (Xo - sp[g][g0]) * np.conj(dirn(g))

    def _deviation_real(self, theta: np.ndarray, e: np.ndarray, d: np.ndarray, Y0: np.ndarray) -> np.ndarray:
        """:meth:`deviation` (N, K) for angles theta (K,), errors e (N, J, 2), d (N, O, 2) and the nominal
        point Y0 (K,) complex, in real arithmetic: every (N, K) quantity a pair of float64 arrays, every
        per-sample constant (N, 1) computed once. The same linkage as :meth:`_point`, solved directly in
        the built ground's frame (origin its first joint, x along it: the rigid motion that
        :meth:`_point` applies last, applied to the ground's joints and the offsets first), with each
        link's rotation kept as a product ``V k`` of an (N, K) and a per-sample factor (multiplied out
        only where a point needs it) and the dyad's closure in ``1 / |D|^2``; equal to it to rounding."""
        sh = self.built_shapes(e)
        sp = {l: {j: (v[:, :1], v[:, 1:]) for j, v in s_.items()} for l, s_ in sh.items()}

        def mul(a, b):
            return a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0]

        def dirn(l):  # unit first-to-second-joint vector (N, 1) of the built link
            j0, j1 = self.first2[l]
            vx, vy = sp[l][j1][0] - sp[l][j0][0], sp[l][j1][1] - sp[l][j0][1]
            r = np.hypot(vx, vy)
            return vx / r, vy / r

        g = self.ground
        g0, _ = self.first2[g]
        ug = dirn(g)
        cg = (ug[0], -ug[1])  # into the built ground's frame
        dx, dy = mul((d[..., 0], d[..., 1]), cg)

        def off(j, l):
            k = self.oi.get((j, l))
            return (0.0, 0.0) if k is None else (dx[:, k:k + 1], dy[:, k:k + 1])

        X = {j: mul((v[0] - sp[g][g0][0], v[1] - sp[g][g0][1]), cg) for j, v in sp[g].items()}
        rot = {g: ((1.0, 0.0), cg)}  # rotation = V * k: V (N, K) or (1, K), k (N, 1)
        th = (np.cos(theta)[None], np.sin(theta)[None])

        def turn(l, v):  # rot[l] v for a per-sample vector v (N, 1)
            V, k = rot[l]
            return mul(V, mul(k, v))

        for st in self.lk.steps:
            if st.kind == "input":
                ul = dirn(st.link)
                da = self.alpha[st.link] - self.alpha[g]
                # built input-to-ground angle as designed: theta * (designed / built) relative angle
                rot[st.link] = (th, mul((math.cos(da), math.sin(da)), (ul[0], -ul[1])))  # ug cg = 1
            elif st.kind == "dyad":
                i = self.lk.dyads.index(st)
                la, lb, jc = st.link_a, st.link_b, st.joint
                va = (sp[la][jc][0] - sp[la][st.p][0], sp[la][jc][1] - sp[la][st.p][1])
                vb = (sp[lb][jc][0] - sp[lb][st.q][0], sp[lb][jc][1] - sp[lb][st.q][1])
                a2, b2 = va[0] ** 2 + va[1] ** 2, vb[0] ** 2 + vb[1] ** 2
                o1, o2, o3, o4 = off(st.p, la), off(jc, la), off(st.q, lb), off(jc, lb)
                P = (X[st.p][0] + (o1[0] - o2[0]), X[st.p][1] + (o1[1] - o2[1]))
                Q = (X[st.q][0] + (o3[0] - o4[0]), X[st.q][1] + (o3[1] - o4[1]))
                Dx, Dy = Q[0] - P[0], Q[1] - P[1]
                r = 1.0 / (Dx * Dx + Dy * Dy)
                xs = (0.5 * (a2 - b2)) * r + 0.5  # x / |D|, x = (a^2 - b^2 + |D|^2) / (2 |D|)
                with np.errstate(invalid="ignore"):
                    hs = np.sqrt(a2 * r - xs * xs)  # h / |D|; NaN where the built dyad does not close
                if self.br[i] < 0:
                    hs = -hs
                u = (Dx * xs - Dy * hs, Dx * hs + Dy * xs)  # C - P
                C = (P[0] + u[0], P[1] + u[1])
                X[jc] = C
                for l, rel, v, r2 in ((la, u, va, a2), (lb, None, vb, b2)):
                    if l in self._turned:  # else its angle places nothing later
                        rel = rel if rel is not None else (C[0] - Q[0], C[1] - Q[1])
                        rot[l] = (rel, (v[0] / r2, -v[1] / r2))
            else:
                jb = st.base[0]
                ob = off(jb, st.link)
                base = (X[jb][0] + ob[0], X[jb][1] + ob[1])
                for jt in st.joints:
                    w = turn(st.link, (sp[st.link][jt][0] - sp[st.link][jb][0], sp[st.link][jt][1] - sp[st.link][jb][1]))
                    ot = off(jt, st.link)
                    X[jt] = (w[0] + (base[0] - ot[0]), w[1] + (base[1] - ot[1]))
        o = self.out
        j0 = self.first2[o][0]
        oo = off(j0, o)
        w = turn(o, (self.at[0] - sp[o][j0][0], self.at[1] - sp[o][j0][1]))
        ex = w[0] + X[j0][0]
        ex += oo[0] - Y0.real[None]
        ey = w[1] + X[j0][1]
        ey += oo[1] - Y0.imag[None]
        return np.hypot(ex, ey, out=ex)

    def deviation(self, theta: np.ndarray, e: np.ndarray | None = None, d: np.ndarray | None = None,
                  nominal: np.ndarray | None = None) -> np.ndarray:
        """|built - designed| (N, K) mm at theta (K,) rad; ``nominal`` = :meth:`point` with no error."""
        Y0 = self._point(theta) if nominal is None else nominal[..., 0] + 1j * nominal[..., 1]
        return np.abs(self._point(theta, e, d) - Y0)

    # -- exact first-order sensitivities ---------------------------------------------------------
    def linearize(self, theta: np.ndarray, split: bool = False) -> dict:
        """At input angles theta (K,) rad: the loop-closure Jacobians (``Gq`` (K, n, n), ``Gp`` (K, n, P),
        ``Gth`` (K, n)), ``Ginv``, the sensitivities of the point in the ground frame ``Jp`` (K, 2, P)
        and ``Jth`` (K, 2), of the point before the ground frame's rotation ``JZ``, ``JZth``, the
        lever ``Z`` (K, 2), the nominal link angles; exact (implicit differentiation).

        ``split``: the placement columns are per incidence (joint j, link l) of :attr:`incidences`, for
        the error in link l's build frame (``R(-Phi_l) e_j``), so they do not depend on the build pose:
        the machine-frame sensitivity of joint j is ``sum_l Jp[:, :, (j, l)] R(-Phi_l)``."""
        lk, K = self.lk, len(theta)
        sol = lk.solve(np.asarray(theta, float)[:, None], self.br)
        if not np.all(sol.ok):
            bad = float(np.degrees(np.asarray(theta)[~np.asarray(sol.ok)][0]))
            raise AccuracyError(f"the linkage does not close at input {bad:.6g} deg on the build's branch",
                                self.range_deg)
        ang = sol.ang
        phi = {l: ang[:, lk.lidx[l]] for l in lk.link_names}
        n, J = self.n, len(self.joints)
        inc = {ji: k for k, ji in enumerate(self.incidences)}
        ne = len(inc) if split else J  # placement columns: per incidence or per joint

        def ecol(j, l):
            return 2 * (inc[(j, l)] if split else self.ji[j])

        def frame(l):  # R(-Phi_l), or the identity when split (the rotation is the caller's)
            return np.eye(2) if split else _R(-self.Phi[l])

        P = 2 * ne + 2 * len(self.offsets)
        Gq, Gp, Gth = np.zeros((K, n, n)), np.zeros((K, n, P)), np.zeros((K, n))
        I2 = np.eye(2)
        r = 0
        for k, (j, a, b, _) in enumerate(self.offsets):
            for l, sg in ((b, 1.0), (a, -1.0)):
                jj = ecol(j, l)
                cs, sn = np.cos(phi[l]), np.sin(phi[l])
                if l != self.ground:
                    m = 3 * self.mi[l]
                    Rs = _rot(cs, sn, self.shape[l][j])
                    Gq[:, r:r + 2, m] += sg * _perp(Rs)
                    Gq[:, r:r + 2, m + 1:m + 3] += sg * I2
                dphi = phi[l] - (0.0 if split else self.Phi[l])
                c2, s2 = np.cos(dphi), np.sin(dphi)
                Gp[:, r:r + 2, jj:jj + 2] += sg * np.stack([np.stack([c2, -s2], -1), np.stack([s2, c2], -1)], -2)
            Gp[:, r:r + 2, 2 * ne + 2 * k:2 * ne + 2 * k + 2] -= I2
            r += 2
        Gq[:, r, 3 * self.mi[self.inp]] = 1.0
        Gth[:, r] = -1.0
        for l, sg in ((self.inp, 1.0), (self.ground, -1.0)):
            row, j0, j1 = self._angle_row(l, frame(l))
            Gp[:, r, ecol(j1, l):ecol(j1, l) + 2] += sg * row
            Gp[:, r, ecol(j0, l):ecol(j0, l) + 2] -= sg * row
        try:
            Ginv = np.linalg.inv(Gq)
        except np.linalg.LinAlgError:
            raise AccuracyError("the loop-closure Jacobian is singular (a toggle) in the range",
                                self.range_deg) from None
        M, Mth = -Ginv @ Gp, -(Ginv @ Gth[..., None])[..., 0]
        # the point: Z = X - O_g in the nominal ground frame; Y = R(-alpha'_g) Z
        o, g = self.out, self.ground
        g0, _ = self.first2[g]
        Zq, Zp = np.zeros((K, 2, n)), np.zeros((K, 2, P))
        if o != g:
            m = 3 * self.mi[o]
            Rat = _rot(np.cos(phi[o]), np.sin(phi[o]), self.at)
            Zq[:, :, m] = _perp(Rat)
            Zq[:, :, m + 1:m + 3] = I2
            X = Rat + self._origin(sol, o, phi[o])
        else:
            X = np.broadcast_to(self.at, (K, 2))
            jo = self.first2[o][0]  # on the ground the point keeps its place relative to the frame
        Zp[:, :, ecol(g0, g):ecol(g0, g) + 2] -= frame(g)
        Z = X - self.shape[g][g0]
        JZ, JZth = Zq @ M + Zp, np.einsum("kan,kn->ka", Zq, Mth)
        Rg = _R(-self.alpha[g])
        row, gj0, gj1 = self._angle_row(g, frame(g))
        dal = np.zeros(P)
        dal[ecol(gj1, g):ecol(gj1, g) + 2] += row
        dal[ecol(gj0, g):ecol(gj0, g) + 2] -= row
        RZ = Z @ Rg.T
        Jp = np.einsum("ab,kbp->kap", Rg, JZ) - _perp(RZ)[:, :, None] * dal[None, None, :]
        Jth = JZth @ Rg.T
        # the placement columns the remainder reads: (joint, first column)
        ecols = ([(j, ecol(j, l)) for (j, l) in self.incidences] if split else
                 [(j, ecol(j, None)) for j in self.joints])
        return dict(theta=np.asarray(theta, float), Gq=Gq, Gp=Gp, Gth=Gth, Ginv=Ginv, M=M, Mth=Mth, Jp=Jp, Jth=Jth, JZ=JZ, JZth=JZth, Zq=Zq,
                    Z=Z, phi=phi, dal=dal, ecols=ecols, c0=2 * ne, dal_norm=float(np.hypot(*row)))

    def _origin(self, sol, l, phi_l):
        j0 = self.first2[l][0]
        p0 = sol.pos[:, self.lk.jidx[j0]]
        return p0 - _rot(np.cos(phi_l), np.sin(phi_l), self.shape[l][j0])

    def _angle_row(self, l, frame=None):
        """d alpha'_l / d e_{j1} (2,) (minus that for e_{j0}): the built first-to-second-joint angle
        (``frame``: the map from the error to the link's build frame, default ``R(-Phi_l)``)."""
        j0, j1 = self.first2[l]
        v = self.shape[l][j1] - self.shape[l][j0]
        grad = np.array([-v[1], v[0]]) / float(v @ v)
        return grad @ (_R(-self.Phi[l]) if frame is None else frame), j0, j1

    def _atan_rem(self, l, rho):
        """Bound on the second-order remainder of link l's built angle alpha'_l (rad)."""
        j0, j1 = self.first2[l]
        v = self.shape[l][j1] - self.shape[l][j0]
        w, L = rho[self.ji[j0]] + rho[self.ji[j1]], float(np.hypot(*v))
        return 0.0 if w == 0 else (0.5 * w * w / (L - w) ** 2 if w < L else math.inf)

    # -- the proved worst case -------------------------------------------------------------------
    def _sym_support(self, j, V):
        """max(h_Rj(v), h_Rj(-v)) for v (..., 2): the largest |<e, v>| over the region."""
        R = self.regions[j]
        return np.maximum(R.support(V), R.support(-V))

    def first_order(self, Jp: np.ndarray, use_e: bool, use_c: bool, n_dirs: int):
        """The support function (K, n_dirs) of the first-order deviations {Jp p} over the admissible
        errors, at the directions U (n_dirs, 2) (offset half a step from the axes)."""
        t = (np.arange(n_dirs) + 0.5) * (2 * math.pi / n_dirs)
        U = np.stack([np.cos(t), np.sin(t)], -1)  # (M, 2)
        K = Jp.shape[0]
        tot = np.zeros((K, n_dirs))
        J = len(self.joints)
        if use_e:
            for j in self.joints:
                A = Jp[:, :, 2 * self.ji[j]:2 * self.ji[j] + 2]  # (K, 2, 2)
                tot += self.regions[j].support((U[None] @ A))
        if use_c:
            for k, c in enumerate(self.c):
                if c > 0:
                    B = Jp[:, :, 2 * J + 2 * k:2 * J + 2 * k + 2]
                    V = (U[None] @ B)
                    tot += c * np.hypot(V[..., 0], V[..., 1])
        return tot, U

    def remainder(self, lin: dict, half: float, use_e: bool, use_c: bool, max_iter: int = 200) -> "_RemSet":
        """Proved enclosure of D - Jp p over every admissible error and |theta - centre| <= half (rad):
        the built configuration's remainder (as sets) plus the nominal's (in norm; see the module doc)."""
        r1 = _remainder_set(self, lin, half, use_e, use_c, max_iter)
        if use_e or use_c:
            r0 = _remainder_set(self, lin, half, False, False, max_iter)
            r1 = _RemSet(r1.radius + r0.bound(), r1.seg, r1.sym, r1.discs)
        return r1

    def cells(self, cell_deg: float) -> tuple[np.ndarray, float]:
        """Cell centres (K,) rad covering the range, and the half width (rad)."""
        lo, hi = self.range_deg
        K = max(1, int(math.ceil((hi - lo) / cell_deg - 1e-9)))
        h = (hi - lo) / K
        return np.radians(lo + (np.arange(K) + 0.5) * h), math.radians(h / 2)

    def worst_case(self, use_e: bool = True, use_c: bool = True, cell_deg: float = 0.5,
                   n_dirs: int = 128) -> WorstCase:
        """Proved upper bound of the deviation over the whole range (placement errors if ``use_e``,
        clearance if ``use_c``)."""
        th, half = self.cells(cell_deg)
        lin = self.linearize(th)
        h1, U = self.first_order(lin["Jp"], use_e, use_c, n_dirs)
        h = h1 + self.remainder(lin, half, use_e, use_c).support(U)
        # a support function sampled every 2 pi / n_dirs is within cos(pi / n_dirs) of its maximum
        K, scale = len(th), 1.0 / math.cos(math.pi / n_dirs)
        best = np.argmax(h, 1)
        tot, f1 = h[np.arange(K), best] * scale, h1.max(1) * scale
        k = int(np.argmax(tot))
        return WorstCase(float(tot[k]), float(np.degrees(th[k])), float(f1[k]), float(tot[k] - f1[k]),
                         np.degrees(th), f1, tot - f1, U[np.argmax(h1, 1)], n_dirs, float(np.degrees(2 * half)))

    def pose_terms(self, smax: float = 1.0, cell_deg: float = 0.5, n_dirs: int = 128) -> "PoseTerms":
        """The worst case's pose-independent decomposition (:class:`PoseTerms`) for build poses whose
        field scales are at most ``smax`` (the regions as given to this model are the unscaled ones)."""
        th, half = self.cells(cell_deg)
        lin = self.linearize(th, split=True)
        t = (np.arange(n_dirs) + 0.5) * (2 * math.pi / n_dirs)
        U = np.stack([np.cos(t), np.sin(t)], -1)
        Jp = lin["Jp"]
        W = np.stack([np.einsum("kab,ma->kmb", Jp[:, :, c:c + 2], U) for _, c in lin["ecols"]])  # (NI, K, M, 2)
        cst = np.zeros((len(th), n_dirs))
        for k, c in enumerate(self.c):
            if c > 0:
                V = np.einsum("kab,ma->kmb", Jp[:, :, lin["c0"] + 2 * k:lin["c0"] + 2 * k + 2], U)
                cst += c * np.hypot(V[..., 0], V[..., 1])
        lin["rho"] = self.rho * float(smax)
        cst += self.remainder(lin, half, True, True).support(U)
        return PoseTerms(self, th, U, W, cst, float(smax))

    def extreme_errors(self, Jp: np.ndarray, U: np.ndarray, use_e: bool = True, use_c: bool = True):
        """The admissible errors (K, J, 2), (K, O, 2) maximising <u, Jp p> for each u (K, 2)."""
        K, J = U.shape[0], len(self.joints)
        e, d = np.zeros((K, J, 2)), np.zeros((K, len(self.offsets), 2))
        if use_e:
            for j in self.joints:
                jj = 2 * self.ji[j]
                v = np.einsum("kab,ka->kb", Jp[:, :, jj:jj + 2], U)
                e[:, self.ji[j]] = self.regions[j].support_point(v)
        if use_c:
            for k, c in enumerate(self.c):
                v = np.einsum("kab,ka->kb", Jp[:, :, 2 * J + 2 * k:2 * J + 2 * k + 2], U)
                nv = np.hypot(v[:, 0], v[:, 1])
                d[:, k] = c * v / np.where(nv > 0, nv, 1.0)[:, None]
        return e, d

    def lower_bound(self, wc: WorstCase, use_e: bool = True, use_c: bool = True) -> tuple[float, float]:
        """(deviation, angle deg): the exact deviation of the first-order maximiser's extreme errors
        (and of their opposites), solved at every cell centre; an admissible error, so a lower bound."""
        th = np.radians(wc.theta_deg)
        lin = self.linearize(th)
        best, at = 0.0, float(wc.worst_at_deg)
        Y0 = self.point(th)[0]
        for U in (wc.directions, -wc.directions):
            e, d = self.extreme_errors(lin["Jp"], U, use_e, use_c)
            Y = self.point(th[:, None], e, d)[:, 0]  # each cell's errors at its own angle
            dev = np.hypot(Y[:, 0] - Y0[:, 0], Y[:, 1] - Y0[:, 1])
            k = int(np.nanargmax(dev))
            if dev[k] > best:
                best, at = float(dev[k]), float(np.degrees(th[k]))
        return best, at

    # -- Monte Carlo -----------------------------------------------------------------------------
    def draw(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """n placement errors (n, J, 2) uniform in the regions and clearance offsets (n, O, 2) uniform
        in their discs (one per sample, held in the ground frame for the whole motion)."""
        e = np.stack([sample_region(self.regions[j], n, rng) for j in self.joints], 1)
        r = np.sqrt(rng.uniform(0.0, 1.0, (n, len(self.offsets)))) * self.c
        t = rng.uniform(0.0, 2 * math.pi, (n, len(self.offsets)))
        return e, np.stack([r * np.cos(t), r * np.sin(t)], -1)

    def monte_carlo(self, samples: int = 10_000, seed: int = 0, n_angles: int = 360,
                    chunk_configs: int = 65_536, curves: bool = False, threads: int | None = None) -> MonteCarlo:
        """Seeded Monte Carlo: each sample's largest deviation over ``n_angles`` angles of the range,
        every built linkage solved exactly. ``curves``: also the per-angle p50/p95/p99.7/max.

        Speed: the samples are solved in blocks of about ``chunk_configs`` configurations (samples x
        angles; small enough that a block's arrays stay in cache, large enough that two threads spend
        little of their time in Python) in real float64 arithmetic
        (:meth:`_deviation_real`), the blocks on ``threads`` threads (default: the machine's cores, at
        most 4; numpy releases the GIL inside its array operations). The draws are made before the
        blocks and each block writes only its own rows, so the result does not depend on either."""
        if samples < 1:
            raise AccuracyError(f"--samples: must be >= 1 (got {samples})", samples)
        rng = np.random.default_rng(seed)
        e, d = self.draw(samples, rng)
        lo, hi = self.range_deg
        th = np.radians(np.linspace(lo, hi, n_angles))
        Y0 = self._point(th)[0]
        step = max(1, chunk_configs // n_angles)
        per = np.empty(samples)
        allv = np.empty((samples, n_angles)) if curves else None

        def block(s: int) -> None:
            dev = self._deviation_real(th, e[s:s + step], d[s:s + step], Y0)
            per[s:s + step] = dev.max(1)  # NaN (a sample that does not close) propagates
            if curves:
                allv[s:s + step] = dev

        starts = range(0, samples, step)
        threads = min(len(starts), threads or min(4, os.cpu_count() or 1))
        if threads > 1:
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(threads) as ex:
                list(ex.map(block, starts))
        else:
            for s in starts:
                block(s)
        if np.isnan(per).any():
            raise AccuracyError("a built sample does not close on the build's branch (a toggle in the range?)",
                                self.range_deg)
        cv = {}
        if curves:
            cv = {"p50": np.quantile(allv, 0.5, 0), "p95": np.quantile(allv, 0.95, 0),
                  "p997": np.quantile(allv, 0.997, 0), "max": allv.max(0)}
        return MonteCarlo(samples, seed, np.degrees(th), per, cv)


def _remainder_set(m: "AccuracyModel", lin: dict, half: float, use_e: bool, use_c: bool, max_iter: int) -> "_RemSet":
    """The remainder enclosure of :meth:`AccuracyModel.remainder` for one configuration (the module doc)."""
    K, n, J = lin["Gq"].shape[0], m.n, len(m.joints)
    # a split linearization (every incidence's error on its own, in a disc of radius lin["rho"]) bounds
    # every build pose at once: the regions' orientation is not used
    discs_only = "rho" in lin
    rho = (lin["rho"] if discs_only else m.rho) if use_e else np.zeros(J)
    c = m.c if use_c else np.zeros(len(m.c))
    M, Mth, Ginv = lin["M"], lin["Mth"], lin["Ginv"]
    c0 = lin["c0"]
    Bl = np.abs(Mth) * half  # (K, n) linear bound of |dq|
    if use_e:
        for j, jj in lin["ecols"]:
            V = M[:, :, jj:jj + 2]
            Bl += rho[m.ji[j]] * np.hypot(V[..., 0], V[..., 1]) if discs_only else m._sym_support(j, V)
    if use_c:
        for k in range(len(c)):
            V = M[:, :, c0 + 2 * k:c0 + 2 * k + 2]
            Bl += c[k] * np.hypot(V[..., 0], V[..., 1])
    npair = len(m.offsets)
    phi = lin["phi"]
    ang_idx = [3 * m.mi[l] for l in m.moving]
    # Per pair p (joint j, links a, b) and moving link l on it, the second-order residual of the
    # closure is sg_l [(cos dphi - 1) R_l s + (sin dphi - dphi) J R_l s + (R(dphi) - I) R_l e~]:
    # along the known directions R_l s_l[j] and J R_l s_l[j] with |cos - 1| <= 1 - cos B,
    # |sin - dphi| <= B - sin B, and of norm <= B rho_j.
    terms = []  # (pair, moving index, radial dir (K, 2), rho_j, side sign)
    for p_, (j, a_, b_, _) in enumerate(m.offsets):
        for l, sg in ((a_, -1.0), (b_, 1.0)):
            if l != m.ground:
                Rs = _rot(np.cos(phi[l]), np.sin(phi[l]), m.shape[l][j])
                terms.append((p_, m.mi[l], Rs, rho[m.ji[j]], sg))
    rin = m._atan_rem(m.inp, rho) + m._atan_rem(m.ground, rho)
    if not math.isfinite(rin):
        raise AccuracyError("a placement region is as large as a link: no first-order model", m.joints)

    def spread(Mx):
        """For a map Mx (K, r, n) of the residuals: per term the gains (K, r) along R s, along
        J R s and in norm; and the gain of the input row's residual."""
        out = []
        for (p_, mi, Rs, rj, _) in terms:
            blk = Mx[:, :, 2 * p_:2 * p_ + 2]
            out.append((mi, np.abs(np.einsum("krc,kc->kr", blk, Rs)),
                        np.abs(np.einsum("krc,kc->kr", blk, _perp(Rs))),
                        np.sqrt((blk ** 2).sum(-1)), rj))
        return out, np.abs(Mx[:, :, n - 1])

    def apply(gains, gin, B):
        """Bound (K, r) of |Mx rho| for link-angle bounds B (K, nm), and its derivative in B."""
        tot = gin * rin
        der = np.zeros(tot.shape + (B.shape[1],))
        for (mi, gr, gp, gn, rj) in gains:
            b = B[:, mi][:, None]
            tot = tot + gr * (1 - np.cos(b)) + gp * (b - np.sin(b)) + gn * b * rj
            der[:, :, mi] += gr * np.sin(b) + gp * (1 - np.cos(b)) + gn * rj
        return tot, der

    gq, gqin = spread(Ginv[:, ang_idx, :])
    # The box |dphi| <= B must map into itself. Iterate B <- Bl + Q(B) (increasing) towards the fixed
    # point, then inflate it along v = (I - D)^-1 1 (D = dQ/dB, non-negative; v > 0 exactly when its
    # spectral radius is < 1) and check that the inflated box maps into itself and that D v < v there
    # (a contraction in the v-weighted norm: the solution in the box is unique, the circuit's own).
    # The check, not the iteration, is the proof.
    nm, Ia = len(ang_idx), np.eye(len(ang_idx))
    B = Bl[:, ang_idx].copy()
    ok = np.zeros(K, bool)  # cells whose inflated box is proved invariant and contracting
    for it in range(max_iter):
        Q, _ = apply(gq, gqin, B)
        Bn = Bl[:, ang_idx] + Q
        if np.all(Bn <= B * (1 + 1e-10) + 1e-300) or it == max_iter - 1:
            _, D = apply(gq, gqin, B * (1 + 1e-4) + 1e-12)
            with np.errstate(all="ignore"):
                v = np.linalg.solve(Ia[None] - D, np.ones((K, nm, 1)))[..., 0]
            good = np.all(np.isfinite(v) & (v > 0), 1)
            v = np.where(good[:, None], v, 1.0)
            Bt = np.maximum(B, Bn) + (1e-6 * B.max(1, keepdims=True) + 1e-15) * v / v.max(1, keepdims=True)
            Q, Dt = apply(gq, gqin, Bt)
            w = Bt - B
            # |cos d - 1| <= 1 - cos B needs B <= pi; far below it the first order is the model
            ok = (good & np.all(Bl[:, ang_idx] + Q <= Bt, 1) & np.all(Bt < math.pi / 2, 1)
                  & np.all(np.einsum("kij,kj->ki", Dt, w) < w, 1))
            if ok.all():
                B = Bt
                break
        B = np.maximum(B, Bn)
    if not ok.all():
        bad = int(np.argmin(ok))
        raise AccuracyError(f"cannot certify the worst case near {np.degrees(lin['theta'][bad]):.2f} deg: the "
                            "remainder does not contract (a toggle in the range, or errors too large for the "
                            "links); narrow accuracy.range_deg", m.range_deg)
    # The output map (module doc): Z = R(phi_o) at + t_o - O_g, Y = R(-alpha'_g) Z. The residuals
    # reach Z as -Zq G_q^-1 rho: per term a segment [0, sg (1 - cos B) w] along w = blk R s (the sign
    # of cos - 1 is known), a symmetric segment (B - sin B) blk J R s, a disc B rho through blk; the
    # point's own rotation a segment [0, -(1 - cos B_o) R at] and (B_o - sin B_o) J R at. They are
    # kept as sets (support functions, added to the first order's direction by direction).
    Rg = _R(-m.alpha[m.ground])  # Z -> Y
    seg, sym, discs = [], [], []
    o = m.out
    rZ = np.zeros(K)
    if o != m.ground:
        ZG = np.einsum("ab,kbn->kan", Rg, lin["Zq"] @ Ginv)
        for (p_, mi, Rs, rj, sg) in terms:
            blk, b = ZG[:, :, 2 * p_:2 * p_ + 2], B[:, mi]
            seg.append((sg * (1 - np.cos(b)))[:, None] * np.einsum("kac,kc->ka", blk, Rs))
            sym.append((b - np.sin(b))[:, None] * np.einsum("kac,kc->ka", blk, _perp(Rs)))
            discs.append((blk, b * rj))
        sym.append(ZG[:, :, n - 1] * rin)
        Bo = B[:, m.mi[o]]
        Rat = _rot(np.cos(phi[o]), np.sin(phi[o]), m.at) @ Rg.T
        seg.append(-(1 - np.cos(Bo))[:, None] * Rat)
        sym.append((Bo - np.sin(Bo))[:, None] * _perp(Rat))
        rZ = sum(np.hypot(w[:, 0], w[:, 1]) for w in seg + sym) + sum(
            r * np.sqrt((blk ** 2).sum((1, 2))) for blk, r in discs)
    JZ = lin["JZ"]
    dZl = np.hypot(lin["JZth"][:, 0], lin["JZth"][:, 1]) * half
    fro = np.sqrt((JZ ** 2).sum(1))  # (K, P) column norms
    if use_e:
        for j, jj in lin["ecols"]:
            dZl += np.hypot(fro[:, jj], fro[:, jj + 1]) * rho[m.ji[j]]
    if use_c:
        for k in range(len(c)):
            q = c0 + 2 * k
            dZl += np.hypot(fro[:, q], fro[:, q + 1]) * c[k]
    dZ = dZl + rZ
    dal = lin["dal"]
    g0, g1 = m.first2[m.ground]
    ra = m._atan_rem(m.ground, rho)
    al = lin["dal_norm"] * (rho[m.ji[g0]] + rho[m.ji[g1]]) + ra
    Zn = np.hypot(lin["Z"][:, 0], lin["Z"][:, 1])
    # Y's own rotation by the built ground's angle error (norms: second order in the small al)
    return _RemSet(0.5 * al ** 2 * Zn + Zn * ra + al * dZ, seg, sym, discs)



@dataclass
class PoseTerms:
    """The proved worst case as a function of the build pose (:meth:`AccuracyModel.pose_terms`).

    In the split linearization every placement error enters through each link it is built into, in that
    link's build frame: joint j's first-order sensitivity at a build pose is ``sum_l J_(j,l) R(-Phi_l)``
    (``Phi_l`` the link's frame angle on the bed), so its support function at a direction u is
    ``h_{S_j R_j}(sum_l R(Phi_l) W_(j,l))`` with ``W_(j,l) = J_(j,l)^T u`` (``W`` (NI, K, M, 2), cells
    by directions) and ``S_j`` the field's scales at the joint. Everything else, the clearance's support
    and the remainder's, is ``cst`` (K, M): the remainder enclosure computed for every incidence's error
    on its own in a disc of radius ``smax rho_j`` (the regions turned any way and scaled up to ``smax``)
    holds the remainder of every build pose whose scales are at most ``smax``. So

        A(pose) = max_(k, m) [sum_j h_{S_j R_j}(sum_l R(Phi_l) W_(j,l)) + cst] / cos(pi / M)

    is a proved upper bound of the deviation at that pose (the first order exactly that of
    :meth:`AccuracyModel.worst_case`, the remainder a superset of its), at least its ``bound_mm``."""

    model: Any
    theta: np.ndarray
    U: np.ndarray
    W: np.ndarray
    cst: np.ndarray
    smax: float

    @property
    def scale(self) -> float:
        return 1.0 / math.cos(math.pi / len(self.U))

    def joint_incidences(self) -> list[tuple[str, list[int], list[str]]]:
        """Per joint: its incidences' indices into ``W`` and their links."""
        m = self.model
        return [(j, [i for i, (jj, _) in enumerate(m.incidences) if jj == j],
                 [l for jj, l in m.incidences if jj == j]) for j in m.joints]

    def support_sum(self, Phi: Mapping[str, np.ndarray], S: np.ndarray, W: np.ndarray | None = None) -> np.ndarray:
        """``sum_j h_{S_j R_j}(sum_l R(Phi_l) W_(j,l))`` (B, A) for poses with link angles ``Phi``
        {link: (B,)} and scales ``S`` (B, J, 2), over the (cell, direction) pairs of ``W`` (NI, A, 2)."""
        m = self.model
        W = self.W.reshape(len(self.W), -1, 2) if W is None else W
        out = 0.0
        for j, idx, links in self.joint_incidences():
            a = 0.0
            for i, l in zip(idx, links):
                c, s = np.cos(Phi[l])[:, None], np.sin(Phi[l])[:, None]
                a = a + np.stack([c * W[i, :, 0] - s * W[i, :, 1], s * W[i, :, 0] + c * W[i, :, 1]], -1)
            a = a * S[:, m.ji[j]][:, None, :]
            out = out + m.regions[j].support(a)
        return out

    def value(self, Phi: Mapping[str, np.ndarray], S: np.ndarray) -> np.ndarray:
        """A(pose) (B,) mm (the class doc)."""
        F = self.support_sum(Phi, S) + self.cst.reshape(1, -1)
        return F.max(1) * self.scale


# ----------------------------------------------------------------------------------------------
# From a spec and a build pose
# ----------------------------------------------------------------------------------------------

def _scaled_regions(mech, positions) -> dict:
    out = {}
    for j, R in mech.regions.items():
        if getattr(mech.field, "uniform", False):
            out[j] = R
        else:
            s = mech.field.scale(np.asarray(positions[j], float))
            out[j] = R.scaled(float(s[0]), float(s[1]))
    return out


def _ground_frame(lk, positions) -> np.ndarray:
    """Bed positions -> the ground link's shape frame (1, J, 2)."""
    g = lk.ground
    js = list(lk.shape[g])
    s0, s1 = np.asarray(lk.shape[g][js[0]]), np.asarray(lk.shape[g][js[1]])
    w0, w1 = np.asarray(positions[js[0]], float), np.asarray(positions[js[1]], float)
    phi = math.atan2(*(w1 - w0)[::-1]) - math.atan2(*(s1 - s0)[::-1])
    W = np.array([positions[j] for j in lk.joints], float)
    return ((W - w0) @ _R(phi) + s0)[None]


def build_model(mech, positions: Mapping[str, Sequence[float]], clearance: Mapping[str, float],
                scaled: bool = True) -> AccuracyModel:
    """The :class:`AccuracyModel` of ``mech`` (which must have ``accuracy:``) built at ``positions``, with
    the joints' radial clearances ``clearance`` {joint: mm}; ``scaled`` False: the regions as the spec gives
    them, not scaled by the field at ``positions`` (for :meth:`AccuracyModel.pose_terms`). Range:
    ``accuracy.range_deg``, else ``motion.range_deg``, else the whole reachable range of the build's circuit."""
    from .kinematics import Linkage

    acc = mech.accuracy
    if acc is None:
        raise AccuracyError(f"{mech.source}: no accuracy: section (name the output point: "
                            "accuracy: {point: {link: L, at: [x, y]}})", mech.name)
    lk = Linkage.from_mechanism(mech)
    if lk.n_inputs != 1:
        raise AccuracyError(f"{mech.source}: accuracy: needs a one-input mechanism (this one has {lk.n_inputs})",
                            mech.name)
    pos = _ground_frame(lk, positions)
    br = lk.branch_of(pos)[0] if lk.n_dyads else np.zeros(0, int)
    theta0 = float(lk.link_angles(pos)[0, lk.lidx[lk.inputs[0].link]])
    rng = acc.range_deg
    if rng is None and mech.motion is not None and mech.motion.input == lk.inputs[0].link:
        rng = mech.motion.range_deg
    if rng is None:
        ri = lk.reachable_interval(br, start_theta=theta0)
        rng = (math.degrees(ri.lo), math.degrees(ri.hi)) if not ri.full else (-180.0, 180.0)
        if not ri.full:  # a toggle ends the circuit: its sensitivities are unbounded there
            raise AccuracyError(f"{mech.source}: accuracy: the input does not turn fully on the build's "
                                f"circuit ({rng[0]:.6g} .. {rng[1]:.6g} deg, toggles at both ends); give "
                                "accuracy.range_deg inside it", mech.name)
    regions = _scaled_regions(mech, positions) if scaled else dict(mech.regions)
    return AccuracyModel(lk, br, positions, regions, clearance, acc.link, acc.at, rng)
