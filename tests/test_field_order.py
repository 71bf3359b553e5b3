"""The field's linear scale terms in the second-order bound (pipeline/optimizer/field_order.py): never
above sampled objective values at feasible poses, second order in the placement at an optimum, and the
witness points behind the scaled witnesses."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from pipeline.bench import _region, random_spec
from pipeline.kinematics import Linkage
from pipeline.optimizer import bounds
from pipeline.optimizer.bounds import Witness, witness_points
from pipeline.optimizer.problem import Problem
from pipeline.optimizer.search import parametrization
from pipeline.regions import make_region
from pipeline.spec import load_spec


def _problem(tmp_path, seed):
    p = tmp_path / f"f{seed}.yaml"
    p.write_text(yaml.safe_dump(random_spec("fourbar_field", seed), sort_keys=False))
    mech = load_spec(p)
    return Problem(mech, parametrization(mech, Linkage))


def _random_box(P, rng, e_lo, e_hi):
    """A random box of pose variables, its relative widths 10^U(e_lo, e_hi) per variable, in the domain."""
    c = rng.uniform(P.dlo, P.dhi)
    w = (P.dhi - P.dlo) * 10.0 ** rng.uniform(e_lo, e_hi, P.D)
    return np.maximum(c - w / 2, P.dlo), np.minimum(c + w / 2, P.dhi)


def _random_boxes(P, rng, n, e_lo, e_hi):
    """n random boxes (lo, hi) (n, D), relative widths 10^U(e_lo, e_hi) per box, in the domain."""
    c = rng.uniform(P.dlo, P.dhi, (n, P.D))
    w = (P.dhi - P.dlo) * 10.0 ** rng.uniform(e_lo, e_hi, (n, P.D))
    return np.maximum(c - w / 2, P.dlo), np.minimum(c + w / 2, P.dhi)


def _linear_bound(P, lo, hi, br):
    """evaluate_boxes' bound with every box given the field's linear scale terms."""
    orig = P._second_order
    got = {}

    def forced(*a, **k):
        k["linear_scales"] = True
        got["v"] = orig(*a, **k)
        return got["v"]

    P._second_order = forced
    try:
        lb, bad, _, _ = P.evaluate_boxes(lo, hi, br)
    finally:
        P._second_order = orig
    return got["v"], bad


@pytest.mark.parametrize("seed", [1, 2, 6])  # radial, grid, linear with a non-star region (offset searched)
def test_never_above_sampled_values(tmp_path, seed):
    P = _problem(tmp_path, seed)
    assert not P.uniform and not P.corner and P.field.kind == ("linear", "radial", "grid")[seed % 3]
    rng = np.random.default_rng(seed)
    checked = 0
    for br in P.branch_sets:
        for _ in range(80):
            lo, hi = _random_box(P, rng, -4, -0.6)
            lb, bad = _linear_bound(P, lo[None], hi[None], br)
            if bad[0] or not np.isfinite(lb[0]):
                continue
            q = rng.uniform(lo, hi, (2000, P.D))
            q[:16] = [[lo[k] if (m >> k) & 1 else hi[k] for k in range(P.D)] for m in range(16)]
            v = P.evaluate_points(q, br, internal=True)
            if np.isfinite(v).any():
                checked += 1
                assert lb[0] <= v.min(), (seed, lo, hi, lb[0], v.min())
    assert checked >= 5


def test_second_order_in_the_placement_at_an_optimum(tmp_path, monkeypatch):
    """Radial field (rate > 0) whose optimum puts joint D on the field's centre (the cone tip): boxes
    around it, narrow in the angles, wide in x, y. The scale is convex, so its linearisation's
    quadratic error is one-sided and the bound (which needs only the low side where the objective grows
    with the scales) leaves only the angles' part of the gap (< 1e-6 relative) at 3 % and 1 % of the bed;
    charging that error on both sides (as before) leaves a gap falling with the square of the width."""
    import pipeline.optimizer.field_order as fo

    P = _problem(tmp_path, 7)
    assert P.field.rate > 0
    q = np.array([5.70353692, 6.06352294, 68.02563477, 135.14554688])
    br = (1,)
    v = float(P.evaluate_points(q[None], br, internal=True)[0])

    def gaps():
        out = []
        for r in (3e-2, 1e-2, 1e-3):
            w = (P.dhi - P.dlo) * r
            w[:2] = 1e-6
            lb, bad = _linear_bound(P, (q - w / 2)[None], (q + w / 2)[None], br)
            out.append((v - lb[0]) / v)
        return out

    one = gaps()
    assert all(0 <= g < 1e-6 for g in one), one
    orig = fo.scale_linearization

    def both_sides(*a, **k):
        G, Clo, Chi, near = orig(*a, **k)
        return G, np.maximum(Clo, Chi), np.maximum(Clo, Chi), near

    monkeypatch.setattr(fo, "scale_linearization", both_sides)
    two = gaps()
    assert two[0] > 100 * one[0] and two[1] > 10 * one[1] and 0 <= two[2] < 0.05 * two[1], (one, two)


@pytest.mark.parametrize("rate", [0.003, -0.002])
def test_radial_linearization_penalties_are_one_sided(tmp_path, rate):
    """field_order.scale_linearization under a radial field: s(P) - s(c) - G.(P - c) lies in
    [-Clo, Chi] for joint positions P sampled in boxes around c (some near the centre, the crude or cone
    case), and the quadratic error sits on the rate's side only: for rate > 0 Clo is the chain remainder's
    part alone (0 with eps = 0), for rate < 0 Chi is."""
    from types import SimpleNamespace

    from pipeline.fields import make_field
    from pipeline.optimizer.field_order import scale_linearization

    f = make_field({"radial": {"center": [90.0, 110.0], "rate": rate}})
    rng = np.random.default_rng(4)
    n = 400
    c = rng.uniform(20, 180, (n, 1, 2))
    half = 10 ** rng.uniform(-1, 1.5, (n, 1, 2))
    clo, chi = c - rng.uniform(0, 1, (n, 1, 2)) * half, c + rng.uniform(0, 1, (n, 1, 2)) * half
    s_c = f.scale(c)
    s_lo, s_hi = f.scale_range(clo.reshape(-1, 2), chi.reshape(-1, 2))
    G, Clo, Chi, (near, _) = scale_linearization(SimpleNamespace(field=f), c, s_c, s_lo.reshape(n, 1, 2),
                                                 s_hi.reshape(n, 1, 2), clo, chi, np.zeros((n, 1)))
    lin = ~near[:, 0]
    assert 50 <= lin.sum() < n
    for k in range(n):
        P_ = clo[k, 0] + rng.uniform(0, 1, (500, 2)) * (chi[k, 0] - clo[k, 0])
        dev = f.scale(P_)[:, 0] - s_c[k, 0, 0] - (P_ - c[k, 0]) @ G[k, 0, 0]
        assert np.all(dev >= -Clo[k, 0, 0] - 1e-12) and np.all(dev <= Chi[k, 0, 0] + 1e-12)
    quiet = Clo if rate > 0 else Chi
    loud = Chi if rate > 0 else Clo
    assert np.all(quiet[lin] == 0.0) and np.all(loud[lin] > 0.0)


def test_witness_points_give_the_scaled_witnesses():
    rng = np.random.default_rng(3)
    for t in range(30):
        Ri, Rj = make_region(_region(rng)), make_region(_region(rng))
        wit = Witness(Ri, Rj, 30.0, 1.5)
        phi = rng.uniform(0, 2 * np.pi, 40)
        d = 30.0 * np.stack([np.cos(phi), np.sin(phi)], -1)
        si, sj = rng.uniform(0.8, 1.5, (40, 2)), rng.uniform(0.8, 1.5, (40, 2))
        if t % 2:
            si[:, 1], sj[:, 1] = si[:, 0], sj[:, 0]
        mmax, mmin = wit(d, si, sj)
        ai, aj, bi, bj = witness_points(wit, d, si, sj)
        np.testing.assert_allclose(sj * aj - si * ai, mmax, atol=1e-14)
        np.testing.assert_allclose(sj * bj - si * bi, mmin, atol=1e-14)
        # points of the regions: inside their hull / ellipse (support function bound)
        for r, R in ((ai, Ri), (aj, Rj), (bi, Ri), (bj, Rj)):
            u = rng.normal(size=(40, 2))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            h = np.einsum("ki,ki->k", R.support_point(u), u)
            assert np.all(np.einsum("ki,ki->k", r, u) <= h + 1e-12)


def test_scaled_polygon_witnesses_realise_the_exact_extremes():
    """Under scales the polygonal witnesses (hull-vertex pairs for D_max, the nearest point over every
    vertex-edge segment of the scaled convex pieces for D_min) give |d + m_max| = D_max and
    |d + m_min| = D_min of the exact distances (pipeline.distances), to rounding, for random polygonal
    regions, anisotropic scales and joint vectors whose regions do not overlap."""
    from pipeline.distances import extremal

    rng = np.random.default_rng(11)
    pairs = 0
    while pairs < 12:
        Ri, Rj = make_region(_region(rng)), make_region(_region(rng))
        wit = Witness(Ri, Rj, 30.0, 1.5)
        if not wit.poly:
            continue
        pairs += 1
        phi = rng.uniform(0, 2 * np.pi, 300)
        d = 30.0 * rng.uniform(0.2, 1.0, (300, 1)) * np.stack([np.cos(phi), np.sin(phi)], -1)
        si, sj = rng.uniform(0.8, 1.5, (300, 2)), rng.uniform(0.8, 1.5, (300, 2))
        mmax, mmin = wit(d, si, sj)
        ex = extremal(Ri, Rj, d, si, sj, tol=1e-13)
        np.testing.assert_allclose(np.linalg.norm(d + mmax, axis=1), ex.dmax, rtol=0, atol=1e-11)
        np.testing.assert_allclose(np.linalg.norm(d + mmin, axis=1), ex.dmin, rtol=0, atol=1e-11)


@pytest.mark.parametrize("ri,rj", [
    ({"box": {"hx": 0.03, "hy": 0.05}}, {"polygon": [[0.05, 0], [0.01, 0.01], [0, 0.05], [-0.05, 0], [0, -0.05]]}),
    ({"points": [[0.03, 0.01], [-0.02, 0.03], [0.01, -0.04]]}, {"polygon": [[-0.03, -0.02], [0.04, -0.01], [0.02, 0.03]]}),
])
def test_polygon_witnesses_are_the_farthest_and_nearest_points_of_the_difference(ri, rj):
    """The unscaled polygonal witnesses (chosen by matrix products, in chunks of rows): m_max is the hull
    vertex of M = Rj (+) (-Ri) farthest from -d and m_min the nearest point of M's segments to -d, as a
    brute-force search over every vertex and every segment's foot finds them, to rounding; and m_min lies
    on a segment of M (a point of M, so the witness function stays a minorant)."""
    Ri, Rj = make_region(ri), make_region(rj)
    wit = Witness(Ri, Rj, 40.0)
    rng = np.random.default_rng(5)
    L = 40.0 * rng.uniform(0.02, 1.0, 1500)  # long and short joint vectors: the nearest segment changes
    phi = rng.uniform(0, 2 * np.pi, 1500)
    d = L[:, None] * np.stack([np.cos(phi), np.sin(phi)], -1)
    mmax, mmin = wit(d)
    far = np.linalg.norm(d[:, None, :] + wit.wmax[None], axis=2).max(1)
    ab = wit.sb - wit.sa
    den = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    t = np.clip(np.einsum("kij,ij->ki", -d[:, None, :] - wit.sa[None], ab) / den, 0, 1)
    near = np.linalg.norm(d[:, None, :] + wit.sa[None] + t[..., None] * ab[None], axis=2).min(1)
    np.testing.assert_allclose(np.linalg.norm(d + mmax, axis=1), far, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d + mmin, axis=1), near, rtol=0, atol=1e-12)
    assert len(d) > 2 * bounds.WITNESS_CHUNK  # more than one chunk
    # on a segment: collinear with its ends and between them
    e, m = ab[None], mmin[:, None, :] - wit.sa[None]
    cross = np.abs(e[..., 0] * m[..., 1] - e[..., 1] * m[..., 0])
    along = np.einsum("kij,ij->ki", mmin[:, None, :] - wit.sa[None], ab) / den
    on = (cross <= 1e-15) & (along >= -1e-12) & (along <= 1 + 1e-12)
    assert on.any(axis=1).all()


@pytest.mark.parametrize("seed", [1, 2])  # radial, grid
def test_a_cut_skips_only_boxes_the_search_prunes(tmp_path, seed):
    """evaluate_boxes(cut=c) computes the dearer linear-scales bound only for boxes whose cheaper bound
    is at most c: every box whose full bound is at most c gets the same bound, every other one a bound
    above c (so the search prunes the same boxes), and some boxes skip the dearer bound."""
    P = _problem(tmp_path, seed)
    lo, hi = _random_boxes(P, np.random.default_rng(1), 600, -4, -0.5)
    br = P.branch_sets[0]
    full, bad, _, _ = P.evaluate_boxes(lo, hi, br)
    ok = ~bad & np.isfinite(full)
    cut = float(np.quantile(full[ok], 0.4))
    part, _, _, _ = P.evaluate_boxes(lo, hi, br, cut=cut)
    low = ok & (full <= cut)
    assert low.sum() >= 50
    np.testing.assert_array_equal(part[low], full[low])
    assert np.all(part[ok & ~low] > cut)
    assert np.any(part[ok & ~low] < full[ok & ~low])  # the dearer bound was skipped there


def test_cheap_pass_unchanged_and_full_pass_only_raises_the_box_bound(tmp_path):
    """evaluate_boxes takes the max of the cheap bound and the linear one."""
    P = _problem(tmp_path, 1)
    lo, hi = _random_boxes(P, np.random.default_rng(0), 400, -4, -1)
    br = P.branch_sets[0]
    lb, bad, _, _ = P.evaluate_boxes(lo, hi, br)
    orig = P._second_order
    P._second_order = lambda *a, **k: orig(*a, **{**k, "linear_scales": False})
    try:
        lb0, _, _, _ = P.evaluate_boxes(lo, hi, br)
    finally:
        P._second_order = orig
    ok = ~bad & np.isfinite(lb0)
    assert np.all(lb[ok] >= lb0[ok])


@pytest.mark.parametrize("ri,rj", [
    ({"box": {"hx": 0.03, "hy": 0.05}}, {"ellipse": {"a": 0.04, "b": 0.02, "angle_deg": 10}}),
    ({"circle": {"r": 0.03}}, {"polygon": [[-0.03, -0.02], [0.04, -0.01], [0.02, 0.03], [-0.02, 0.02]]}),
    ({"ellipse": {"a": 0.05, "b": 0.03, "angle_deg": 20}}, {"points": [[-0.03, -0.05], [0.04, 0.02], [0.0, 0.045],
                                                                     [0.007, 0.068], [-0.042, 0.008]]}),
    ({"points": [[0.03, 0.01], [-0.02, 0.03], [0.01, -0.04]]}, {"circle": {"r": 0.05}}),
    ({"circle": {"r": 0.04}}, {"polygon": [[0.05, 0], [0.01, 0.01], [0, 0.05], [-0.05, 0], [0, -0.05]]}),
])
def test_mixed_pair_witness_is_a_minorant_close_to_the_variability(ri, rj):
    """A polygon or a point set with a smooth region: the D_min witness is the nearest over the convex
    pieces (a point set's points, a non-convex polygon's triangles), sliding along a piece's edge (not its
    vertex), so the witness function stays below V and within rounding-scale of it."""
    from pipeline import distances

    Ri, Rj = make_region(ri), make_region(rj)
    wit = Witness(Ri, Rj, 40.0)
    phi = np.random.default_rng(0).uniform(0, 2 * np.pi, 3000)
    d = 40.0 * np.stack([np.cos(phi), np.sin(phi)], -1)
    mmax, mmin = wit(d)
    ex = distances.PairDistance(Ri, Rj, tol=1e-12)(d)
    V = np.asarray(ex.dmax) - np.asarray(ex.dmin)
    psi = np.linalg.norm(d + mmax, axis=1) - np.linalg.norm(d + mmin, axis=1)
    assert np.all(psi <= V + 2 * np.asarray(ex.err) + 1e-15)
    assert np.max((V - psi) / V) < 1e-6


@pytest.mark.parametrize("seed", [1, 2])  # radial, grid
def test_the_cheap_bound_takes_its_curvature_from_the_centres_scales(tmp_path, seed):
    """A box centre whose joints lie off the bed can see scales above the bed's largest; the witnesses
    taken there curve more than the pair's bed-wide K allows, so the cheap second-order bound takes K
    from the centre's own scales: equal to the bed-wide K at the bed's largest scale, larger above it."""
    from pipeline.optimizer.second_order import _centre_k

    P = _problem(tmp_path, seed)
    for p in P.pairs:
        at_bed = np.full((1, 2), P.smax_bed)
        assert _centre_k(P, p, at_bed, at_bed)[0] == pytest.approx(p.wit.K, rel=1e-12)
        above = 1.5 * at_bed
        assert _centre_k(P, p, above, above)[0] > p.wit.K
        huge = np.full((1, 2), 10.0 * p.length / (P.rho[p.i] + P.rho[p.j]))
        assert _centre_k(P, p, huge, huge)[0] == np.inf


@pytest.mark.parametrize("family,seed", [("fourbar", 5), ("fourbar_field", 1), ("fourbar_field", 2)])
def test_subdivided_pair_bound_never_above_sampled_values(tmp_path, family, seed):
    """Problem._subdivided (the first-order bound of boxes with toggles, over pieces of each pair's
    direction interval) is never above the pair's variability sampled over the interval at the same
    scales, for intervals of every width; more pieces never give less on a fine interval's pieces."""
    p = tmp_path / f"s{seed}.yaml"
    p.write_text(yaml.safe_dump(random_spec(family, seed), sort_keys=False))
    mech = load_spec(p)
    P = Problem(mech, parametrization(mech, Linkage))
    rng = np.random.default_rng(seed)
    n = 60
    for pr in P.pairs:
        a_lo = rng.uniform(0, 2 * np.pi, n)
        a_hi = a_lo + 10.0 ** rng.uniform(-4, 0.5, n)
        si = sj = None
        if not P.uniform:
            smin, smax = P.field.scale_range(np.zeros((1, 2)), np.array([P.bed]))
            si, sj = (rng.uniform(smin[0], smax[0], (n, 2)) for _ in range(2))
        lb = P._subdivided(pr, a_lo, a_hi, si, sj, pieces=4)
        t = np.linspace(0, 1, 401)
        ang = (a_lo[:, None] + t * (a_hi - a_lo)[:, None]).ravel()
        d = pr.length * np.stack([np.cos(ang), np.sin(ang)], -1)
        rep = (lambda s: None if s is None else np.repeat(s, len(t), axis=0))
        dmin, dmax, _ = P.pair_values(pr, d, rep(si), rep(sj))
        v = (dmax - dmin).reshape(n, len(t)).min(axis=1)
        assert np.all(lb <= v), (pr.link, np.max(lb - v))
        # refined: the bound's loss shrinks with the pieces (within the sampled minimum's reach)
        lb16 = P._subdivided(pr, a_lo, a_hi, si, sj, pieces=16)
        assert np.all(lb16 <= v)
        assert np.all(v - lb16 <= 0.5 * pr.lip * (a_hi - a_lo) / 16 + (v - lb) + 1e-12)


