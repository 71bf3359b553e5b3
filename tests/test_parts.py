"""Plan of the parts (numpy only): hulls of discs, exact 2D distances, layers, the 2.5D plan.

Also home of the canonical four-bar fixture (ground A-D 50, crank A-B 20, coupler B-C 55, rocker
D-C 40) used by test_fabrication.py and test_cad.py, so the tests need no spec loader.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline import fabrication, parts
from pipeline.errors import FabricationError
from pipeline.layers import Column, assign_layers, plan_layers, static_conflicts
from pipeline.parts import (
    Assembly,
    Disc,
    HullOfDiscs,
    plan_parts,
    point_profile_distance,
    profile_distance,
)


# --------------------------------------------------------------------------------------------------
# fixtures (plain dataclasses duck-typing the spec's Mechanism)
# --------------------------------------------------------------------------------------------------
@dataclass
class Link:
    joints: tuple
    shape: dict
    template: Any = None
    params: Any = None


@dataclass
class Mech:
    name: str
    links: dict
    ground: str
    joint_names: list
    bed: tuple = (200.0, 200.0)
    fabrication: Any = None
    source: str = "fourbar.yaml"
    spec_hash: str = "0" * 64


LENGTHS = {"ground": 50.0, "crank": 20.0, "coupler": 55.0, "rocker": 40.0}


def fourbar_pose(crank_deg: float = 60.0, offset=(40.0, 40.0), branch: int = 1) -> dict:
    """Joint positions by circle intersection (B about A, C from B and D), bed coordinates."""
    a, d = np.array([0.0, 0.0]), np.array([50.0, 0.0])
    t = math.radians(crank_deg)
    b = a + 20.0 * np.array([math.cos(t), math.sin(t)])
    dist = float(np.linalg.norm(d - b))
    along = (55.0**2 - 40.0**2 + dist**2) / (2 * dist)
    h = math.sqrt(55.0**2 - along**2)
    u = (d - b) / dist
    c = b + along * u + branch * h * np.array([-u[1], u[0]])
    off = np.asarray(offset, dtype=float)
    return {k: (float(v[0] + off[0]), float(v[1] + off[1])) for k, v in dict(A=a, B=b, C=c, D=d).items()}


def fourbar(fab: Any = None, crank_deg: float = 60.0, offset=(40.0, 40.0), **links_kw) -> tuple[Mech, dict]:
    links = {
        "ground": Link(("A", "D"), {"A": (0.0, 0.0), "D": (50.0, 0.0)}),
        "crank": Link(("A", "B"), {"A": (0.0, 0.0), "B": (20.0, 0.0)}),
        "coupler": Link(("B", "C"), {"B": (0.0, 0.0), "C": (55.0, 0.0)}),
        "rocker": Link(("D", "C"), {"D": (0.0, 0.0), "C": (40.0, 0.0)}),
    }
    for name, kw in links_kw.items():
        for k, v in kw.items():
            setattr(links[name], k, v)
    return Mech("fourbar", links, "ground", ["A", "B", "C", "D"], fabrication=fab), fourbar_pose(
        crank_deg, offset
    )


def ternary() -> tuple[Mech, dict]:
    """A triangle plate (ground) with a dyad hanging off it: exercises plate and three-joint hulls."""
    links = {
        "frame": Link(("A", "B", "C"), {"A": (0.0, 0.0), "B": (40.0, 0.0), "C": (20.0, 30.0)}),
        "arm": Link(("C", "E"), {"C": (0.0, 0.0), "E": (30.0, 0.0)}),
    }
    pos = {"A": (30.0, 30.0), "B": (70.0, 30.0), "C": (50.0, 60.0), "E": (80.0, 60.0)}
    fab = {"link": {"params": {}}}
    return Mech("tri", links, "frame", ["A", "B", "C", "E"], fabrication=fab, source="tri.yaml"), pos


def build_plan(mech, pos, **kw):
    fab = fabrication.resolve(mech, **kw)
    lay = plan_layers(mech, pos, fab)
    return fab, lay, plan_parts(mech, pos, lay, fab)


# --------------------------------------------------------------------------------------------------
# hull of discs and distances
# --------------------------------------------------------------------------------------------------
def test_stadium_area_is_analytic():
    h = HullOfDiscs(np.array([[0.0, 0.0], [20.0, 0.0]]), np.array([5.0, 5.0]))
    assert h.area() == pytest.approx(math.pi * 25 + 2 * 5 * 20, abs=1e-9)
    kinds = [e[0] for e in h.elements()]
    assert kinds == ["line", "arc", "line", "arc"]


def test_hull_unequal_radii_and_contained_disc():
    h = HullOfDiscs(np.array([[0.0, 0.0], [10.0, 0.0], [1.0, 0.0]]), np.array([3.0, 1.0, 0.5]))
    assert len(h.hull_discs()) == 2  # the small disc inside the big one is dropped
    poly = h.polyline(4000)
    x, y = poly[:, 0], poly[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert h.area() == pytest.approx(area, rel=1e-5)
    single = HullOfDiscs(np.array([[1.0, 2.0], [1.0, 2.0]]), np.array([2.0, 2.0]))
    assert single.elements()[0][0] == "circle"
    assert single.area() == pytest.approx(4 * math.pi)


def test_collinear_equal_discs():
    h = HullOfDiscs(np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]]), np.full(3, 2.0))
    assert h.area() == pytest.approx(math.pi * 4 + 4 * 10, abs=1e-9)


def _dense(prof, n=60) -> np.ndarray:
    """Points on the boundary: arcs sampled, straight edges interpolated."""
    p = prof.as_hull().polyline(n)
    q = np.roll(p, -1, axis=0)
    t = np.linspace(0, 1, 30, endpoint=False)[None, :, None]
    return (p[:, None, :] + t * (q - p)[:, None, :]).reshape(-1, 2)


def _dense_distance(a, b) -> float:
    from scipy.spatial import cKDTree

    d, _ = cKDTree(_dense(b)).query(_dense(a))
    return float(d.min())


discs = st.tuples(
    st.floats(-20, 20), st.floats(-20, 20), st.floats(0.5, 6)
)


def test_disc_distances_exact():
    assert profile_distance(Disc((0, 0), 1), Disc((5, 0), 2)) == pytest.approx(2.0, abs=1e-12)
    bar = HullOfDiscs(np.array([[0.0, 0.0], [20.0, 0.0]]), np.array([5.0, 5.0]))
    assert profile_distance(bar, Disc((10, 8), 1)) == pytest.approx(2.0, abs=1e-12)
    assert profile_distance(bar, Disc((10, 0), 1)) == 0.0
    assert point_profile_distance((26, 0), bar) == pytest.approx(1.0, abs=1e-12)


# --------------------------------------------------------------------------------------------------
# layers
# --------------------------------------------------------------------------------------------------
def _edges(pairs):
    return {frozenset(p) for p in pairs}


def _chromatic(n, edges):
    for k in range(1, n + 1):
        for col in itertools.product(range(k), repeat=n):
            if all(col[a] != col[b] for a, b in (tuple(e) for e in edges)):
                return k
    return n


@pytest.mark.parametrize(
    "n, edges, k",
    [
        (1, [], 1),
        (3, [], 1),
        (4, [(0, 1), (1, 2), (2, 3), (3, 0)], 2),  # C4: the four-bar
        (5, [(0, 1), (1, 2), (2, 3), (3, 4), (4, 0)], 3),  # C5
        (4, list(itertools.combinations(range(4), 2)), 4),  # K4
        (6, [(0, 1), (1, 2), (2, 0), (3, 4), (4, 5), (5, 3), (0, 3)], 3),
    ],
)
def test_assign_layers_minimal(n, edges, k):
    names = [f"l{i}" for i in range(n)]
    conf = _edges((names[a], names[b]) for a, b in edges)
    lay = assign_layers(names, conf)
    assert len(set(lay.values())) == k
    assert max(lay.values()) == k - 1
    assert all(lay[a] != lay[b] for a, b in (tuple(e) for e in conf))


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 6).flatmap(
    lambda n: st.tuples(st.just(n), st.sets(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1))))))
def test_assign_layers_matches_brute_force(case):
    n, raw = case
    edges = {frozenset(e) for e in raw if e[0] != e[1]}
    names = [f"l{i}" for i in range(n)]
    conf = {frozenset(names[i] for i in e) for e in edges}
    lay = assign_layers(names, conf)
    assert max(lay.values()) + 1 == _chromatic(n, edges)
    assert all(lay[a] != lay[b] for a, b in (tuple(e) for e in conf))


def test_assign_layers_honours_fixed_and_refuses_conflicts():
    names = ["a", "b", "c", "d"]
    conf = _edges([("a", "b"), ("b", "c"), ("c", "d"), ("d", "a")])
    lay = assign_layers(names, conf, fixed={"a": 1})
    assert lay["a"] == 1 and max(lay.values()) == 1
    lay = assign_layers(names, conf, fixed={"a": 0, "c": 2})
    assert lay["a"] == 0 and lay["c"] == 2
    with pytest.raises(FabricationError, match="cannot both be on layer 0"):
        assign_layers(names, conf, fixed={"a": 0, "b": 0})
    with pytest.raises(FabricationError, match="within 1 layers"):
        assign_layers(names, conf, max_layers=1)


def test_assign_layers_columns():
    # x is near the pin of joint J between a (bottom) and b: it may not sit in a..b+1
    conf = _edges([("a", "b")])
    col = Column("J", frozenset({"a", "b"}), frozenset({"x"}), above=1)
    lay = assign_layers(["a", "b", "x"], conf, columns=[col])
    lo, hi = min(lay["a"], lay["b"]), max(lay["a"], lay["b"]) + 1
    assert not lo <= lay["x"] <= hi
    with pytest.raises(FabricationError, match="column of joint J"):
        assign_layers(["a", "b", "x"], conf, fixed={"a": 0, "b": 1, "x": 2}, columns=[col])


def test_static_conflicts_fourbar():
    mech, pos = fourbar()
    fab = fabrication.resolve(mech)
    conf = static_conflicts(mech, pos, fab)
    assert conf == _edges([("ground", "crank"), ("crank", "coupler"), ("coupler", "rocker"),
                           ("rocker", "ground")])
    assert plan_layers(mech, pos, fab) == {"ground": 0, "crank": 1, "coupler": 0, "rocker": 1}


def test_static_conflicts_sees_overlap_in_pose():
    # crossed branch at crank 60 deg: C below the ground line, the coupler crosses the ground link
    mech, _ = fourbar(offset=(60, 80))
    pos = fourbar_pose(60.0, (60, 80), branch=-1)
    fab = fabrication.resolve(mech)
    outl = parts.link_outlines(mech, pos, fab)
    assert profile_distance(outl["ground"], outl["coupler"]) == 0.0
    conf = static_conflicts(mech, pos, fab)
    assert frozenset(("ground", "coupler")) in conf
    lay = plan_layers(mech, pos, fab)
    assert lay["ground"] != lay["coupler"]
    assert len(set(lay.values())) >= 3


# --------------------------------------------------------------------------------------------------
# the plan
# --------------------------------------------------------------------------------------------------
def test_fourbar_plan_conventions():
    mech, pos = fourbar()
    fab, lay, asm = build_plan(mech, pos)
    t, gap = 4.0, 0.4  # the designed 0.3 mm axial clearance rounded up to two 0.2 mm layers
    assert fab.axial_gap == 0.3 and asm.axial_gap == gap
    assert asm.layer_z["ground"] == (0.0, t) and asm.layer_z["coupler"] == (0.0, t)
    assert asm.layer_z["crank"] == pytest.approx((t + gap, 2 * t + gap))
    j = fab.joints["A"].feature
    # pin owner is the lowest link: ground carries the pins at A and D, coupler at B and C
    owners = {cp.joint: cp.a for cp in asm.clearance_pairs}
    assert owners == {"A": "ground", "B": "coupler", "C": "coupler", "D": "ground"}
    g = asm.part("ground")
    assert len(g.prisms[0].holes) == 0  # solid at its own joints
    pins = [p for p in g.prisms[1:] if isinstance(p.profile, Disc) and p.profile.r == j.pin_r]
    caps = [p for p in g.prisms[1:] if isinstance(p.profile, Disc) and p.profile.r == j.cap_r]
    assert len(pins) == 2 and len(caps) == 2
    top = asm.layer_z["crank"][1]
    for p in pins:
        assert p.z0 == pytest.approx(t) and p.z1 == pytest.approx(top + gap)
    for c in caps:
        assert c.z0 == pytest.approx(top + gap) and c.height == pytest.approx(j.cap_thickness)
        assert c.profile.r > j.bore_r
    crank = asm.part("crank")
    assert [h.r for h in crank.prisms[0].holes] == [j.bore_r, j.bore_r]
    for cp in asm.clearance_pairs:
        assert cp.radial == pytest.approx(fab.joints[cp.joint].params.radial_clearance)
        assert cp.axial_designed == fab.joints[cp.joint].params.axial_clearance
        assert cp.axial == pytest.approx(gap)
    assert asm.height == pytest.approx(top + gap + j.cap_thickness)
    assert asm.chord_error <= 0.1 * fab.min_clearance + 1e-15


def test_bar_volume_plan_is_analytic():
    mech, pos = fourbar()
    fab, _, asm = build_plan(mech, pos)
    r, t, rb = 5.0, 4.0, fab.joints["A"].feature.bore_r
    assert fab.links["crank"].instance.area() == pytest.approx(math.pi * r * r + 2 * r * 20)
    want = (math.pi * r * r + 2 * r * 20 - 2 * math.pi * rb * rb) * t
    assert asm.part("crank").volume() == pytest.approx(want, rel=1e-12)


def test_plan_json_roundtrip():
    mech, pos = fourbar()
    _, _, asm = build_plan(mech, pos)
    back = Assembly.from_json(asm.to_json())
    assert back.to_json() == asm.to_json()


def test_plan_refuses_pose_off_the_bed():
    mech, pos = fourbar(offset=(2.0, 40.0))
    fab = fabrication.resolve(mech)
    with pytest.raises(FabricationError, match="leaves the bed"):
        plan_parts(mech, pos, plan_layers(mech, pos, fab), fab)


def test_plan_refuses_shape_mismatch():
    mech, pos = fourbar()
    pos["B"] = (pos["B"][0] + 1.0, pos["B"][1])
    fab = fabrication.resolve(mech)
    with pytest.raises(FabricationError, match="does not match"):
        plan_parts(mech, pos, {"ground": 0, "crank": 1, "coupler": 0, "rocker": 1}, fab)


def test_ternary_plate_plan():
    mech, pos = ternary()
    mech.fabrication = {"link": {"width": 10}}
    mech.links["frame"].template = "plate"
    mech.links["frame"].params = {"lightening": True}
    fab, lay, asm = build_plan(mech, pos)
    frame = asm.part("frame")
    assert fab.links["frame"].template == "plate"
    assert len(fab.links["frame"].instance.holes) == 1
    assert lay["frame"] == 0 and lay["arm"] == 1
    # bore at C only (A and B have a single link), plus the lightening hole
    assert len(frame.prisms[0].holes) == 1  # frame owns C: no bore there, lightening hole only
    assert len(asm.part("arm").prisms[0].holes) == 1


def test_sdm_insert_plan():
    fab_spec = {"process": "sdm", "link": {"width": 12, "thickness": 5},
                "joint": {"kind": "insert", "shaft_d": 3.0, "bushing_od": 6.0, "bushing_len": 3.0}}
    mech, pos = fourbar(fab_spec)
    fab, lay, asm = build_plan(mech, pos)
    names = {p.name for p in asm.parts}
    assert {"A_shaft", "A_bushing_crank", "D_bushing_rocker"} <= names
    assert all(p.kind == "insert" for p in asm.parts if "_" in p.name)
    assert {(c.a, c.b) for c in asm.contacts} >= {("A_shaft", "ground"), ("A_bushing_crank", "crank")}
    crank = asm.part("crank")
    zs = [(p.z0, p.z1) for p in crank.prisms]
    assert zs[0][0] == pytest.approx(asm.layer_z["crank"][0]) and len(zs) == 3  # bushing centred
    seq = asm.insert_sequence
    assert [s["order"] for s in seq] == list(range(len(seq)))
    assert seq[-1]["part"].endswith("_shaft")  # shafts go in last, through the bushings
