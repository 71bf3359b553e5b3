"""Exact 2D clearance kernels against independent brute force (hypothesis)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial import ConvexHull

from pipeline import clearance as cl

NSAMP = 180  # points per disc boundary for the brute force
SAG = lambda r: r * (1 - np.cos(np.pi / NSAMP))  # noqa: E731  (inscribed-polygon sagitta)

coord = st.floats(-30, 30, allow_nan=False, allow_infinity=False)
radius = st.floats(0.2, 8, allow_nan=False, allow_infinity=False)
pt = st.tuples(coord, coord)


def hull_strategy(nmin=1, nmax=4, equal=False):
    @st.composite
    def make(draw):
        n = draw(st.integers(nmin, nmax))
        c = np.array([draw(pt) for _ in range(n)])
        if equal:
            r = np.full(n, draw(radius))
        else:
            r = np.array([draw(radius) for _ in range(n)])
        return c, r

    return make()


def polygon_of(c, r):
    """Polygon inscribed in the hull of discs (vertices on the disc boundaries), CCW."""
    t = np.linspace(0, 2 * np.pi, NSAMP, endpoint=False)
    pts = (c[:, None, :] + r[:, None, None] * np.stack([np.cos(t), np.sin(t)], -1)[None]).reshape(-1, 2)
    h = ConvexHull(pts)
    return pts[h.vertices]


def poly_sd(P, Q):
    """Exact signed distance between convex polygons, computed independently: separating axes over
    the edge normals (overlap depth), vertex-edge distances (separation)."""
    def normals(X):
        e = np.roll(X, -1, 0) - X
        n = np.stack([e[:, 1], -e[:, 0]], -1)
        return n / np.linalg.norm(n, axis=1, keepdims=True)
    ns = np.vstack([normals(P), normals(Q)])
    pp, qq = P @ ns.T, Q @ ns.T
    sep = np.maximum(qq.min(0) - pp.max(0), pp.min(0) - qq.max(0))
    if sep.max() < 0:
        return float(sep.max())  # -penetration depth (edge normals of A - B are those of A and B)
    d = np.inf
    for X, Y in ((P, Q), (Q, P)):
        a, b = Y, np.roll(Y, -1, 0)
        d = min(d, cl.point_segment_distance(X[:, None, :], a[None], b[None]).min())
    return float(d)


@settings(max_examples=150, deadline=None)
@given(hull_strategy(1, 4), hull_strategy(1, 4))
def test_hull_sd_matches_polygons(A, B):
    (ca, ra), (cb, rb) = A, B
    sd = float(cl.hull_sd(ca, ra, cb, rb))
    ref = poly_sd(polygon_of(ca, ra), polygon_of(cb, rb))
    # inscribed polygons: ref >= sd - tiny and ref <= sd + sagittas
    tol = SAG(ra.max()) + SAG(rb.max()) + 1e-9
    assert ref >= sd - 1e-7
    assert ref <= sd + tol + 1e-7


@settings(max_examples=150, deadline=None)
@given(hull_strategy(1, 2, equal=True), hull_strategy(1, 2, equal=True))
def test_stadium_kernel_equals_general(A, B):
    (ca, ra), (cb, rb) = A, B
    a, b = cl.as_shape((ca, ra)), cl.as_shape((cb, rb))
    fast = float(cl.profile_sd(a, a.centers, b, b.centers))
    gen = float(cl.hull_sd(ca, ra, cb, rb))
    assert fast == pytest.approx(gen, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(pt, radius, pt, radius)
def test_disc_disc_is_sampled_distance(c1, r1, c2, r2):
    c1, c2 = np.array(c1), np.array(c2)
    sd = float(cl.disc_disc_sd(c1, r1, c2, r2))
    P = polygon_of(c1[None], np.array([r1]))
    Q = polygon_of(c2[None], np.array([r2]))
    assert poly_sd(P, Q) == pytest.approx(sd, abs=SAG(r1) + SAG(r2) + 1e-7)


@settings(max_examples=150, deadline=None)
@given(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), st.floats(0.5, 3), st.floats(2.0, 5.0))
def test_pin_in_hole_by_sampling(off, pin_r, hole_r):
    """Gap of a pin in a hole = distance from the pin's points to the hole circle (sampled)."""
    off = np.array(off)
    pin = cl.as_shape((off[None], np.array([pin_r])))
    fit = float(cl.hole_fit(pin, pin.centers, np.zeros(2), hole_r))
    t = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    pin_pts = off + pin_r * np.stack([np.cos(t), np.sin(t)], -1)
    radial = np.linalg.norm(pin_pts, axis=1)
    brute = hole_r - radial.max()  # min distance from pin points to the circle, while inside
    assert fit == pytest.approx(brute, abs=pin_r * (1 - np.cos(np.pi / 4000)) + 1e-9)
    assert fit == pytest.approx(hole_r - np.linalg.norm(off) - pin_r, abs=1e-12)