def test_toggle_boxes_bound_never_above_sampled_values(tmp_path):
    """evaluate_boxes' lower bound on boxes where some configuration does not close (status 2, where the
    subdivided first-order bound applies) is never above the objective sampled at feasible poses."""
    P = _problem(tmp_path, 2)  # grid field, a non-Grashof four-bar (toggles)
    rng = np.random.default_rng(7)
    checked = 0
    for br in P.branch_sets:
        for _ in range(120):
            lo, hi = _random_box(P, rng, -3, -0.8)
            iv = P.lk.intervals(lo[None, 1:2], hi[None, 1:2], np.asarray(br, int))
            if int(np.asarray(iv.status)[0]) != 2:
                continue
            checked += _box_bound_checked(P, lo, hi, br, rng)
    assert checked >= 10


def _box_bound_checked(P, lo, hi, br, rng) -> bool:
    """Assert evaluate_boxes' bound of the box [lo, hi] is not above the objective sampled at its feasible
    poses; False when the box is surely infeasible or no sample is feasible (nothing checked)."""
    lb, bad, _, _ = P.evaluate_boxes(lo[None], hi[None], br)
    q = rng.uniform(lo, hi, (1500, P.D))
    v = P.evaluate_points(q, br, internal=True)
    if bad[0] or not np.isfinite(v).any():
        return False
    assert lb[0] <= v.min(), (lo, hi, lb[0], v.min())
    return True


