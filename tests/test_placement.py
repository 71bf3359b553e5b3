"""The placement variable under a linear field (pipeline/optimizer/placement.py): the offset t enters only
through tau = g.t, so the search over (psi, theta, tau) is exact for any regions. Checked against the
problem that keeps the offset (x, y) as two variables."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from pipeline.bench import grid_best, random_spec
from pipeline.kinematics import Linkage
from pipeline.optimizer import optimize
from pipeline.optimizer.problem import Problem
from pipeline.optimizer.search import parametrization
from pipeline.spec import load_spec

SEEDS = [6, 15]  # linear fields with a point-set region: neither star-shaped, so tau is searched


def _problems(tmp_path, seed):
    p = tmp_path / f"f{seed}.yaml"
    p.write_text(yaml.safe_dump(random_spec("fourbar_field", seed), sort_keys=False))
    mech = load_spec(p)
    lk = parametrization(mech, Linkage)
    P, full = Problem(mech, lk), Problem(mech, lk, eliminate_offset=False)
    assert P.tau and not P.corner and P.D == 2 + P.m and P.dims[-1][0] == "tau"
    assert not full.tau and full.D == 3 + P.m
    return P, full


def _tau(P, q4):
    return q4[:, -2:] @ np.asarray(P.field.gradient, float)


@pytest.mark.parametrize("seed", SEEDS)
def test_the_objective_depends_on_the_offset_only_through_tau(tmp_path, seed):
    """Every feasible pose (psi, theta, t) of the full problem is a feasible pose (psi, theta, g.t) of the
    tau problem, inside its domain, with the same value; and every feasible tau pose is placed at an
    offset that is a feasible full pose of that value."""
    P, full = _problems(tmp_path, seed)
    rng = np.random.default_rng(seed)
    n_full = n_tau = 0
    for br in P.branch_sets:
        q4 = rng.uniform(full.dlo, full.dhi, (6000, full.D))
        v4 = full.evaluate_points(q4, br)
        k = np.flatnonzero(np.isfinite(v4))
        q3 = np.column_stack([q4[k, :-2], _tau(P, q4[k])])
        assert np.all((q3[:, -1] >= P.dlo[-1]) & (q3[:, -1] <= P.dhi[-1]))
        np.testing.assert_allclose(P.evaluate_points(q3, br), v4[k], rtol=1e-9)
        n_full += len(k)
        q3 = rng.uniform(P.dlo, P.dhi, (6000, P.D))
        v3 = P.evaluate_points(q3, br)
        k = np.flatnonzero(np.isfinite(v3))
        turned = P.lk.place(P.lk.solve(q3[k, 1:1 + P.m], np.asarray(br, int)).pos, q3[k, 0], np.zeros((len(k), 2)))
        t = P.offset(turned, q3[k])
        np.testing.assert_allclose(t @ np.asarray(P.field.gradient, float), q3[k, -1], rtol=1e-12, atol=1e-12)
        q4 = np.column_stack([q3[k, :-1], t])
        np.testing.assert_allclose(full.evaluate_points(q4, br), v3[k], rtol=1e-9)
        n_tau += len(k)
    assert n_full >= 200 and n_tau >= 200, (n_full, n_tau)


@pytest.mark.parametrize("seed", SEEDS)
def test_tau_boxes_classify_and_bound_the_full_problem(tmp_path, seed):
    """Over random boxes of (psi, theta, tau): a box called infeasible holds no feasible full pose whose
    g.t lies in its tau interval; a box called feasible holds only feasible ones; the box's lower bound
    is never above the full problem's value at those poses. The full poses are drawn independently of
    the tau placement: t = tau g / |g|^2 + s g_perp, s uniform over the bed's size."""
    P, full = _problems(tmp_path, seed)
    g = np.asarray(P.field.gradient, float)
    perp = np.array([-g[1], g[0]]) / np.hypot(*g)
    span = float(np.hypot(*P.bed))
    rng = np.random.default_rng(seed + 1)
    seen = {"bad": 0, "good": 0, "bound": 0}
    for br in P.branch_sets:
        for _ in range(120):
            c = rng.uniform(P.dlo, P.dhi)
            w = (P.dhi - P.dlo) * 10.0 ** rng.uniform(-3.5, -0.5, P.D)
            lo, hi = np.maximum(c - w / 2, P.dlo), np.minimum(c + w / 2, P.dhi)
            lb, bad, good, _ = P.evaluate_boxes(lo[None], hi[None], br)
            q = rng.uniform(lo, hi, (3000, P.D))
            s = rng.uniform(-span, span, len(q))
            t = q[:, -1:] * g / float(g @ g) + s[:, None] * perp
            v4 = full.evaluate_points(np.column_stack([q[:, :-1], t]), br, internal=True)
            if bad[0]:
                seen["bad"] += 1
                assert not np.isfinite(v4).any(), (lo, hi)
                continue
            if good[0]:
                seen["good"] += 1
                assert np.all(np.isfinite(P.evaluate_points(q, br))), (lo, hi)
            if np.isfinite(lb[0]) and np.isfinite(v4).any():
                seen["bound"] += 1
                assert lb[0] <= v4.min(), (lo, hi, lb[0], v4.min())
    assert min(seen.values()) >= 3, seen


def test_tau_optimum_against_a_grid_over_the_offset(tmp_path):
    """The certified optimum over (psi, theta, tau) against a dense grid over psi, theta and the offset
    (x, y): no grid point beats its lower bound, and its pose, placed at its offset, is a feasible pose
    of the full problem with its value."""
    P, full = _problems(tmp_path, 6)
    res = optimize(P.mech, time_limit=60)
    assert res.problem.tau and res.certified
    g = grid_best(full, 16)
    assert res.lower_bound <= g and res.value <= g * (1 + max(res.gap, 1e-6))
    q = np.concatenate([res.q[:-1], res.to_json()["pose"]["offset"]])
    v = float(full.evaluate_points(q[None], res.branches)[0])
    assert v == pytest.approx(res.value, rel=1e-9)


