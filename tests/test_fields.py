"""Scale fields: values, exact ranges over boxes, bed minimum, Lipschitz bound, validation."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pipeline.errors import RegionError
from pipeline.fields import GridField, LinearField, RadialField, UniformField, make_field

GRID = {"grid": {"x": [0, 50, 120, 200], "y": [0, 100, 200],
                 "sx": [[1.0, 1.2, 0.9, 1.1], [0.8, 1.5, 1.0, 1.0], [1.3, 0.7, 1.1, 0.95]],
                 "sy": [[1.0, 1.0, 1.0, 1.0], [1.1, 0.9, 1.2, 0.6], [1.0, 1.4, 1.0, 1.0]]}}
FIELDS = [
    None,
    {"linear": {"gradient": [0.002, -0.001], "origin": [10, 20]}},
    {"radial": {"center": [80, 60], "rate": 0.003}},
    {"radial": {"center": [80, 60], "rate": -0.002}},
    GRID,
]


def test_uniform():
    f = make_field(None)
    assert isinstance(f, UniformField) and f.uniform and f.lipschitz() == 0
    assert np.all(f.scale(np.zeros((3, 4, 2))) == 1) and f.scale(np.zeros((3, 4, 2))).shape == (3, 4, 2)
    assert make_field({"uniform": None}).uniform and make_field("uniform").uniform
    assert f.min_scale((200, 100)) == 1.0


def test_linear_values():
    f = make_field({"linear": {"gradient": [0.002, 0], "origin": [0, 0]}})
    assert isinstance(f, LinearField) and not f.uniform
    assert np.allclose(f.scale(np.array([100.0, 7.0])), [1.2, 1.2])
    assert f.min_scale((200, 200)) == pytest.approx(1.0)
    assert f.max_scale((200, 200)) == pytest.approx(1.4)
    assert f.lipschitz() == pytest.approx(0.002)


def test_radial_values():
    f = make_field({"radial": {"center": [100, 100], "rate": 0.001}})
    assert isinstance(f, RadialField)
    assert np.allclose(f.scale(np.array([[100.0, 100.0], [103.0, 104.0]])), [[1, 1], [1.005, 1.005]])
    lo, hi = f.scale_range(np.array([[90.0, 90.0]]), np.array([[110.0, 95.0]]))
    assert lo[0, 0] == pytest.approx(1.005) and hi[0, 0] == pytest.approx(1 + 0.001 * np.hypot(10, 10))


def test_grid_indexing_and_bilinear():
    """sx[i][j] is the scale at (x[j], y[i]); bilinear between nodes; clamped outside."""
    f = make_field(GRID)
    assert isinstance(f, GridField)
    g = GRID["grid"]
    for i, yv in enumerate(g["y"]):
        for j, xv in enumerate(g["x"]):
            assert np.allclose(f.scale(np.array([xv, yv], float)), [g["sx"][i][j], g["sy"][i][j]])
    mid = f.scale(np.array([25.0, 50.0]))
    assert mid[0] == pytest.approx(np.mean([1.0, 1.2, 0.8, 1.5]))
    # clamped outside the grid
    assert np.allclose(f.scale(np.array([-50.0, -10.0])), f.scale(np.array([0.0, 0.0])))
    assert np.allclose(f.scale(np.array([500.0, 150.0])), f.scale(np.array([200.0, 150.0])))
    assert f.min_scale((200, 200)) == pytest.approx(0.6)
    assert not f.uniform


@pytest.mark.parametrize("obj", FIELDS)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_scale_range_contains_and_is_attained(obj, data):
    f = make_field(obj)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    lo = rng.uniform(-20, 210, size=(5, 2))
    hi = lo + rng.uniform(0, 120, size=(5, 2)) * (rng.random((5, 1)) < 0.9)
    smin, smax = f.scale_range(lo, hi)
    assert np.all(smin <= smax)
    n = 81
    t = np.linspace(0, 1, n)
    for k in range(5):
        X, Y = np.meshgrid(lo[k, 0] + t * (hi[k, 0] - lo[k, 0]), lo[k, 1] + t * (hi[k, 1] - lo[k, 1]))
        S = f.scale(np.stack([X, Y], -1)).reshape(-1, 2)
        assert np.all(S >= smin[k] - 1e-12) and np.all(S <= smax[k] + 1e-12)
        # exact (attained up to the sampling resolution): within Lipschitz * spacing
        step = np.hypot(*(hi[k] - lo[k])) / (n - 1)
        slack = f.lipschitz() * step + 1e-12
        assert np.all(S.min(0) <= smin[k] + slack) and np.all(S.max(0) >= smax[k] - slack)


@pytest.mark.parametrize("obj", FIELDS)
def test_min_scale_exact_against_dense_sampling(obj):
    f = make_field(obj)
    bed = (200.0, 150.0)
    X, Y = np.meshgrid(np.linspace(0, bed[0], 801), np.linspace(0, bed[1], 601))
    S = f.scale(np.stack([X, Y], -1))
    m = f.min_scale(bed)
    assert m <= S.min() + 1e-12
    assert m >= S.min() - f.lipschitz() * 0.25 - 1e-12


def test_grid_range_catches_edge_crossings():
    """A box whose corners avoid the grid's dip still contains it along an edge: the range sees it."""
    f = make_field({"grid": {"x": [0, 10, 20], "y": [0, 10], "sx": [[1, 0.5, 1], [1, 0.5, 1]],
                             "sy": [[1, 1, 1], [1, 1, 1]]}})
    smin, smax = f.scale_range(np.array([[5.0, 2.0]]), np.array([[15.0, 3.0]]))
    assert smin[0, 0] == pytest.approx(0.5) and smax[0, 0] == pytest.approx(0.75)