def boxes_checked(P, rng, n: int, e_lo: float, e_hi: float) -> int:
    """:func:`_box_bound_checked` on n random boxes per branch set (relative widths 10^U(e_lo, e_hi)): how
    many were checked."""
    return sum(_box_bound_checked(P, *_random_box(P, rng, e_lo, e_hi), br, rng)
               for br in P.branch_sets for _ in range(n))


def test_grid_terms_bound_the_scales_exactly_for_any_gradient():
    """field_order.GridTerms: for the centre cell's gradient and for random gradients g, s(P) - s(c) -
    g.(P - c) lies in [-Clo, Chi] for points P sampled in boxes of every size around c, most of them
    straddling the grid's cell lines (uneven cells) and some leaving the grid (clamped there), and both
    ends are attained at a box point (the penalties are the exact extremes over the box); the
    choice of grid_gradients stays inside the cells' gradient range."""
    from pipeline.fields import make_field
    from pipeline.optimizer.field_order import grid_gradients, grid_terms

    rng = np.random.default_rng(0)
    f = make_field({"grid": {"x": [10, 100, 190], "y": [0, 70, 200],
                             "sx": rng.uniform(0.8, 1.5, (3, 3)).tolist(), "sy": rng.uniform(0.8, 1.5, (3, 3)).tolist()}})
    n = 300
    c = rng.uniform(0, 200, (n, 1, 2))
    w = 10 ** rng.uniform(0, 2.3, (n, 1, 2))
    blo = np.clip(c - rng.uniform(0, 1, (n, 1, 2)) * w, 0, 200)
    bhi = np.clip(c + rng.uniform(0, 1, (n, 1, 2)) * w, 0, 200)
    terms = grid_terms(f, c, blo, bhi, np.zeros((n, 1)), np.zeros((n, 1, 2)), np.zeros((n, 1, 2)))
    assert terms.fin.all()
    gs = [terms.G, terms.G + rng.normal(0, 0.005, terms.G.shape)]
    gs.append(grid_gradients(terms, rng.uniform(-1, 1, (n, 1, 2)), rng.normal(0, 0.01, (n, 2))))
    assert np.all((gs[2] >= terms.gmin - 1e-15) & (gs[2] <= terms.gmax + 1e-15))
    straddle = out = 0
    for g in gs:
        Clo, Chi = terms.penalties(g)
        for k in range(n):
            P = blo[k, 0] + rng.uniform(0, 1, (3000, 2)) * (bhi[k, 0] - blo[k, 0])
            P[:4] = [[blo[k, 0, 0], blo[k, 0, 1]], [blo[k, 0, 0], bhi[k, 0, 1]], [bhi[k, 0, 0], blo[k, 0, 1]],
                     [bhi[k, 0, 0], bhi[k, 0, 1]]]
            dev = f.scale(P) - f.scale(c[k, 0]) - np.einsum("ex,px->pe", g[k, 0], P - c[k, 0])
            assert np.all(dev >= -Clo[k, 0] - 1e-14) and np.all(dev <= Chi[k, 0] + 1e-14)
            # attained: at a grid node or a box corner; sampling comes close
            span = np.maximum(Clo[k, 0] + Chi[k, 0], 1e-12)
            assert np.all(dev.min(0) <= -Clo[k, 0] + 0.1 * span) and np.all(dev.max(0) >= Chi[k, 0] - 0.1 * span)
            straddle += bool(((blo[k, 0, 0] < 100) & (bhi[k, 0, 0] > 100)) | ((blo[k, 0, 1] < 70) & (bhi[k, 0, 1] > 70)))
            out += bool((blo[k, 0, 0] < 10) | (bhi[k, 0, 0] > 190))
    assert straddle >= len(gs) * n // 4 and out >= len(gs) * n // 10


