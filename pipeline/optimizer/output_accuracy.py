"""The build pose chosen for the output point's accuracy (``objective: {kind: accuracy | accuracy_p997}``,
issue 12): :class:`AccuracyProblem`, a :class:`~.problem.Problem` whose objective is the output point's
proved worst-case deviation, searched by the same branch and bound.

**What is minimised** (``accuracy``): ``A(pose)`` of :class:`pipeline.accuracy.PoseTerms`,

    A(pose) = max_(k, m) [sum_j h_{S_j R_j}(sum_l R(Phi_l) W_(j,l)(k, m)) + cst(k, m)] / cos(pi / M)

over the 0.5 deg cells k of the range and M = 128 directions m: the first-order support function of the
deviation exactly as :meth:`~pipeline.accuracy.AccuracyModel.worst_case` computes it (placement and
clearance together; only the placement part depends on the build pose, through every link's angle
``Phi_l`` on the bed and the field's scales ``S_j`` at the joints), plus a remainder enclosure that holds
for every build pose at once (each incidence's error on its own in a disc of radius ``smax rho_j``,
``smax`` the field's largest scale on the bed). So ``A`` is itself a proved upper bound of the deviation
at the pose, at least the pose's ``worst_case_mm`` (which pose.json reports, with the pose's own
remainder) and within the remainder's pose dependence of it. The total, not the placement part alone, is
minimised: the clearance part's directions combine with the placement's cell by cell, so their sum over
the range is not the sum of their maxima.

**Lower bound over a box** (:meth:`AccuracyProblem.evaluate_boxes`), proved: ``A`` is a maximum, so for
every pair (k, m) a lower bound of its bracket over the box, maximised over the pairs, is a lower bound
of ``A`` (max-min inequality). For one joint, ``a = sum_l R(Phi_l) w_l`` and its support ``h_{S R}(a) =
h_R(S a)``, with ``h_R`` ``rho``-Lipschitz (``rho`` the region's circumradius); against a reference
``(Phi^c, S^c)``: ``|S a - S^c a^c| <= |S - S^c|_inf |a| + |S^c|_inf |a - a^c|``, ``|a| <= sum_l |w_l|`` and
``|R(Phi) w - R(Phi^c) w| = 2 |w| sin(|Phi - Phi^c| / 2) <= |w| min(|Phi - Phi^c|, 2)``. With ``Phi_l``
within ``delta_l`` of the reference over the box (the interval kinematics' link-angle intervals plus the
rotation's) and the scales within ``ds_j`` (the field's exact scale ranges over the joint boxes clipped to
the bed less its margin):

    bracket(k, m) >= bracket_ref(k, m) - sum_j rho_j [ds_j sum_l |w_(j,l)| + |S^c_j|_inf sum_l |w_(j,l)| min(delta_l, 2)]

less a floating-point rounding budget. The bound tends to ``A`` at the reference as the box shrinks (first
order), so the search certifies the gap it is given. Pairs (k, m) whose bracket can exceed no pose's
``A`` (their largest possible value below ``max cst``, a value every ``A`` reaches: supports of centrally
symmetric regions are non-negative) are dropped once, exactly.

Under a linear field with star-shaped regions the placement is eliminated as for the variability (the
problem's ``corner``): every ``h_{sR}`` is non-decreasing in the scalar scale ``s`` (``0`` in the region)
and ``cst`` does not depend on the pose, so pushing the mechanism against the gradient is optimal here too.
The half-turn symmetry holds (``R(Phi + pi) w = -R(Phi) w`` and centrally symmetric regions); the mirror
does not (the output point need not lie on its link's axis): the search does not use it.

**accuracy_p997** is statistical: the p99.7 of the Monte Carlo (``P997_SAMPLES`` samples, seed 0, common
random numbers: every pose sees the same draws, scaled by its field) is minimised by local search from the
certified ``accuracy`` optimum and from the best box centres of that search; nothing bounds it, so the
result says NOT certified (``objective.stop``) with lower bound 0."""
from __future__ import annotations

