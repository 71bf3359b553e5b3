"""Monotone scales (Problem.monotone, bounds.axis_monotone): where every region is nested under its
scales, a box's bound takes each joint at its smallest scale over the box with no penalty for the
scales' change. The nesting claims hold, the bounds stay below sampled objective values under every
field kind, and they are tighter than the Hausdorff-penalty bounds they replace. And the link-angle
constraints' mean-value enclosure (bounds.angle_differences): it holds the sampled angle differences
and never makes a box with a feasible pose count as infeasible."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

import pipeline.optimizer.problem as PM
from pipeline.bench import _region, random_spec
from pipeline.kinematics import Linkage
from pipeline.optimizer.bounds import angle_differences, axis_monotone, star_shaped
from pipeline.optimizer.problem import Problem
from pipeline.optimizer.search import parametrization
from pipeline.regions import EllipseRegion, _point_in_closed_polygon, make_region
from pipeline.spec import load_spec
from test_field_order import boxes_checked


def _inside(R, r) -> bool:
    if isinstance(R, EllipseRegion):
        w = np.linalg.solve(np.asarray(R.matrix, float), r)
        return float(np.hypot(*w)) <= 1.0 + 1e-12
    v = np.asarray(R.vertices if hasattr(R, "vertices") else R.hull(), float)
    if _point_in_closed_polygon(np.asarray(r, float), v):
        return True
    # on the boundary up to rounding: within 1e-12 mm of an edge
    w = np.roll(v, -1, axis=0)
    e = w - v
    t = np.clip(np.einsum("ij,ij->i", r - v, e) / np.einsum("ij,ij->i", e, e), 0, 1)
    return bool(np.min(np.linalg.norm(v + t[:, None] * e - r, axis=1)) <= 1e-12)


@pytest.mark.parametrize("spec,expected", [
    ({"box": [0.05, 0.02]}, True),
    ({"box": {"hx": 0.05, "hy": 0.02, "angle_deg": 30}}, False),
    ({"circle": 0.04}, True),
    ({"ellipse": {"a": 0.05, "b": 0.02}}, True),
    ({"ellipse": {"a": 0.05, "b": 0.02, "angle_deg": 90}}, True),
    ({"ellipse": {"a": 0.05, "b": 0.02, "angle_deg": 20}}, False),
    ({"polygon": [[0.05, 0], [0, 0.04], [-0.03, 0], [0, -0.02]]}, True),  # a kite on the axes
    ({"polygon": [[0.05, 0.05], [-0.01, 0.02], [-0.01, -0.03]]}, False),  # (0.05, 0) lies outside
    ({"polygon": [[0.05, 0], [0.01, 0.01], [0, 0.05], [-0.05, 0], [0, -0.05]]}, False),  # not convex
    ({"points": [[0.01, 0.02], [-0.02, 0.01], [0.0, -0.03]]}, False),
])
def test_axis_monotone_names_the_regions_nested_under_per_axis_scales(spec, expected):
    assert axis_monotone(make_region(spec)) is expected


def test_every_region_called_axis_monotone_holds_its_points_pulled_towards_the_axes():
    """diag(t) r stays in R for t in [0, 1]^2 and points r of R (vertices and random convex combinations),
    for every random region the bench draws that axis_monotone accepts; each one is star-shaped too;
    and a region it refuses has a point that leaves (for the convex polygons among them)."""
    rng = np.random.default_rng(3)
    accepted = refused = 0
    for _ in range(400):
        R = make_region(_region(rng))
        if isinstance(R, EllipseRegion):
            pts = np.asarray(R.matrix, float) @ np.stack([np.cos(a := rng.uniform(0, 6.3, 40)), np.sin(a)])
            pts = (pts * rng.uniform(0, 1, 40)).T
        elif R.hull() is not None and R.convex:
            v = np.asarray(R.hull(), float)
            lam = rng.dirichlet(np.ones(len(v)), 40)
            pts = np.concatenate([v, lam @ v])
        else:
            assert not axis_monotone(R)
            continue
        t = rng.uniform(0, 1, (len(pts), 2))
        t[: len(pts) // 2] = np.round(t[: len(pts) // 2])  # the corners of [0, 1]^2
        ok = all(_inside(R, tt * r) for tt, r in zip(t, pts))
        if axis_monotone(R):
            accepted += 1
            assert star_shaped(R)
            assert ok, R
        elif R.hull() is not None:
            refused += 1
            v = np.asarray(R.hull(), float)
            assert not all(_inside(R, v[k] * e) for k in range(len(v)) for e in ((1.0, 0.0), (0.0, 1.0))), R
    assert accepted >= 20 and refused >= 20


def _spec(tmp_path, seed, field, region):
    raw = random_spec("fourbar_field", seed)
    raw["process"]["field"] = field
    raw["process"]["tolerance"] = region
    for j in raw["joints"].values():
        j.pop("tolerance", None)
    p = tmp_path / f"m{seed}.yaml"
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    mech = load_spec(p)
    return Problem(mech, parametrization(mech, Linkage))


GRID = {"grid": {"x": [0, 100, 200], "y": [0, 100, 200], "sx": [[0.9, 1.3, 1.1], [1.4, 0.85, 1.2], [1.0, 1.1, 1.45]],
                 "sy": [[1.2, 0.95, 1.3], [0.9, 1.35, 1.0], [1.25, 1.05, 0.9]]}}
RADIAL = {"radial": {"center": [80, 120], "rate": 0.003}}
LINEAR = {"linear": {"gradient": [0.002, -0.0015], "origin": [100, 100]}}
TURNED = {"box": {"hx": 0.06, "hy": 0.02, "angle_deg": 35}}


@pytest.mark.parametrize("field,region,expected", [
    (RADIAL, TURNED, True),  # isotropic: star-shaped is enough
    (GRID, TURNED, False),  # per-axis: a turned box is not nested
    (GRID, {"box": [0.06, 0.02]}, True),
    (GRID, {"circle": 0.05}, True),
    (RADIAL, {"points": [[0.03, 0.01], [-0.02, 0.02], [0.0, -0.03]]}, False),
])
def test_the_problem_is_monotone_exactly_when_every_region_is_nested(tmp_path, field, region, expected):
    P = _spec(tmp_path, 1, field, region)
    assert P.monotone is expected
    assert all(p.monotone is expected for p in P.pairs)


def test_a_pair_is_monotone_when_both_its_regions_are_nested(tmp_path):
    """One joint with a point set (not star-shaped) under a radial field: the pairs at that joint keep the
    Hausdorff penalty, the others take the smallest scales; the bounds stay below sampled values."""
    raw = random_spec("fourbar_field", 1)
    raw["process"]["field"] = RADIAL
    raw["process"]["tolerance"] = TURNED
    for name, j in raw["joints"].items():
        j.pop("tolerance", None)
    raw["joints"]["C"] = {"tolerance": {"points": [[0.03, 0.01], [-0.02, 0.02], [0.0, -0.03]]}}
    p = tmp_path / "mixed.yaml"
    p.write_text(yaml.safe_dump(raw, sort_keys=False))
    mech = load_spec(p)
    P = Problem(mech, parametrization(mech, Linkage))
    assert not P.monotone
    assert {(q.i, q.j): q.monotone for q in P.pairs} == {(q.i, q.j): "C" not in (q.i, q.j) for q in P.pairs}
    assert boxes_checked(P, np.random.default_rng(2), 150, -5, -0.6) >= 20


@pytest.mark.parametrize("seed,field,region", [(1, RADIAL, TURNED), (4, RADIAL, {"ellipse": {"a": 0.05, "b": 0.03, "angle_deg": 25}}),
                                               (0, LINEAR, TURNED), (2, GRID, {"box": [0.06, 0.03]}),
                                               (5, GRID, {"ellipse": {"a": 0.07, "b": 0.03}})])
def test_monotone_bounds_stay_below_sampled_values(tmp_path, seed, field, region):
    """evaluate_boxes' bound with every joint at its smallest scale (no scale penalty) is never above
    the objective sampled at a box's feasible poses, for boxes from a quarter of the domain down to
    1e-5 of it (the linear field with its offset eliminated, the radial field, the grid)."""
    P = _spec(tmp_path, seed, field, region)
    assert P.monotone
    assert boxes_checked(P, np.random.default_rng(seed), 150, -5, -0.6) >= 20


@pytest.mark.parametrize("seed,field", [(1, RADIAL), (2, GRID)])
def test_monotone_bounds_are_tighter_than_the_hausdorff_penalty(tmp_path, seed, field, monkeypatch):
    """The same boxes bounded with the scales' Hausdorff penalty (monotone off): the monotone bound is
    at least as high on nearly every box, and higher on average, by at least a twentieth of what the
    Hausdorff bound leaves below the box centre's value (7-10 % here)."""
    monkeypatch.setattr(PM, "FIELD_LINEAR", False)  # the first- and second-order bounds only
    P = _spec(tmp_path, seed, field, {"box": [0.06, 0.03]})
    rng = np.random.default_rng(0)
    n = 4000
    c = rng.uniform(P.dlo, P.dhi, (n, P.D))
    w = (P.dhi - P.dlo) * 10.0 ** rng.uniform(-3.5, -1, (n, 1))
    lo, hi = np.maximum(c - w / 2, P.dlo), np.minimum(c + w / 2, P.dhi)
    br = P.branch_sets[0]
    mono = P.evaluate_boxes(lo, hi, br)[0]
    vc = P.evaluate_points(0.5 * (lo + hi), br, internal=True)
    P.monotone = False
    for p in P.pairs:
        p.monotone = False
    haus = P.evaluate_boxes(lo, hi, br)[0]
    f = np.isfinite(mono) & np.isfinite(haus) & np.isfinite(vc) & (haus > 0)
    assert f.sum() >= 100
    assert np.mean(mono[f] >= haus[f] - 1e-9) >= 0.95
    assert np.mean(mono[f] - haus[f]) >= 0.05 * np.mean(vc[f] - haus[f])


