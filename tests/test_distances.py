"""Extremal distances: closed forms, brute force on dense samples, scaling, overlap, certified error."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from scipy.spatial import cKDTree

from pipeline.distances import Extremal, PairDistance, angle_lipschitz, extremal, variability
from pipeline.regions import (BoxRegion, CircleRegion, EllipseRegion, PointsRegion, PolygonRegion,
                              convex_hull, make_region)

TOL = 1e-9


def _unit(t):
    t = np.asarray(t, dtype=float)
    return np.stack([np.cos(t), np.sin(t)], axis=-1)


# ---------------------------------------------------------------------------------------------
# brute force on dense samples
# ---------------------------------------------------------------------------------------------

def _boundary_samples(R, h):
    """Boundary samples with spacing <= h (every boundary point within h/2 of one)."""
    if R.kind == "points":
        return np.array(R.points)
    if R.smooth:
        n = max(64, int(math.ceil(2 * math.pi * R.circumradius / h)))
        return R.boundary(n)
    v = np.array(R.vertices if R.kind == "polygon" else R.hull())
    out = []
    for k in range(len(v)):
        a, b = v[k], v[(k + 1) % len(v)]
        m = max(1, int(math.ceil(np.hypot(*(b - a)) / h)))
        t = np.arange(m)[:, None] / m
        out.append(a + (b - a) * t)
    return np.concatenate(out)


def _inside(R, p):
    """Exact membership of points p (n,2) in region R (relative coordinates)."""
    if R.kind == "points":
        return np.zeros(len(p), dtype=bool)
    if R.smooth:
        w = np.linalg.solve(R.matrix, p.T).T
        return np.hypot(*w.T) <= 1.0
    v = np.array(R.vertices if R.kind == "polygon" else R.hull())
    a, b = v, np.roll(v, -1, axis=0)
    px, py = p[:, None, 0], p[:, None, 1]
    cond = (a[:, 1] > py) != (b[:, 1] > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return (np.count_nonzero(cond & (px < xint), axis=1) % 2) == 1


def brute(Ri, Rj, d, h=0.004):
    """(dmin_s, dmax_s, bound): sampled extremal distances, |true - sampled| <= bound."""
    A = _boundary_samples(Ri, h)
    B = _boundary_samples(Rj, h) + d
    # D_max: farthest pair (the maxima lie on the boundaries, theorem 1)
    ha, hb = convex_hull(A), convex_hull(B)
    dmax = np.hypot(*(hb[None, :, :] - ha[:, None, :]).transpose(2, 0, 1)).max()
    # D_min: 0 if a boundary sample of one lies in the other, else nearest pair of samples
    if _inside(Rj, A - d).any() or _inside(Ri, B).any():
        dmin = 0.0
    else:
        dmin = float(cKDTree(B).query(A)[0].min())
    return dmin, float(dmax), 2 * h


def check_against_brute(Ri, Rj, d, h=0.004):
    e = extremal(Ri, Rj, d[None])
    dmin_s, dmax_s, bound = brute(Ri, Rj, d, h)
    assert 0 <= e.err[0] <= TOL
    assert e.dmax[0] >= dmax_s - 1e-9 - e.err[0], (e, dmax_s)
    assert e.dmax[0] <= dmax_s + bound, (e, dmax_s)
    assert e.dmin[0] <= dmin_s + 1e-9 + e.err[0], (e, dmin_s)
    assert e.dmin[0] >= dmin_s - bound, (e, dmin_s)
    assert e.dmin[0] >= 0 and e.dmin[0] <= e.dmax[0]
    return e


# ---------------------------------------------------------------------------------------------
# strategies
# ---------------------------------------------------------------------------------------------

sizes = st.floats(0.02, 1.0)
angles = st.floats(0.0, 2 * math.pi)


@st.composite
def convex_polygons(draw):
    n = draw(st.integers(3, 9))
    base = np.arange(n) * 2 * np.pi / n
    # jitter < 1/4 of the spacing keeps every angular gap < pi: the hull contains the origin
    jit = np.array(draw(st.lists(st.floats(-0.2, 0.2), min_size=n, max_size=n))) * (2 * np.pi / n)
    r = np.array(draw(st.lists(sizes, min_size=n, max_size=n)))
    pts = r[:, None] * _unit(base + jit + draw(angles))
    return PolygonRegion(convex_hull(pts))


@st.composite
def star_polygons(draw):
    n = draw(st.integers(4, 12))
    base = np.arange(n) * 2 * np.pi / n
    jit = np.array(draw(st.lists(st.floats(-0.4, 0.4), min_size=n, max_size=n))) * (2 * np.pi / n)
    r = np.array(draw(st.lists(sizes, min_size=n, max_size=n)))
    return PolygonRegion(r[:, None] * _unit(base + jit + draw(angles)))


@st.composite
def ellipses(draw):
    a = draw(sizes)
    b = a * draw(st.floats(0.1, 1.0))
    return EllipseRegion(a, b, draw(angles))


@st.composite
def point_sets(draw):
    n = draw(st.integers(3, 12))
    base = np.arange(n) * 2 * np.pi / n
    jit = np.array(draw(st.lists(st.floats(-0.2, 0.2), min_size=n, max_size=n))) * (2 * np.pi / n)
    r = np.array(draw(st.lists(sizes, min_size=n, max_size=n)))
    return PointsRegion(r[:, None] * _unit(base + jit))


@st.composite
def boxes(draw):
    return BoxRegion(draw(sizes), draw(sizes), draw(st.sampled_from([0.0, draw(angles)])))


circles = sizes.map(CircleRegion)
any_region = st.one_of(convex_polygons(), star_polygons(), ellipses(), point_sets(), boxes(), circles)
offsets = st.tuples(st.floats(0.0, 4.0), angles).map(lambda p: p[0] * _unit(p[1]))

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])


@settings(max_examples=40, **SETTINGS)
@given(convex_polygons(), convex_polygons(), offsets)
def test_convex_polygons_brute(Ri, Rj, d):
    check_against_brute(Ri, Rj, d)


@settings(max_examples=40, **SETTINGS)
@given(star_polygons(), st.one_of(star_polygons(), convex_polygons(), point_sets()), offsets)
def test_nonconvex_polygons_brute(Ri, Rj, d):
    check_against_brute(Ri, Rj, d)
    check_against_brute(Rj, Ri, d)


@settings(max_examples=40, **SETTINGS)
@given(ellipses(), st.one_of(ellipses(), circles), offsets)
def test_ellipses_brute(Ri, Rj, d):
    check_against_brute(Ri, Rj, d)


@settings(max_examples=30, **SETTINGS)
@given(point_sets(), point_sets(), offsets)
def test_point_sets_brute(Ri, Rj, d):
    e = check_against_brute(Ri, Rj, d)
    # point sets are exact: the nearest pair and the farthest pair of the points themselves
    D = np.hypot(*(np.array(Rj.points)[None] + d - np.array(Ri.points)[:, None]).transpose(2, 0, 1))
    assert e.dmin[0] == pytest.approx(D.min(), abs=1e-14)
    assert e.dmax[0] == pytest.approx(D.max(), abs=1e-14)


@settings(max_examples=40, **SETTINGS)
@given(st.one_of(ellipses(), circles), st.one_of(convex_polygons(), star_polygons(), point_sets(), boxes()),
       offsets, st.booleans())
def test_mixtures_brute(Re, Rp, d, swap):
    Ri, Rj = (Rp, Re) if swap else (Re, Rp)
    check_against_brute(Ri, Rj, d)


@settings(max_examples=25, **SETTINGS)
@given(any_region, any_region, offsets)
def test_any_pair_brute(Ri, Rj, d):
    check_against_brute(Ri, Rj, d)


# ---------------------------------------------------------------------------------------------
# smooth path against tight polygonal brackets (independent of sampling)
# ---------------------------------------------------------------------------------------------

def _ngons(E, N=1000):
    w = _unit(np.arange(N) * 2 * np.pi / N)
    inner = w @ np.asarray(E.matrix).T
    return PolygonRegion(inner, _trusted=True), PolygonRegion(inner / math.cos(math.pi / N), _trusted=True)


@settings(max_examples=40, **SETTINGS)
@given(ellipses(), st.one_of(ellipses(), boxes(), convex_polygons(), star_polygons(), point_sets()),
       st.floats(0.0, 6.0), angles, st.booleans())
def test_smooth_within_polygon_brackets(E, R, L, t, swap):
    """E_in (inscribed N-gon) c E c E_out: D_max, D_min of E lie between those of the polygons."""
    d = L * _unit(t)
    Ein, Eout = _ngons(E)
    Rin, Rout = (_ngons(R) if R.smooth else (R, R))
    pair = (lambda a, b: (b, a)) if swap else (lambda a, b: (a, b))
    e = extremal(*pair(E, R), d[None])
    lo = extremal(*pair(Ein, Rin), d[None])
    hi = extremal(*pair(Eout, Rout), d[None])
    assert e.err[0] <= TOL
    assert lo.dmax[0] - 1e-12 <= e.dmax[0] + e.err[0] and e.dmax[0] - e.err[0] <= hi.dmax[0] + 1e-12
    assert hi.dmin[0] - 1e-12 <= e.dmin[0] + e.err[0] and e.dmin[0] - e.err[0] <= lo.dmin[0] + 1e-12


def test_smooth_fast_and_fallback_agree():
    """Both sides of the fast-path threshold |d| ~ sqrt(2) rho give continuous, certified values."""
    Ri = EllipseRegion(0.3, 0.1, 0.3)
    Rj = BoxRegion(0.2, 0.05, 0.2)
    rho = Ri.circumradius + Rj.circumradius
    L = np.linspace(1.3, 1.5, 41) * rho
    d = L[:, None] * _unit(0.7)
    e = extremal(Ri, Rj, d)
    assert np.all(e.err <= TOL)
    assert np.all(np.abs(np.diff(e.dmin)) <= np.diff(L) + 1e-9)  # 1-Lipschitz in the translation
    assert np.all(np.abs(np.diff(e.dmax)) <= np.diff(L) + 1e-9)


# ---------------------------------------------------------------------------------------------
# closed forms
# ---------------------------------------------------------------------------------------------

@settings(max_examples=50, **SETTINGS)
@given(sizes, sizes, st.floats(2.5, 100.0))
def test_two_circles_variability_constant(r1, r2, L):
    Ri, Rj = CircleRegion(r1), CircleRegion(r2)
    t = np.linspace(0, 2 * np.pi, 73)
    d = L * _unit(t)
    v = variability(Ri, Rj, d)
    assert np.allclose(v, 2 * (r1 + r2), atol=1e-12)
    e = extremal(Ri, Rj, d)
    assert np.allclose(e.dmax, L + r1 + r2) and np.allclose(e.dmin, L - r1 - r2)
    # the same circles as ellipses through the general smooth path
    g = extremal(EllipseRegion(r1, r1 * (1 + 1e-12)), EllipseRegion(r2, r2), d)
    assert np.allclose(g.dmax, L + r1 + r2, atol=1e-9) and np.allclose(g.dmin, L - r1 - r2, atol=1e-9)
    assert angle_lipschitz(Ri, Rj, L) == 0.0


def _box_closed_form(hi, hj, d):
    """D_max = the farthest corner sum |(|dx| + Ax, |dy| + Ay)|; D_min from the gaps (0 on overlap)."""
    A = np.asarray(hi) + np.asarray(hj)
    ad = np.abs(d)
    corners = np.array([[sx * A[0], sy * A[1]] for sx in (-1, 1) for sy in (-1, 1)])
    dmax = np.hypot(*(d[:, None, :] + corners[None]).transpose(2, 0, 1)).max(1)
    assert np.allclose(dmax, np.hypot(ad[:, 0] + A[0], ad[:, 1] + A[1]))
    gx, gy = np.maximum(ad[:, 0] - A[0], 0), np.maximum(ad[:, 1] - A[1], 0)
    return np.hypot(gx, gy), dmax


@settings(max_examples=40, **SETTINGS)
@given(sizes, sizes, sizes, sizes, st.floats(0.0, 50.0), angles)
def test_two_boxes_closed_form(a1, b1, a2, b2, L, t):
    d = L * _unit(np.array([t, t + 0.5, t + 1.0, t + 2.0]))
    dmin, dmax = _box_closed_form((a1, b1), (a2, b2), d)
    for Ri, Rj in [
        (BoxRegion(a1, b1), BoxRegion(a2, b2)),                               # closed form path
        (PolygonRegion(BoxRegion(a1, b1).hull()), PolygonRegion(BoxRegion(a2, b2).hull())),  # polygons
        (BoxRegion(a1, b1, 2 * math.pi), BoxRegion(a2, b2, 2 * math.pi)),     # rotated-box path
    ]:
        e = extremal(Ri, Rj, d)
        assert np.allclose(e.dmax, dmax, atol=1e-12, rtol=1e-13)
        assert np.allclose(e.dmin, dmin, atol=1e-12, rtol=1e-13)
    # general smooth path: a box against a tiny circle tends to the box with no width
    e = extremal(BoxRegion(a1, b1), CircleRegion(1e-9), d)
    dmin0, dmax0 = _box_closed_form((a1, b1), (0, 0), d)
    assert np.allclose(e.dmax, dmax0, atol=2e-9) and np.allclose(e.dmin, dmin0, atol=2e-9)


def test_paper_link_long_distance_formula():
    """For a long link along angle t, D_max ~ L + widths: compare first order (error O(size^2/L))."""
    Ri, Rj = make_region({"box": [0.1, 0.025]}), make_region({"box": [0.05, 0.05]})
    L = 100.0
    t = np.linspace(0, np.pi, 19)
    u = _unit(t)
    e = extremal(Ri, Rj, L * u)
    w = Ri.width(u) + Rj.width(u)
    assert np.allclose(e.dmax - e.dmin, w, atol=(0.2 ** 2) / L)
    # optimum along the tighter (y) axis
    assert np.argmin(e.dmax - e.dmin) == 9


# ---------------------------------------------------------------------------------------------
# overlap, non-convex boundaries, large point sets
# ---------------------------------------------------------------------------------------------

REGS = [
    {"box": [0.1, 0.025]}, {"box": {"hx": 0.1, "hy": 0.03, "angle_deg": 25}}, {"circle": 0.05},
    {"ellipse": {"a": 0.1, "b": 0.02, "angle_deg": 30}},
    {"polygon": [[0.2, 0], [0.03, 0.03], [0, 0.2], [-0.2, 0], [0, -0.2]]},
    {"points": [[0.05, 0], [-0.02, 0.04], [0, -0.03], [0.01, 0.01]]},
]


@pytest.mark.parametrize("a", REGS)
@pytest.mark.parametrize("b", REGS)
def test_overlap_gives_zero(a, b):
    Ri, Rj = make_region(a), make_region(b)
    d = np.array([[0.0, 0.0], [0.001, -0.002], [0.01, 0.0]])
    e = extremal(Ri, Rj, d)
    if Ri.kind == "points" and Rj.kind == "points":
        P, Q = np.array(Ri.points), np.array(Rj.points)
        expect = [np.hypot(*(Q[None] + dd - P[:, None]).transpose(2, 0, 1)).min() for dd in d]
        assert np.allclose(e.dmin, expect)
    else:
        assert np.all(e.dmin <= e.err) and np.all(e.dmin >= 0)
    assert np.all(e.err <= TOL)


def test_nested_regions_zero():
    big = make_region({"polygon": [[2, 0], [0.3, 0.3], [0, 2], [-2, 0], [0, -2]]})
    small = make_region({"box": [0.05, 0.05]})
    e = extremal(big, small, np.array([[-1.0, 0.2], [0.0, -1.0]]))
    assert np.all(e.dmin == 0)
    e = extremal(small, big, np.array([[1.0, -0.2]]))
    assert e.dmin[0] == 0


def test_nonconvex_uses_true_boundary():
    """A point in the notch of a U: D_min is the notch wall distance, not 0 as with the hull."""
    U = make_region({"polygon": [[-1, -1], [1, -1], [1, 2], [0.5, 2], [0.5, 0.5], [-0.5, 0.5], [-0.5, 2], [-1, 2]]})
    P = make_region({"points": [[0, 0]]})
    e = extremal(U, P, np.array([[0.0, 1.25], [0.0, 1.0]]))
    assert e.dmin == pytest.approx([0.5, 0.5])
    assert e.dmax[0] == pytest.approx(math.hypot(1, 2.25))
    c = extremal(U, CircleRegion(0.1), np.array([[0.0, 1.25]]))
    assert c.dmin[0] == pytest.approx(0.4, abs=1e-9) and c.err[0] <= TOL
    e2 = extremal(P, U, np.array([[0.0, -1.25]]))  # the same, seen from the other joint
    assert e2.dmin[0] == pytest.approx(0.5)


def test_large_point_sets_kdtree():
    rng = np.random.default_rng(3)
    P = np.concatenate([[[0, 0]], rng.normal(0, 0.1, (199, 2))])
    Q = np.concatenate([[[0, 0]], rng.normal(0, 0.1, (199, 2))])
    Ri, Rj = PointsRegion(P), PointsRegion(Q)
    d = np.array([[0.5, 0.1], [0.05, 0.0], [3.0, -2.0]])
    s = np.array([[1.0, 1.1], [0.9, 1.0], [1.2, 0.8]])
    for si, sj in [(None, None), (s, s[::-1])]:
        e = extremal(Ri, Rj, d, si, sj)
        for k in range(len(d)):
            A = P * (1 if si is None else si[k])
            B = Q * (1 if sj is None else sj[k]) + d[k]
            D = np.hypot(*(B[None] - A[:, None]).transpose(2, 0, 1))
            assert e.dmin[k] == pytest.approx(D.min(), abs=1e-14)
            assert e.dmax[k] == pytest.approx(D.max(), abs=1e-14)


# ---------------------------------------------------------------------------------------------
# scaling, API
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("a", REGS)
@pytest.mark.parametrize("b", REGS)
def test_scaled_poses_match_scaled_regions(a, b):
    Ri, Rj = make_region(a), make_region(b)
    rng = np.random.default_rng(7)
    K = 6
    d = rng.uniform(0.05, 2.0, (K, 1)) * _unit(rng.uniform(0, 2 * np.pi, K))
    d[0] = [0.0, 0.0]
    si = rng.uniform(0.5, 2.0, (K, 2))
    sj = rng.uniform(0.5, 2.0, (K, 2))
    e = extremal(Ri, Rj, d, si, sj)
    for k in range(K):
        f = extremal(Ri.scaled(*si[k]), Rj.scaled(*sj[k]), d[k:k + 1])
        tol = e.err[k] + f.err[0] + 1e-12
        assert abs(e.dmax[k] - f.dmax[0]) <= tol and abs(e.dmin[k] - f.dmin[0]) <= tol
    # unit scales are the unscaled case
    u = extremal(Ri, Rj, d, np.ones((K, 2)), np.ones((K, 2)))
    v = extremal(Ri, Rj, d)
    assert np.allclose(u.dmax, v.dmax) and np.allclose(u.dmin, v.dmin)


def test_api_shapes_and_pair_object():
    Ri, Rj = make_region({"box": [0.1, 0.025]}), make_region({"ellipse": {"a": 0.05, "b": 0.02}})
    e = extremal(Ri, Rj, np.array([10.0, 0.0]))
    assert isinstance(e, Extremal) and np.ndim(e.dmin) == 0
    # farthest: box corner (-0.1, -+0.025) and the ellipse point maximising the distance
    t = np.linspace(0, 2 * np.pi, 2_000_001)
    ex, ey = 0.05 * np.cos(t), 0.02 * np.sin(t)
    far = np.hypot(10.1 + ex, 0.025 + np.abs(ey)).max()
    assert e.dmax == pytest.approx(far, abs=1e-9) and e.dmin == pytest.approx(9.85, abs=1e-12)
    pd = PairDistance(Ri, Rj)
    d = np.array([[10.0, 0.0], [0.0, 10.0]])
    f = pd(d)
    assert f.dmin.shape == (2,) and f.err.shape == (2,)
    far2 = np.hypot(0.1 + np.abs(ex), 10.025 + ey).max()
    assert np.allclose(f.dmax, [far, far2], atol=1e-9, rtol=0)
    assert np.allclose(f.dmin, [9.85, 10 - 0.025 - 0.02], atol=1e-12, rtol=0)
    assert np.allclose(variability(Ri, Rj, d), f.dmax - f.dmin)


def test_angle_lipschitz_bounds_variability():
    Ri = make_region({"box": {"hx": 0.1, "hy": 0.02, "angle_deg": 10}})
    Rj = make_region({"ellipse": {"a": 0.08, "b": 0.03, "angle_deg": 70}})
    L = 2.0
    lip = angle_lipschitz(Ri, Rj, L)
    rho = Ri.circumradius + Rj.circumradius
    assert lip == pytest.approx(2 * L * rho / (L - rho))
    t = np.linspace(0, 2 * np.pi, 20001)
    e = extremal(Ri, Rj, L * _unit(t))
    V = e.dmax - e.dmin
    slope = np.abs(np.diff(V)) / np.diff(t)
    assert slope.max() <= lip
    assert angle_lipschitz(Ri, Rj, 0.1) == math.inf


def test_many_poses_vectorized():
    """The optimizer's workload: 10^4 poses at once, all certified."""
    K = 10000
    t = np.linspace(0, 2 * np.pi, K)
    d = 50 * _unit(t)
    s = 1 + 0.01 * np.random.default_rng(0).random((K, 2))
    for a, b in [({"box": [0.1, 0.025]}, {"box": [0.05, 0.05]}),
                 ({"ellipse": {"a": 0.1, "b": 0.03, "angle_deg": 20}}, {"box": [0.1, 0.025]})]:
        e = extremal(make_region(a), make_region(b), d, s, s[::-1])
        assert e.dmin.shape == (K,) and np.all(e.err <= TOL)
        assert np.all(e.dmax > 50) and np.all(e.dmin < 50)