def test_grid_gradients_make_the_bound_second_order_at_a_valley_optimum(tmp_path):
    """Grid seed 2's optimum puts its ground joint on the line y = 100 and another joint on x = 100, where
    the field's slopes change sign (a valley). Boxes of shrinking width around it: with the gradients
    chosen to cancel the offset's coefficient the bound's loss falls at least 15 times per tenfold
    shrink (second order); with the centre cells' gradients it falls about tenfold (first order)."""
    import pipeline.optimizer.field_order as fo

    P = _problem(tmp_path, 2)
    q, br = VALLEY_OPT, P.branch_sets[0]
    v = float(P.evaluate_points(q[None], br, internal=True)[0])

    def losses():
        out = []
        for r in (1e-3, 1e-4, 1e-5):
            w = (P.dhi - P.dlo) * r
            lb, bad, _, _ = P.evaluate_boxes((q - w / 2)[None], (q + w / 2)[None], br)
            assert not bad[0] and lb[0] <= v
            out.append((v - lb[0]) / v)
        return out

    new = losses()
    assert new[1] < new[0] / 15 and new[2] < new[1] / 15, new
    keep = fo.grid_gradients
    fo.grid_gradients = lambda terms, T, other: terms.G  # the centre cells' gradients
    try:
        old = losses()
    finally:
        fo.grid_gradients = keep
    assert old[2] > 5 * new[2] and old[2] > old[1] / 20, (old, new)