@pytest.mark.parametrize("obj", FIELDS)
def test_lipschitz_bound(obj):
    f = make_field(obj)
    rng = np.random.default_rng(1)
    p = rng.uniform(-20, 220, (4000, 2))
    q = p + rng.normal(0, 5, (4000, 2))
    ds = np.abs(f.scale(p) - f.scale(q)).max(1)
    assert np.all(ds <= f.lipschitz() * np.hypot(*(p - q).T) + 1e-12)


BAD = [
    ({"grid": {**GRID["grid"], "sx": [[1, 1, 1], [1, 1, 1]]}}, "grid.sx: shape (2, 3) does not match y (3) by x (4)"),
    ({"grid": {**GRID["grid"], "sy": [[1, 1, 1, 1]] * 2}}, "grid.sy: shape (2, 4) does not match y (3) by x (4)"),
    ({"grid": {**GRID["grid"], "sx": [[1, 1, 1, 1], [1, 1, 1], [1, 1, 1, 1]]}}, "grid.sx: rows have different lengths"),
    ({"grid": {**GRID["grid"], "x": [0, 50, 50, 200]}}, "grid.x: must be strictly increasing"),
    ({"grid": {**GRID["grid"], "y": [0, 200, 100]}}, "grid.y: must be strictly increasing"),
    ({"grid": {"x": [0], "y": [0, 1], "sx": [[1], [1]], "sy": [[1], [1]]}}, "grid.x: needs at least 2 values"),
    ({"grid": {**GRID["grid"], "sx": [[1, 1, 1, 1], [1, 0, 1, 1], [1, 1, 1, 1]]}}, "grid.sx[1][1]: must be > 0"),
    ({"grid": {**GRID["grid"], "sx": [[1, 1, 1, 1], [1, "a", 1, 1], [1, 1, 1, 1]]}}, "grid.sx[1][1]: expected a number"),
    ({"grid": {"x": [0, 1], "y": [0, 1], "sx": [[1, 1], [1, 1]]}}, "grid.sy: missing"),
    ({"grid": {**GRID["grid"], "sz": 1}}, "grid: unknown key 'sz' (valid: x, y, sx, sy); did you mean"),
    ({"linear": {"gradient": [0.1, 0]}}, "linear.origin: missing"),
    ({"linear": {"gradient": [0.1], "origin": [0, 0]}}, "linear.gradient: expected [x, y]"),
    ({"linear": {"gradiant": [0.1, 0], "origin": [0, 0]}}, "linear: unknown key 'gradiant' (valid: gradient, origin); did you mean 'gradient'?"),
    ({"radial": {"center": [0, 0], "rate": "fast"}}, "radial.rate: expected a number"),
    ({"radial": {"centre": [0, 0], "rate": 1}}, "radial: unknown key 'centre' (valid: center, rate); did you mean 'center'?"),
    ({"lineer": {}}, "unknown field kind 'lineer' (valid: uniform, linear, radial, grid); did you mean 'linear'?"),
    ({"uniform": {"x": 1}}, "uniform: takes no parameters"),
    ({"linear": 3}, "linear: expected a mapping"),
    (5, "expected a mapping with exactly one field kind"),
]


@pytest.mark.parametrize("obj, msg", BAD)
def test_field_errors(obj, msg):
    with pytest.raises(RegionError) as ei:
        make_field(obj)
    assert str(ei.value).startswith(msg), str(ei.value)


def test_fields_immutable():
    f = make_field({"linear": {"gradient": [0.002, 0], "origin": [0, 0]}})
    with pytest.raises(AttributeError):
        f.uniform = True
    with pytest.raises(ValueError):
        f.gradient[0] = 1
