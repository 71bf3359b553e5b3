"""Tolerance regions: construction, validation messages, geometry (support, hull, scaling, pieces)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pipeline.errors import RegionError
from pipeline.regions import (BoxRegion, CircleRegion, EllipseRegion, PointsRegion, PolygonRegion,
                              convex_hull, make_region)


def _area(v):
    x, y = np.asarray(v).T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _unit(t):
    return np.stack([np.cos(t), np.sin(t)], axis=-1)


# ---------------------------------------------------------------------------------------------
# construction
# ---------------------------------------------------------------------------------------------

def test_box_forms():
    b = make_region({"box": [0.1, 0.025]})
    assert isinstance(b, BoxRegion) and b.kind == "box" and b.convex and not b.smooth
    assert b.circumradius == pytest.approx(math.hypot(0.1, 0.025))
    h = b.hull()
    assert h.shape == (4, 2) and _area(h) == pytest.approx(4 * 0.1 * 0.025)
    b2 = make_region({"box": {"hx": 0.1, "hy": 0.025}})
    assert np.allclose(b2.hull(), h)
    r = make_region({"box": {"hx": 2, "hy": 1, "angle_deg": 90}})
    assert np.allclose(np.abs(r.hull()), [[1, 2]] * 4)
    assert r.support(np.array([0.0, 1.0])) == pytest.approx(2.0)
    assert r.support(np.array([1.0, 0.0])) == pytest.approx(1.0)


def test_circle_ellipse_forms():
    c = make_region({"circle": 0.02})
    assert isinstance(c, CircleRegion) and c.smooth and c.hull() is None and c.r == 0.02
    assert make_region({"circle": {"r": 0.02}}).r == 0.02
    e = make_region({"ellipse": {"a": 0.1, "b": 0.05, "angle_deg": 30}})
    assert isinstance(e, EllipseRegion) and e.smooth and e.circumradius == 0.1
    u = _unit(math.radians(30))
    assert e.support(u) == pytest.approx(0.1)
    assert e.support(_unit(math.radians(120))) == pytest.approx(0.05)
    assert np.allclose(e.support_point(u), 0.1 * u)


def test_polygon_orientation_and_convexity():
    cw = [[0, 1], [1, 0], [0, -1], [-1, 0]]
    p = make_region({"polygon": cw})
    assert isinstance(p, PolygonRegion) and p.convex and _area(p.vertices) > 0
    star = make_region({"polygon": [[2, 0], [0.3, 0.3], [0, 2], [-2, 0], [0, -2]]})
    assert not star.convex and _area(star.vertices) > 0
    assert len(star.hull()) == 4 and _area(star.hull()) > _area(star.vertices)
    # nominal point on the boundary is accepted (compact region)
    make_region({"polygon": [[0, 0], [1, 0], [0, 1]]})


def test_points_region():
    p = make_region({"points": [[0.01, 0], [-0.01, 0.01], [0, -0.02], [0.0, 0.001]]})
    assert isinstance(p, PointsRegion) and p.kind == "points" and not p.convex
    assert len(p.hull()) == 3
    assert p.circumradius == pytest.approx(0.02)
    one = make_region({"points": [[0, 0]]})
    assert one.circumradius == 0 and one.convex
    seg = make_region({"points": [[1, 1], [-1, -1]]})
    assert len(seg.hull()) == 2


def test_regions_are_immutable():
    b = make_region({"box": [1, 1]})
    with pytest.raises(AttributeError):
        b.hx = 2
    with pytest.raises(ValueError):
        b.hull()[0, 0] = 5
    e = make_region({"ellipse": {"a": 2, "b": 1}})
    with pytest.raises(ValueError):
        e.matrix[0, 0] = 5


# ---------------------------------------------------------------------------------------------
# validation messages
# ---------------------------------------------------------------------------------------------

BAD = [
    ({"boxx": [1, 1]}, "unknown region kind 'boxx' (valid: box, circle, ellipse, polygon, points); did you mean 'box'?"),
    ({"elipse": {"a": 1, "b": 1}}, "unknown region kind 'elipse'"),
    ({"box": [1, 0]}, "box[1]: must be in [1e-06, 1000] mm"),
    ({"box": [-1, 1]}, "box[0]: must be in [1e-06, 1000] mm"),
    ({"box": [1]}, "box: expected [hx, hy]"),
    ({"box": [1, "a"]}, "box[1]: expected a number"),
    ({"box": [True, 1]}, "box[0]: expected a number"),
    ({"box": [float("inf"), 1]}, "box[0]: must be finite"),
    ({"box": {"hx": 1, "hz": 1}}, "box: unknown key 'hz' (valid: hx, hy, angle_deg); did you mean"),
    ({"box": {"hx": 1}}, "box.hy: missing"),
    ({"box": {"hx": 1, "hy": 0}}, "box.hy: must be in [1e-06, 1000] mm"),
    ({"box": {"hx": 1, "hy": 1, "angle_deg": "x"}}, "box.angle_deg: expected a number"),
    ({"circle": 0}, "circle: must be in [1e-06, 1000] mm"),
    ({"circle": {"r": -1}}, "circle.r: must be in [1e-06, 1000] mm"),
    ({"circle": {"radius": 1}}, "circle: unknown key 'radius'"),
    ({"ellipse": {"a": 1, "b": 0}}, "ellipse.b: must be in [1e-06, 1000] mm"),
    ({"ellipse": {"a": 0, "b": 1}}, "ellipse.a: must be in [1e-06, 1000] mm"),
    ({"ellipse": {"a": 1, "b": 1, "angle": 3}}, "ellipse: unknown key 'angle' (valid: a, b, angle_deg); did you mean 'angle_deg'?"),
    ({"ellipse": 1}, "ellipse: expected {a, b, angle_deg}"),
    ({"polygon": [[0, 0], [1, 1], [1, 0], [0, 1]]}, "polygon: self-intersecting (edges 0 and 2)"),
    ({"polygon": [[-1, -1], [1, -1], [1, 1], [0, 1], [0, -1], [-1, 1]]}, "polygon: self-intersecting (edges 0 and 3)"),
    ({"polygon": [[-1, -1], [1, -1], [1, 1], [2, 1], [-1, 1]]}, "polygon: self-intersecting"),
    ({"polygon": [[1, 1], [2, 1], [2, 2]]}, "polygon: does not contain its nominal point (0, 0)"),
    ({"polygon": [[1, 0], [0, 1]]}, "polygon: needs at least 3 vertices, got 2"),
    ({"polygon": [[1, 0], [0, 1], [1, 0], [-1, -1]]}, "polygon[2]: duplicate of vertex 0"),
    ({"polygon": [[-1, 0], [0, 0], [2, 0]]}, "polygon: zero area"),
    ({"polygon": [[1, 0], [0, 1], [-1]]}, "polygon[2]: expected [x, y]"),
    ({"polygon": [[1, 0], [0, 1], [-1, float("nan")]]}, "polygon[2][1]: must be finite"),
    ({"polygon": "square"}, "polygon: expected a list"),
    ({"points": []}, "points: needs at least 1 point, got 0"),
    ({"points": [[1, 1]]}, "points: convex hull does not contain the nominal point (0, 0)"),
    ({"points": [[1, 1], [2, 2]]}, "points: convex hull does not contain"),
    ({"points": [[0, 0], [1, 1], [0, 0]]}, "points[2]: duplicate of point 0"),
    (3, "expected a mapping with one region kind"),
    ({"box": [1, 1], "circle": 1}, "expected exactly one region kind"),
    ({}, "expected exactly one region kind"),
]


@pytest.mark.parametrize("obj, msg", BAD)
def test_region_errors(obj, msg):
    with pytest.raises(RegionError) as ei:
        make_region(obj)
    assert str(ei.value).startswith(msg), str(ei.value)
    assert ei.value.message == str(ei.value)


# ---------------------------------------------------------------------------------------------
# geometry
# ---------------------------------------------------------------------------------------------

REGIONS = [
    {"box": [0.1, 0.025]},
    {"box": {"hx": 0.1, "hy": 0.03, "angle_deg": 25}},
    {"circle": 0.05},
    {"ellipse": {"a": 0.1, "b": 0.02, "angle_deg": 30}},
    {"polygon": [[0.2, 0], [0.03, 0.03], [0, 0.2], [-0.2, 0], [0, -0.2]]},
    {"points": [[0.05, 0], [-0.02, 0.04], [0, -0.03], [0.01, 0.01]]},
]


def _dense(R, n=4000):
    if R.kind == "points":
        return np.array(R.points)
    if R.smooth:
        return R.boundary(n)
    v = np.asarray(R.boundary())
    t = np.linspace(0, 1, n // len(v), endpoint=False)[:, None]
    return np.concatenate([v[k] + (v[(k + 1) % len(v)] - v[k]) * t for k in range(len(v))])


@pytest.mark.parametrize("obj", REGIONS)
def test_support_matches_samples(obj):
    R = make_region(obj)
    S = _dense(R)
    u = _unit(np.linspace(0, 2 * np.pi, 97))
    h = R.support(u)
    hs = (u @ S.T).max(1)
    assert np.all(h >= hs - 1e-12)
    assert np.all(h <= hs + 1e-6 * max(R.circumradius, 1e-9) + 1e-12)
    p = R.support_point(u)
    assert np.allclose(np.einsum("ij,ij->i", p, u), h)
    assert R.circumradius == pytest.approx(np.hypot(*S.T).max(), rel=1e-5)
    assert np.allclose(R.width(u), h + R.support(-u))


@pytest.mark.parametrize("obj", REGIONS)
@pytest.mark.parametrize("s", [(1.0, 1.0), (2.0, 0.5), (0.7, 1.3)])
def test_scaled_is_affine_image(obj, s):
    """h_{diag(s) R}(u) = h_R(diag(s) u), for every kind (and the right output type)."""
    R = make_region(obj)
    S = R.scaled(*s)
    u = _unit(np.linspace(0, 2 * np.pi, 61))
    assert np.allclose(S.support(u), R.support(u * np.array(s)), atol=1e-14)
    if R.kind == "box" and R.angle != 0:
        assert isinstance(S, PolygonRegion) and S.convex
    if R.kind == "box" and R.angle == 0:
        assert isinstance(S, BoxRegion)
    if R.kind == "ellipse":
        assert isinstance(S, EllipseRegion)
    if R.hull() is not None:
        assert np.allclose(R.hull_scaled(np.array([s, s]))[1], R.hull() * s)


def test_circle_scaling():
    c = make_region({"circle": 1.0})
    assert isinstance(c.scaled(2, 2), CircleRegion) and c.scaled(2, 2).r == 2
    e = c.scaled(2, 1)
    assert isinstance(e, EllipseRegion) and not isinstance(e, CircleRegion)
    assert (e.a, e.b) == pytest.approx((2, 1)) and e.angle == pytest.approx(0.0)


def test_ellipse_from_matrix_roundtrip():
    e = EllipseRegion(3.0, 1.0, 0.4)
    f = EllipseRegion.from_matrix(e.matrix @ np.array([[0.0, -1.0], [1.0, 0.0]]))  # same set
    assert (f.a, f.b, f.angle) == pytest.approx((3.0, 1.0, 0.4))


def test_convex_hull_helper():
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.5, 0]])
    h = convex_hull(pts)
    assert len(h) == 4 and _area(h) == pytest.approx(1.0)
    assert len(convex_hull([[1, 1]])) == 1


def _star(radii, phase=0.0):
    n = len(radii)
    t = phase + np.arange(n) * 2 * np.pi / n
    return np.asarray(radii)[:, None] * _unit(t)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.05, 1.0), min_size=3, max_size=12), st.floats(0, 1))
def test_triangulation_covers_star_polygon(radii, phase):
    v = _star(radii, phase)
    P = PolygonRegion(v)
    pieces = P.convex_pieces()
    assert sum(_area(t) for t in pieces) == pytest.approx(_area(P.vertices), rel=1e-9)
    for t in pieces:
        assert _area(t) > -1e-15
    if P.convex:
        assert len(pieces) == 1


def test_points_pieces_and_boundary():
    p = make_region({"points": [[0.05, 0], [-0.02, 0.04], [0, -0.03]]})
    assert [len(x) for x in p.convex_pieces()] == [1, 1, 1]
    assert make_region({"ellipse": {"a": 2, "b": 1}}).convex_pieces() is None
    b = make_region({"ellipse": {"a": 2, "b": 1}}).boundary(64)
    assert b.shape == (64, 2)
    assert np.allclose((b[:, 0] / 2) ** 2 + b[:, 1] ** 2, 1)


def test_point_set_reduction_keeps_every_possible_nearest_point():
    """Exact reduction of a measured point set: the nearest point (and so D_min) from any x at least
    rho away is the same with the reduced set; the hull (D_max) is unchanged."""
    from pipeline.regions import PointsRegion, nearest_candidates

    rng = np.random.default_rng(7)
    pts = np.clip(rng.normal(size=(600, 2)) * [0.05, 0.015], -0.1, 0.1)
    pts[0] = 0.0
    R = PointsRegion(pts)
    rho = 2.0
    red = R.reduced(rho)
    assert len(red.points) < len(pts) // 3 and len(red.measured) == len(pts)
    assert np.array_equal(np.sort(red.hull(), axis=0), np.sort(R.hull(), axis=0))
    keep = nearest_candidates(pts, rho)
    ang = rng.uniform(0, 2 * np.pi, 4000)
    rad = rho + 0.2 + rng.uniform(0, 50, 4000)
    x = np.stack([rad * np.cos(ang), rad * np.sin(ang)], -1)
    full = np.hypot(*(x[:, None, :] - pts[None]).transpose(2, 0, 1)).min(1)
    part = np.hypot(*(x[:, None, :] - pts[keep][None]).transpose(2, 0, 1)).min(1)
    assert np.array_equal(full, part)