VALLEY_OPT = np.array([0.24783783, 4.97492982, 81.15722376, 99.99999998])


# grid seed 14: at its optimum joint C sits on the bed margin (y = 195); the pose found by a local solve
BED_OPT = np.array([0.6961710624848552, 0.4965461721914211, 81.03322011906249, 139.0688546340808])


def test_bed_margin_term_raises_the_bound_where_the_optimum_is_on_the_margin(tmp_path):
    """The bed margin's Lagrangian term (second_order._bed_lagrangian): over boxes around an optimum on the
    margin, centred inside the bed (where the term's constant -nu g(c) counts), the bound with it is above
    the bound without it and never above the objective at feasible poses of the box (the optimum itself
    among them)."""
    from pipeline.optimizer import second_order as so

    P = _problem(tmp_path, 14)
    br = (1,)
    pos, ok = P.poses(BED_OPT[None], br)
    assert ok[0] and abs(pos[0, :, 1].max() - (P.bed[1] - P.margin)) < 1e-6  # on the margin
    v_opt = float(P.evaluate_points(BED_OPT[None], br, internal=True)[0])
    assert np.isfinite(v_opt)
    rng = np.random.default_rng(14)
    raised = 0
    for r in (1e-4, 3e-4, 1e-3):
        for shift in (0.25, 0.4):
            w = (P.dhi - P.dlo) * r
            c = BED_OPT.copy()
            c[3] -= shift * w[3]  # y: the optimum stays inside the box
            lo, hi = c - w / 2, c + w / 2
            lb, bad = _linear_bound(P, lo[None], hi[None], br)
            orig = so._bed_lagrangian
            so._bed_lagrangian = lambda P_, bound, D, W, lam, lb_, *a, **k: lb_
            try:
                lb0, _ = _linear_bound(P, lo[None], hi[None], br)
            finally:
                so._bed_lagrangian = orig
            assert not bad[0] and np.isfinite(lb[0])
            q = rng.uniform(lo, hi, (4000, P.D))
            v = P.evaluate_points(q, br, internal=True)
            assert lb[0] <= min(v_opt, v.min()), (r, shift, lb[0], v_opt, v.min())
            raised += lb[0] > lb0[0] + 0.05 * (v_opt - lb0[0])
    assert raised >= 4, raised