import math

import numpy as np

from .bounds import EPS, ROUND_FACTOR, TWO_PI
from .problem import Problem, split_scores

__all__ = ["AccuracyProblem", "problem_for", "p997_search", "P997_SAMPLES", "P997_ANGLES", "P997_STOP"]


def problem_for(mech, linkage, clearance=None, **kw) -> Problem:
    """The :class:`~.problem.Problem` of the spec's objective: :class:`AccuracyProblem` for the output
    point's accuracy (``clearance``: the joints' radial clearances {joint: mm}, data from the caller, as the
    fabrication decides them: :func:`pipeline.accuracy.joint_clearances`), else the links' variability."""
    if mech.objective.kind in ("accuracy", "accuracy_p997"):
        return AccuracyProblem(mech, linkage, clearance=clearance, **kw)
    return Problem(mech, linkage, **kw)

#: Monte Carlo samples and angles per pose of the ``accuracy_p997`` objective (seed 0)
P997_SAMPLES = 4000
P997_ANGLES = 180
P997_STOP = (f"statistical objective (Monte Carlo p99.7, {P997_SAMPLES} samples x {P997_ANGLES} angles, seed 0, "
             "common random numbers): local search, no lower bound, NOT certified")


def _support_xy(R, ax, ay):
    """h_R at the vectors (ax, ay) (arrays of one shape), in place where the region has a closed form."""
    from ..regions import BoxRegion, EllipseRegion

    if isinstance(R, (BoxRegion, EllipseRegion)):
        if R.angle:  # into the region's own axes
            c, s = math.cos(R.angle), math.sin(R.angle)
            ax, ay = c * ax + s * ay, c * ay - s * ax
        if isinstance(R, BoxRegion):
            np.abs(ax, out=ax)
            np.abs(ay, out=ay)
            ax *= R.hx
            ay *= R.hy
            ax += ay
            return ax
        ax *= R.a
        ay *= R.b
        return np.hypot(ax, ay, out=ax)
    return R.support(np.stack([ax, ay], -1))


def _small_matmul(X, N):
    """X (B, r) @ N (r, A) for a small r, as r broadcast products: a threaded BLAS on these shapes is many
    times slower than this on a loaded machine."""
    out = X[:, :1] * N[0]
    for k in range(1, N.shape[0]):
        out += X[:, k:k + 1] * N[k]
    return out