def _straddling_boxes(P, br, rng, n):
    """Boxes of (psi, theta, tau) centred on the bed's limit tau = g.a of random closing poses (where an
    optimum under a linear field sits), their tau half width a few times their pose widths' effect."""
    from pipeline.optimizer.placement import corner

    g = np.asarray(P.field.gradient, float)
    q = rng.uniform(P.dlo, P.dhi, (4 * n, P.D))
    sol = P.lk.solve(q[:, 1:1 + P.m], np.asarray(br, int))
    ok = np.flatnonzero(np.asarray(sol.ok, bool))[:n]
    turned = P.lk.place(sol.pos[ok], q[ok, 0], np.zeros((len(ok), 2)))
    e_lo, e_hi = turned.min(axis=1), turned.max(axis=1)
    c = q[ok].copy()
    c[:, -1] = corner(P, e_lo, e_lo, e_hi, e_hi)[0] @ g
    w = (P.dhi - P.dlo) * 10.0 ** rng.uniform(-4.0, -2.0, (len(c), 1))
    return c - w / 2, c + w / 2


@pytest.mark.parametrize("seed", SEEDS)
def test_tau_bounds_count_only_the_feasible_part_of_a_box_across_the_bed_limit(tmp_path, seed):
    """A box across the bed's limit in tau (tau = g.a of its poses) holds feasible poses only on one side:
    its tau term over that part (placement.tau_classify's f_lo, f_hi) gives a bound never above the
    full problem's value at feasible poses in the box, never below the bound over the whole interval,
    and above it on many of them (those whose objective grows with tau, towards the limit)."""
    P, full = _problems(tmp_path, seed)
    g = np.asarray(P.field.gradient, float)
    perp = np.array([-g[1], g[0]]) / np.hypot(*g)
    span = float(np.hypot(*P.bed))
    rng = np.random.default_rng(seed + 2)
    checked = raised = bounded = 0
    for br in P.branch_sets:
        lo, hi = _straddling_boxes(P, br, rng, 100)
        fr = P.box_frame(lo, hi, br)
        s = P.box_scales(fr)
        f_lo, f_hi = fr["tau"]
        assert np.all((lo[:, -1] <= f_lo) & (f_lo <= f_hi) & (f_hi <= hi[:, -1]))
        centres = tuple(fr[k] for k in ("cq", "cok", "cpos", "a_c"))
        args = (lo, hi, br, fr["ang_lo"], fr["ang_hi"], fr["status"])
        one = P._second_order(*args, s + fr["tau"], centres=centres, linear_scales=True)
        # the same bound over the whole tau interval of each box (the symmetric term)
        both = P._second_order(*args, s + (lo[:, -1], hi[:, -1]), centres=centres, linear_scales=True)
        fin = np.isfinite(one)
        assert np.all(one[fin] >= both[fin] - 1e-12 * np.abs(both[fin]))
        raised += int(np.sum(one[fin] > both[fin] + 1e-9 * np.abs(both[fin])))
        bounded += int(fin.sum())
        for b in np.flatnonzero(fin):
            q = rng.uniform(lo[b], hi[b], (2000, P.D))
            t = q[:, -1:] * g / float(g @ g) + rng.uniform(-span, span, (len(q), 1)) * perp
            v4 = full.evaluate_points(np.column_stack([q[:, :-1], t]), br, internal=True)
            if np.isfinite(v4).any():
                checked += 1
                assert one[b] <= v4.min(), (lo[b], hi[b], one[b], v4.min())
                # every feasible pose's tau lies in the box's feasible part
                k = np.isfinite(v4)
                assert np.all((q[k, -1] >= f_lo[b] - 1e-12) & (q[k, -1] <= f_hi[b] + 1e-12))
    assert checked >= 15 and raised >= 0.25 * bounded, (checked, raised, bounded)


@pytest.mark.parametrize("seed", SEEDS)
def test_local_solve_candidates_keep_tau_inside_its_feasible_interval(tmp_path, seed):
    """placement.into_offset_box under tau: a closing pose's tau moves to the nearest point of [g.a, g.b],
    where every joint is inside the bed less its margin (so a pattern search's step of shape or turn
    follows the bed's limit instead of leaving the feasible set); a tau already inside is unchanged."""
    from pipeline.optimizer.placement import into_offset_box

    P, _ = _problems(tmp_path, seed)
    rng = np.random.default_rng(seed + 3)
    X, Y = P.bed
    m = P.margin
    moved = 0
    for br in P.branch_sets:
        q = rng.uniform(P.dlo, P.dhi, (3000, P.D))
        r = into_offset_box(P, q, br)
        assert np.array_equal(r[:, :-1], q[:, :-1])
        pos, ok = P.poses(r, br)
        lo, hi = pos.min(axis=1), pos.max(axis=1)
        fits = ok & np.all(hi - lo <= np.array([X, Y]) - 2 * m, axis=1)
        inside = np.all((lo >= m - 1e-9) & (hi <= np.array([X, Y]) - m + 1e-9), axis=1)
        assert np.all(inside[fits])
        pos0, _ = P.poses(q, br)
        was = np.all((pos0.min(axis=1) >= m) & (pos0.max(axis=1) <= np.array([X, Y]) - m), axis=1) & ok
        assert np.array_equal(r[was], q[was])
        moved += int(np.sum(fits & ~was))
    assert moved >= 100, moved