def test_local_solve_reaches_an_optimum_on_the_margin_that_box_centres_miss(tmp_path):
    """search._local: from a box around the optimum on the bed margin, whose centre lies inside the bed,
    it returns a feasible pose whose value (re-evaluated) is below the centre's and within a tenth of
    the centre's excess over the optimum; and nothing when no sample beats the incumbent."""
    from pipeline.optimizer.search import _local

    P = _problem(tmp_path, 14)
    br = (1,)
    bi = P.branch_sets.index(br)
    v_opt = float(P.evaluate_points(BED_OPT[None], br, internal=True)[0])
    w = (P.dhi - P.dlo) * 1e-3
    c = BED_OPT.copy()
    c[3] -= 0.3 * w[3]
    LO, HI = (c - w / 2)[None], (c + w / 2)[None]
    ub = float(P.evaluate_points(c[None], br, internal=True)[0])
    assert np.isfinite(ub) and ub > v_opt
    got = _local(P, LO, HI, np.array([bi]), np.array([0.0]), ub, np.random.default_rng(0))
    assert got is not None
    v, (q, b) = got
    assert b == bi
    assert float(P.evaluate_points(q[None], br, internal=True)[0]) == pytest.approx(v, rel=1e-12)  # feasible
    assert v < ub and v - v_opt <= 0.1 * (ub - v_opt), (v, v_opt, ub)
    assert _local(P, LO, HI, np.array([bi]), np.array([0.0]), 0.5 * v_opt, np.random.default_rng(0)) is None