@pytest.mark.parametrize("family,seed", [("fourbar", 2), ("fourbar", 11), ("watt", 3), ("fourbar_field", 2)])
def test_the_angle_difference_enclosure_holds_the_sampled_differences(tmp_path, family, seed):
    """angle_differences: on boxes around random poses (down to 1e-5 of the domain), every
    sampled configuration's link-angle difference lies in the enclosure up to a multiple of 2 pi; the
    enclosure is narrower than the difference of the links' angle intervals on most small boxes; and a
    box classified infeasible with it has no feasible sample."""
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(random_spec(family, seed), sort_keys=False))
    mech = load_spec(p)
    P = Problem(mech, parametrization(mech, Linkage))
    C = P.cons
    assert C.active_angles and P.m
    rng = np.random.default_rng(seed)
    narrower = small = checked = 0
    for br in P.branch_sets:
        n = 300
        c = rng.uniform(P.dlo, P.dhi, (n, P.D))
        w = (P.dhi - P.dlo) * 10.0 ** rng.uniform(-5, -1, (n, 1))
        lo, hi = np.maximum(c - w / 2, P.dlo), np.minimum(c + w / 2, P.dhi)
        fr = P.box_frame(lo, hi, br)
        dlo, dhi = angle_differences(P, lo, hi, fr["status"], fr["ang_lo"], fr["ang_hi"], fr["cok"], fr["a_c"])
        nlo = fr["ang_lo"][:, C._ta] + C._oa - (fr["ang_hi"][:, C._tb] + C._ob)
        nhi = fr["ang_hi"][:, C._ta] + C._oa - (fr["ang_lo"][:, C._tb] + C._ob)
        for k in range(n):
            q = rng.uniform(lo[k], hi[k], (200, P.D))
            sol = P.lk.solve(q[:, 1:1 + P.m], np.asarray(br, int))
            ok = np.asarray(sol.ok, bool)
            if not ok.any():
                continue
            a = P.lk.link_angles(np.asarray(sol.pos, float)[ok])
            x = a[:, C._ta] + C._oa - a[:, C._tb] - C._ob
            mid = 0.5 * (dlo[k] + dhi[k])
            x = x + 2 * np.pi * np.round((mid - x) / (2 * np.pi))
            assert np.all(x >= dlo[k] - 1e-9) and np.all(x <= dhi[k] + 1e-9), (k, x.min(), x.max(), dlo[k], dhi[k])
            checked += 1
            if fr["status"][k] == 1 and w[k, 0] < 1e-3 * (P.dhi[0] - P.dlo[0]):
                small += 1
                narrower += bool(np.all(dhi[k] - dlo[k] <= nhi[k] - nlo[k]) and np.any(dhi[k] - dlo[k] < nhi[k] - nlo[k]))
            v = P.evaluate_points(q, br, internal=True)
            if np.isfinite(v).any():
                assert not fr["bad"][k], (lo[k], hi[k])
    assert checked >= 100
    assert narrower >= 0.5 * small > 0