def test_body_with_hole_pin_gap_and_penetration():
    link = cl.as_shape((np.array([[0.0, 0.0], [40.0, 0.0]]), np.array([5.0, 5.0])))
    pin = cl.as_shape((np.array([[0.0, 0.0]]), np.array([2.5])))
    holes = [(np.array([0.0, 0.0]), 2.8), (np.array([40.0, 0.0]), 2.8)]
    v, in_hole = cl.body_sd(pin, pin.centers, [], link, link.centers, holes)
    assert float(v) == pytest.approx(0.3) and bool(in_hole)
    # pin pushed 0.5 off centre: 0.2 into the wall
    v, _ = cl.body_sd(pin, pin.centers + [0.5, 0.0], [], link, link.centers, holes)
    assert float(v) == pytest.approx(-0.2)
    # pin in the middle of the bar: penetration is the shorter way out (sideways 2.5 + 5)
    v, in_hole = cl.body_sd(pin, pin.centers + [20.0, 0.0], [], link, link.centers, holes)
    assert float(v) == pytest.approx(-7.5) and not bool(in_hole)
    # outside: plain distance
    v, _ = cl.body_sd(pin, pin.centers + [20.0, 10.0], [], link, link.centers, holes)
    assert float(v) == pytest.approx(2.5)


def test_unequal_radii_known_values():
    # a tapered link (r 5 at origin, r 2 at (30,0)) and a disc above its thin end
    c = np.array([[0.0, 0.0], [30.0, 0.0]])
    r = np.array([5.0, 2.0])
    # the bitangent line: distance from disc centre (30, 10) to the hull
    d = float(cl.hull_sd(c, r, np.array([[30.0, 10.0]]), np.array([1.0])))
    # analytic: the upper tangent has normal n with <n, c1 - c0> = r0 - r1 ... compute from geometry
    L = 30.0
    s = (5.0 - 2.0) / L  # sin of the tangent's tilt
    n = np.array([s, np.sqrt(1 - s * s)])  # outward normal of the upper bitangent
    # the nearest point is on the bitangent if the foot lies between the tangent points
    dist_line = np.dot([30.0, 10.0], n) - 5.0  # tangent line: <x, n> = r0 (through disc 0)
    dist_disc = np.hypot(0.0, 10.0) - 2.0
    assert d == pytest.approx(min(dist_line, dist_disc) - 1.0, abs=1e-9) or d == pytest.approx(
        dist_disc - 1.0, abs=1e-9)


def test_vectorized_over_configurations():
    rng = np.random.default_rng(1)
    K = 200
    a = cl.as_shape((np.array([[0.0, 0.0], [20.0, 0.0]]), np.array([4.0, 4.0])))
    b = cl.as_shape((np.array([[0.0, 0.0], [30.0, 0.0], [10, 15.0]]), np.array([4.0, 3.0, 5.0])))
    ang = rng.uniform(-np.pi, np.pi, K)
    tgt = rng.uniform(-30, 30, (K, 2))
    ca = cl.rigid(a.centers, ang, a.centers[0], tgt)
    vec = cl.profile_sd(a, ca, b, b.centers[None])
    one = np.array([float(cl.hull_sd(ca[k], a.radii, b.centers, b.radii)) for k in range(K)])
    np.testing.assert_allclose(vec, one, atol=1e-12)
    vs = cl.profile_sd(a, ca, a, a.centers[None])
    ones = np.array([float(cl.hull_sd(ca[k], a.radii, a.centers, a.radii)) for k in range(K)])
    np.testing.assert_allclose(vs, ones, atol=1e-9)


def test_combine_3d():
    assert float(cl.combine_3d(3.0, 4.0)) == pytest.approx(5.0)
    assert float(cl.combine_3d(-1.0, 0.3)) == pytest.approx(0.3)  # stacked: axial gap
    assert float(cl.combine_3d(0.3, -4.0)) == pytest.approx(0.3)  # side by side: lateral gap
    assert float(cl.combine_3d(-1.0, -2.0)) == pytest.approx(-1.0)
    assert cl.interval_sd(0, 4, 4.3, 8) == pytest.approx(0.3)


def test_contained_discs_dropped():
    s = cl.as_shape((np.array([[0.0, 0], [1.0, 0], [10, 0]]), np.array([5.0, 1.0, 2.0])))
    assert s.n == 2