def test_local_solves_go_on_after_ones_that_find_nothing(tmp_path, monkeypatch):
    """search: a local solve that finds nothing doubles the wait for the next one, up to
    LOCAL_MAX_EVERY rounds, so a long search keeps solving (the lowest boxes change as it goes on).
    With every solve finding nothing, over a search of R rounds (a random four-bar, small rounds, a
    gap it does not reach) they come at rounds 0, 4, 12, 28, then every 16th: at least R / 16."""
    import pipeline.optimizer.search as S

    calls = []

    def none(P, LO, HI, BR, LB, ub, rng):
        calls.append(1)
        return None

    monkeypatch.setattr(S, "_local", none)
    seen = []
    p = tmp_path / "fourbar11.yaml"  # 7,408 boxes to the gap
    p.write_text(yaml.safe_dump(random_spec("fourbar", 11), sort_keys=False))
    res = S.optimize(load_spec(p), max_boxes=3_000, batch=4, workers=1, time_limit=None,
                     progress=lambda *a: seen.append(a))
    rounds = len(seen) - 1  # progress is called once before the first round
    assert not res.certified and rounds >= 100
    assert len(calls) >= rounds // S.LOCAL_MAX_EVERY
    assert len(calls) <= 4 + rounds // S.LOCAL_MAX_EVERY


# grid seed 17: at its optimum joint C sits on the low y margin and joint D on the low x margin (a local
# solve's pose, the offset in its box)
TWO_EDGES_OPT = np.array([3.6532826950409003, 2.1271943238178825, 24.39494892732405, 24.88635133161491])


def test_two_bed_terms_raise_the_bound_where_two_joints_are_on_the_margin(tmp_path, monkeypatch):
    """second_order._bed_lagrangian with BED_TERMS = 2: over boxes around an optimum with two joints on
    the margin along different axes, centred inside the bed, the bound is never below the bound with one
    term, is above it on most boxes, and never above the objective at feasible poses of the box."""
    from pipeline.optimizer import second_order as so

    P = _problem(tmp_path, 17)
    br = (1,)
    pos, ok = P.poses(TWO_EDGES_OPT[None], br)
    m = P.margin
    assert ok[0] and abs(pos[0, 2, 1] - m) < 1e-6 and abs(pos[0, 3, 0] - m) < 1e-6  # C on y, D on x
    v_opt = float(P.evaluate_points(TWO_EDGES_OPT[None], br, internal=True)[0])
    assert np.isfinite(v_opt)
    rng = np.random.default_rng(17)
    raised = boxes = 0
    for r in (1e-4, 3e-4, 1e-3):
        for shift in (0.25, 0.4):
            w = (P.dhi - P.dlo) * r
            c = TWO_EDGES_OPT.copy()
            c[2:] += shift * w[2:]  # x and y: the optimum stays inside the box, the centre inside the bed
            lo, hi = c - w / 2, c + w / 2
            lb2, bad = _linear_bound(P, lo[None], hi[None], br)
            monkeypatch.setattr(so, "BED_TERMS", 1)
            lb1, _ = _linear_bound(P, lo[None], hi[None], br)
            monkeypatch.setattr(so, "BED_TERMS", 2)
            assert not bad[0] and np.isfinite(lb2[0])
            q = rng.uniform(lo, hi, (4000, P.D))
            v = P.evaluate_points(q, br, internal=True)
            assert lb2[0] <= min(v_opt, v.min()), (r, shift, lb2[0], v_opt, v.min())
            assert lb2[0] >= lb1[0]
            raised += lb2[0] > lb1[0] + 0.05 * (v_opt - lb1[0])
            boxes += 1
    assert raised >= boxes - 2, (raised, boxes)