class _Terms:
    """One branch set's :class:`~pipeline.accuracy.PoseTerms` over its active (cell, direction) pairs, as
    matrices: per joint ``Mx``, ``My`` (2 n_j, A) with ``a_x = C Mx``, ``a_y = C My`` for the rows
    ``C = [cos Phi_l, sin Phi_l]_l`` of its incidences; the penalty's norms ``N`` (J + NI, A)."""

    def __init__(self, pt, symmetric: bool):
        m = pt.model
        self.model, self.scale = m, pt.scale
        W = pt.W.reshape(len(pt.W), -1, 2)  # (NI, KM, 2)
        nW = np.hypot(W[..., 0], W[..., 1])
        cst = pt.cst.reshape(-1)
        rho = m.rho  # unscaled regions' circumradii
        self.joints = pt.joint_incidences()
        ub = cst + pt.smax * sum(rho[m.ji[j]] * nW[idx].sum(0) for j, idx, _ in self.joints)
        floor = cst.max() if symmetric else -np.inf
        act = np.flatnonzero(ub >= floor * (1 - 1e-12))
        self.active, self.total = len(act), len(cst)
        W, nW, self.cst = W[:, act], nW[:, act], cst[act]
        self.M = []
        for j, idx, links in self.joints:
            Mx = np.empty((2 * len(idx), len(act)))
            My = np.empty_like(Mx)
            Mx[0::2], Mx[1::2] = W[idx, :, 0], -W[idx, :, 1]
            My[0::2], My[1::2] = W[idx, :, 1], W[idx, :, 0]
            self.M.append((m.regions[j], m.ji[j], links, Mx, My))
        # penalty rows: per joint sum_l |w_(j,l)| (times rho_j ds_j), per incidence |w| (times rho_j s_j d_l)
        self.N = np.concatenate([np.stack([nW[idx].sum(0) for _, idx, _ in self.joints]), nW])
        self.rho = np.array([rho[m.ji[j]] for j, _, _ in self.joints])
        self.inc_joint = np.array([k for k, (_, idx, _) in enumerate(self.joints) for _ in idx])
        self.inc_link = [l for _, _, links in self.joints for l in links]
        self.n_terms = len(W) + len(m.c) + 8

    def brackets(self, Phi: dict, S: np.ndarray) -> np.ndarray:
        """The bracket (B, A) at link angles Phi {link: (B,)} and scales S (B, J, 2)."""
        F = np.repeat(self.cst[None], S.shape[0], 0)
        for R, ji, links, Mx, My in self.M:
            C = np.empty((S.shape[0], 2 * len(links)))
            for k, l in enumerate(links):
                C[:, 2 * k], C[:, 2 * k + 1] = np.cos(Phi[l]), np.sin(Phi[l])
            ax, ay = _small_matmul(C, Mx), _small_matmul(C, My)
            ax *= S[:, ji, 0:1]
            ay *= S[:, ji, 1:2]
            F += _support_xy(R, ax, ay)
        return F

    def penalty(self, delta: dict, ds: np.ndarray, sref: np.ndarray) -> np.ndarray:
        """The Lipschitz loss (B, A) of the brackets over boxes: ``delta`` {link: (B,)} angle radii,
        ``ds`` (B, J) scale radii, ``sref`` (B, J) the reference's largest scale (module doc)."""
        ji = [self.model.ji[j] for j, _, _ in self.joints]
        d = np.stack([np.minimum(delta[l], 2.0) for l in self.inc_link], -1)  # (B, NI)
        X = np.concatenate([self.rho * ds[:, ji], (self.rho * sref[:, ji])[:, self.inc_joint] * d], 1)
        return _small_matmul(X, self.N)