def test_local_candidates_keep_the_offset_in_its_box(tmp_path):
    """placement.into_offset_box: poses whose offset puts a joint outside the bed less its margin get the
    nearest offset that fits (every joint inside, to rounding; poses already inside unchanged), and the
    shape and turn are never changed."""
    from pipeline.optimizer.placement import into_offset_box

    P = _problem(tmp_path, 17)
    br = (1,)
    rng = np.random.default_rng(0)
    q = rng.uniform(P.dlo, P.dhi, (400, P.D))
    out = into_offset_box(P, q, br)
    assert np.array_equal(out[:, :2], q[:, :2])
    pos, ok = P.poses(out, br)
    pos0, _ = P.poses(q, br)
    X, Y = P.bed
    m = P.margin
    inside0 = np.all((pos0 >= m - 1e-9) & (pos0 <= np.array([X, Y]) - m + 1e-9), axis=(1, 2))
    inside = np.all((pos >= m - 1e-9) & (pos <= np.array([X, Y]) - m + 1e-9), axis=(1, 2))
    turned = pos - out[:, None, -2:]
    fits = np.all(turned.max(1) - turned.min(1) <= np.array([X, Y]) - 2 * m, axis=1)
    assert np.all(inside[ok & fits]) and (ok & fits & ~inside0).sum() >= 50
    assert np.array_equal(out[ok & inside0], q[ok & inside0])
    # the nearest such offset: per axis, on the margin exactly where it moved
    moved = ok & fits & ~inside0
    d = out[moved, -2:] - q[moved, -2:]
    lowx = np.abs(pos[moved].min(1) - m) < 1e-9
    highx = np.abs(pos[moved].max(1) - (np.array([X, Y]) - m)) < 1e-9
    assert np.all((d == 0) | lowx | highx)


@pytest.mark.parametrize("seed", [1, 2, 6])  # radial, grid, linear
def test_a_box_bound_does_not_depend_on_the_other_boxes_of_the_call(tmp_path, seed):
    """Boxes are independent: each box's bound is the same evaluated with 59 others as alone (up to the
    rounding of a batched sum, far inside the bounds' rounding budget). The radial field's cone term
    once carried one box's coefficients into another's: joints near the centre in some boxes of a call
    made the other boxes add their offset coefficients twice, a bound up to 4e-4 lower in a batch (the
    search's rounds, and the pool's halves of them, then depended on what else was in them)."""
    P = _problem(tmp_path, seed)
    lo, hi = _random_boxes(P, np.random.default_rng(3), 60, -3, -0.7)
    br = P.branch_sets[0]
    together = P.evaluate_boxes(lo, hi, br)[0]
    alone = np.array([P.evaluate_boxes(lo[k:k + 1], hi[k:k + 1], br)[0][0] for k in range(len(lo))])
    assert np.isfinite(alone).sum() >= 40
    np.testing.assert_allclose(together, alone, rtol=1e-10, atol=0)


def test_a_max_splits_only_along_the_axes_of_the_links_that_can_raise_its_bound(tmp_path):
    """Random field four-bar 22 (max of the links' variabilities): on a box where the ground link's is the
    largest and the others stay below the box's bound (a live box of its search), only the ground link is
    a contender (problem.contenders), and as the ground link's angle is the rotation alone, the input's
    split score falls to nothing, while without contenders it was comparable to the others'. The reason
    holds: splitting the input gains nothing there, splitting x or y gains."""
    from pipeline.optimizer.problem import contenders, split_scores

    P = _problem(tmp_path, 22)
    assert P.kind == "max" and P.links[0] == "ground"
    lo = np.array([[5.9641173, 1.71805848, 5.0, 28.75]])
    hi = np.array([[5.988661, 1.76714587, 52.5, 52.5]])
    br = P.branch_sets[0]
    lb, _, _, _, sc = P.evaluate_boxes(lo, hi, br, split=True)
    static = split_scores(P, lo, hi, P.box_frame(lo, hi, br))
    assert static[0, 1] > 0.5 * static[0].max()
    assert sc[0, 1] < 1e-9 * sc[0].max()

    def gain(ax):
        L, H = np.repeat(lo, 2, 0), np.repeat(hi, 2, 0)
        H[0, ax] = L[1, ax] = 0.5 * (lo[0, ax] + hi[0, ax])
        return P.evaluate_boxes(L, H, br)[0].min() - lb[0]
    assert gain(1) <= 0.0 < 1e-4 < min(gain(2), gain(3))
    # contenders: the bound's link, and a link whose centre value (plus its slack) reaches the bound
    W = np.array([[1.0, 0.0, 0.0, 0.0], [np.nan] * 4])
    per_link = np.array([[0.30, 0.10, 0.20, 0.25], [0.30, 0.10, 0.20, 0.25]])
    value_c = np.array([[0.31, 0.12, 0.25, 0.27], [0.31, 0.12, 0.25, 0.27]])
    got = contenders(W, per_link, value_c, np.array([0.305, 0.305]))
    np.testing.assert_array_equal(got, [[1, 0, 0, 0], [1, 0, 0, 0]])
    got = contenders(W, per_link, value_c, np.array([0.28, 0.28]))  # 0.30 and 0.29 reach it
    np.testing.assert_array_equal(got, [[1, 0, 1, 1], [1, 0, 1, 1]])