class AccuracyProblem(Problem):
    """The :class:`~.problem.Problem` of ``objective: {kind: accuracy | accuracy_p997}`` (module doc).
    The links' variabilities stay as the report's figures (``objective_at``'s per-link values)."""

    def __init__(self, mech, linkage, clearance=None, **kw):
        from ..accuracy_model import AccuracyError, build_model
        from .bounds import region_symmetries

        if clearance is None:
            raise AccuracyError(f"{mech.source}: objective.kind: {mech.objective.kind} needs the joints' radial "
                                "clearances (optimize(clearance=...), from the fabrication)", mech.name)
        super().__init__(mech, linkage, **kw)
        self.clearance = {j: float(c) for j, c in clearance.items()}
        self.wscale = 1.0  # values in mm throughout (the variability's weight normalisation does not apply)
        self.weights = np.ones(len(self.links))
        symmetric = all(region_symmetries(mech.regions[j])[0] for j in self.joints)
        self.terms, first_err = [], None
        for br in self.branch_sets:
            pos = self._sample_positions(br)
            if pos is None:
                self.terms.append(None)
                continue
            try:
                m = build_model(mech, pos, self.clearance, scaled=False)
                if tuple(int(v) for v in m.br) != tuple(br):
                    raise AccuracyError("the accuracy model's branch is not the search's", br)
                self.terms.append(_Terms(m.pose_terms(smax=self.smax_bed), symmetric))
            except AccuracyError as err:  # this branch set cannot carry the range: no pose of it counts
                first_err = first_err or err
                self.terms.append(None)
        if all(t is None for t in self.terms):
            raise first_err or AccuracyError(f"{mech.source}: accuracy: no branch closes over the range", mech.name)
        t = next(t for t in self.terms if t is not None)
        self.model_ref = t.model

    def _sample_positions(self, br):
        th = np.linspace(0.0, TWO_PI, 73)[:-1, None] * np.ones((1, max(self.m, 1)))
        sol = self.lk.solve(th[:, :self.m], np.asarray(br, int))
        ok = np.flatnonzero(np.asarray(sol.ok, bool))
        if not len(ok):
            return None
        pos = np.asarray(sol.pos, float)[ok[0]]
        pos = pos - pos.mean(0) + 0.5 * np.array(self.bed)
        return {j: tuple(pos[k]) for k, j in enumerate(self.joints)}

    # -------------------------------------------------------------- the objective at poses
    def _link_angles(self, pos) -> dict:
        m = self.model_ref
        out = {}
        for l in m.lk.link_names:
            j0, j1 = m.first2[l]
            v = pos[:, self.jindex[j1]] - pos[:, self.jindex[j0]]
            out[l] = np.arctan2(v[:, 1], v[:, 0]) - m.alpha[l]
        return out

    def _scales(self, pos):
        return np.ones(pos.shape[:2] + (2,)) if self.uniform else self.field.scale(pos)

    def accuracy_values(self, pos, statistical: bool = False) -> np.ndarray:
        """``A(pose)`` (mm) at bed positions (K, J, 2), or (``statistical``) the Monte Carlo p99.7."""
        K = pos.shape[0]
        val = np.full(K, np.inf)
        sg = self.lk.branch_of(pos)
        for bi, br in enumerate(self.branch_sets):
            k = np.flatnonzero(np.all(sg == np.asarray(br, int)[None], 1)) if len(br) else np.arange(K)
            if not len(k) or self.terms[bi] is None:
                continue
            if statistical:
                val[k] = [self._p997(pos[i]) for i in k]
                continue
            t = self.terms[bi]
            for s in range(0, len(k), self._chunk(t)):
                kk = k[s:s + self._chunk(t)]
                P = pos[kk]
                val[kk] = t.brackets(self._link_angles(P), self._scales(P)).max(1) * t.scale
        return val

    def _p997(self, p) -> float:
        from ..accuracy_model import AccuracyError, build_model

        positions = {j: tuple(p[k]) for k, j in enumerate(self.joints)}
        try:
            mc = build_model(self.mech, positions, self.clearance).monte_carlo(P997_SAMPLES, 0, n_angles=P997_ANGLES)
        except AccuracyError:
            return math.inf
        return mc.quantile(0.997)

    @staticmethod
    def _chunk(t) -> int:
        return max(1, 131_072 // max(1, t.active))  # (boxes, pairs) blocks of about 1 MB

    def objective_at(self, pos, psi=None):
        _, per_link, detail = super().objective_at(pos, psi)
        return self.accuracy_values(pos, self.kind == "accuracy_p997"), per_link, detail

    def evaluate_points(self, q, br, internal: bool = False):
        pos, ok = self.poses(q, br)
        val = np.full(q.shape[0], np.inf)
        if ok.any():
            pk = pos[ok]
            feas = self.cons.feasible(pk, self.lk.link_angles(pk), self.uniform)
            v = np.full(len(pk), np.inf)
            if feas.any():
                v[feas] = self.accuracy_values(pk[feas])
            val[np.flatnonzero(ok)] = v
        return val

    # -------------------------------------------------------------- boxes
    def evaluate_boxes(self, lo, hi, br, split: bool = False, cut: float = math.inf):
        """Lower bounds, surely infeasible, surely feasible and (uniform field) the centres' values of
        boxes of one branch set (module doc: the bound and its proof); with ``split``, also what each
        axis' width costs the bound (the static rule of :func:`~.problem.split_scores`). ``cut`` (the
        search's pruning level) is taken for :meth:`Problem.evaluate_boxes`' signature: one bound here,
        nothing to skip."""
        out = self._evaluate_boxes(lo, hi, br)
        return out + (split_scores(self, lo, hi),) if split else out

    def _evaluate_boxes(self, lo, hi, br):
        B = lo.shape[0]
        bi = self.branch_sets.index(tuple(br))
        fr = self.box_frame(lo, hi, br)
        bad, good, cq, cok, a_c = fr["bad"], fr["good"], fr["cq"], fr["cok"], fr["a_c"]
        t = self.terms[bi]
        if t is None:
            return np.full(B, np.inf), np.ones(B, bool), good, None
        Phi, delta = {}, {}
        for l in self.links:
            li = self.lk.lidx[l]
            a_lo = fr["ang_lo"][:, li] + lo[:, 0]
            a_hi = fr["ang_hi"][:, li] + hi[:, 0]
            c = 0.5 * (a_lo + a_hi)
            pc = a_c[:, li] + cq[:, 0]
            pc = pc + TWO_PI * np.round((c - pc) / TWO_PI)
            c = np.where(cok, pc, c)
            Phi[l] = c
            delta[l] = np.where(np.isfinite(a_hi - a_lo), np.maximum(a_hi - c, c - a_lo), math.inf)
        J = len(self.joints)
        if self.uniform:
            S, ds, sref = np.ones((B, J, 2)), np.zeros((B, J)), np.ones((B, J))
        else:
            s_lo, s_hi, _, _ = self.box_scales(fr)
            S = 0.5 * (s_lo + s_hi)
            ds = 0.5 * np.max(s_hi - s_lo, axis=2)
            sref = S.max(2)
        lb = np.empty(B)
        ubx = np.full(B, np.inf) if self.uniform else None
        n = self._chunk(t)
        for s in range(0, B, n):
            k = slice(s, s + n)
            Fr = t.brackets({l: v[k] for l, v in Phi.items()}, S[k])
            pen = t.penalty({l: v[k] for l, v in delta.items()}, ds[k], sref[k])
            top = Fr.max(1)
            Fr -= pen
            lb[k] = (Fr.max(1) - ROUND_FACTOR * EPS * t.n_terms * np.abs(top)) * t.scale
            if ubx is not None:
                ubx[k] = top * t.scale
        lb = np.maximum(lb, 0.0)
        if ubx is not None:
            # centre values: actual poses where the centre closes and meets every constraint
            ubx = np.where(cok, ubx, np.inf)
            kk = np.flatnonzero(cok)
            if len(kk):
                pb = self.lk.place(fr["cpos"][kk], cq[kk, 0], np.zeros((len(kk), 2)))
                feas = self.cons.feasible(pb, self.lk.link_angles(pb), True)
                ubx[kk] = np.where(feas, ubx[kk], np.inf)
        return lb, bad, good, ubx

    def check_scale(self, value: float) -> None:
        """The variability's rounding budget does not apply: the accuracy bound subtracts its own."""
        return None


def p997_search(P: AccuracyProblem, starts, step, iters: int = 12):
    """Pattern search of the Monte Carlo p99.7 (common random numbers) from each start (q, branch index):
    the best (q, branch index, value). Only ever improves a start's (feasible) value; proves nothing."""
    best = (None, None, math.inf)
    D = P.D
    eye = np.eye(D)
    for q, bi in starts:
        br = P.branch_sets[bi]

        def f(Q):
            pos, ok = P.poses(Q, br)
            v = np.full(len(Q), math.inf)
            for k in np.flatnonzero(ok):
                if P.cons.feasible(pos[k:k + 1], P.lk.link_angles(pos[k:k + 1]), P.uniform)[0]:
                    v[k] = P.accuracy_values(pos[k:k + 1], True)[0]
            return v

        q = np.array(q, float)
        value = float(f(q[None])[0])
        h = np.array(step, float)
        for _ in range(iters):
            cand = np.clip(np.concatenate([q + eye * h, q - eye * h]), P.dlo, P.dhi)
            v = f(cand)
            k = int(np.argmin(v))
            if v[k] < value:
                q, value = cand[k], float(v[k])
            else:
                h = h / 2
        if value < best[2]:
            best = (q, bi, value)
    return best
