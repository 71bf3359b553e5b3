"""Kinematics: mobility, dyad decomposition, closure, intervals, branches, circuits, sweeps.

The canonical mechanisms (FOURBAR, FIVEBAR, WATT, WATT1, STEPHENSON) are module-level fixtures,
``{link: {joint: (x, y)}}`` in millimetres with ``ground`` the ground link, reusable in models/.
Each assembles over a full rotation of its input(s) on the all-(+1) branch (tested below).
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.errors import KinematicsError
from pipeline.kinematics import Linkage, arc_box, grubler
from pipeline.spec import Motion, load_spec

MODELS = Path(__file__).resolve().parent.parent / "models"

# ----------------------------------------------------------------------------------------------
# canonical mechanisms
# ----------------------------------------------------------------------------------------------
#: Four-bar (Grashof crank-rocker): ground A-D 50, crank A-B 20, coupler B-C 55, rocker D-C 40.
FOURBAR = {
    "ground": {"A": (0.0, 0.0), "D": (50.0, 0.0)},
    "crank": {"A": (0.0, 0.0), "B": (20.0, 0.0)},
    "coupler": {"B": (0.0, 0.0), "C": (55.0, 0.0)},
    "rocker": {"D": (0.0, 0.0), "C": (40.0, 0.0)},
}

#: Two-input five-bar: ground A-E 50, cranks 20, couplers 50 (|B-D| in [10, 90], always closes).
FIVEBAR = {
    "ground": {"A": (0.0, 0.0), "E": (50.0, 0.0)},
    "left": {"A": (0.0, 0.0), "B": (20.0, 0.0)},
    "left_coupler": {"B": (0.0, 0.0), "C": (50.0, 0.0)},
    "right_coupler": {"C": (0.0, 0.0), "D": (50.0, 0.0)},
    "right": {"E": (0.0, 0.0), "D": (20.0, 0.0)},
}

#: Watt II six-bar: ternary ground {A, D, F} and ternary rocker {D, C, E} share joint D. The
#: FOURBAR drives a second four-bar D-E-G-F through the bell-crank rocker.
WATT = {
    "ground": {"A": (0.0, 0.0), "D": (50.0, 0.0), "F": (95.0, 10.0)},
    "crank": {"A": (0.0, 0.0), "B": (20.0, 0.0)},
    "coupler": {"B": (0.0, 0.0), "C": (55.0, 0.0)},
    "rocker": {"D": (0.0, 0.0), "C": (40.0, 0.0), "E": (25.0, -20.0)},
    "link5": {"E": (0.0, 0.0), "G": (50.0, 0.0)},
    "output": {"F": (0.0, 0.0), "G": (35.0, 0.0)},
}

#: Watt I six-bar: binary ground {A, F}; ternary crank {A, B, C} and ternary floater {C, E, D}
#: share joint C; loops ground-crank-floater-rocker and crank-link5-link6-floater.
WATT1 = {
    "ground": {"A": (0.0, 0.0), "F": (60.0, 0.0)},
    "crank": {"A": (0.0, 0.0), "B": (20.0, 0.0), "C": (10.0, 15.0)},
    "floater": {"C": (0.0, 0.0), "E": (50.0, 0.0), "D": (25.0, 20.0)},
    "rocker": {"F": (0.0, 0.0), "E": (40.0, 0.0)},
    "link5": {"B": (0.0, 0.0), "G": (45.0, 0.0)},
    "link6": {"D": (0.0, 0.0), "G": (40.0, 0.0)},
}

#: Stephenson six-bar: ternary ground {A, D, F} and ternary coupler {B, C, E}, not adjacent
#: (separated by binary links): the FOURBAR with a coupler point E driving the dyad E-G-F.
#: Full crank rotation on branches (+1, +-1); on (-1, +-1) only theta in [0.328, 5.177] rad.
STEPHENSON = {
    "ground": {"A": (0.0, 0.0), "D": (50.0, 0.0), "F": (10.0, 60.0)},
    "crank": {"A": (0.0, 0.0), "B": (20.0, 0.0)},
    "coupler": {"B": (0.0, 0.0), "C": (55.0, 0.0), "E": (25.0, 20.0)},
    "rocker": {"D": (0.0, 0.0), "C": (40.0, 0.0)},
    "link5": {"E": (0.0, 0.0), "G": (40.0, 0.0)},
    "output": {"F": (0.0, 0.0), "G": (35.0, 0.0)},
}

#: One link: the ground alone (M = 0, no input): a valid structure.
SINGLE = {"ground": {"A": (0.0, 0.0), "B": (10.0, 0.0)}}

#: Open chain of two links in series from the ground (M = 2), with a tip point T.
OPEN2 = {
    "ground": {"O": (0.0, 0.0)},
    "upper": {"O": (0.0, 0.0), "J": (30.0, 0.0)},
    "lower": {"J": (0.0, 0.0), "T": (20.0, 0.0)},
}


def fourbar(g, a, b, c, point=None):
    """Four-bar ground g, crank a, coupler b, rocker c (optional coupler point P)."""
    coupler = {"B": (0.0, 0.0), "C": (b, 0.0)}
    if point is not None:
        coupler["P"] = tuple(point)
    return {
        "ground": {"A": (0.0, 0.0), "D": (g, 0.0)},
        "crank": {"A": (0.0, 0.0), "B": (a, 0.0)},
        "coupler": coupler,
        "rocker": {"D": (0.0, 0.0), "C": (c, 0.0)},
    }


NON_GRASHOF = fourbar(50, 35, 30, 40)  # s + l = 80 > 75: triple-rocker, toggles at +-1.9132
TOGGLE_NG = math.acos((35**2 + 50**2 - 70**2) / (2 * 35 * 50))  # |B-D| = b + c
PARALLELOGRAM = fourbar(50, 20, 50, 20)  # change point

MECHS = {
    "single": (SINGLE, 0),
    "open2": (OPEN2, 2),
    "fourbar": (FOURBAR, 1),
    "fivebar": (FIVEBAR, 2),
    "watt": (WATT, 1),
    "watt1": (WATT1, 1),
    "stephenson": (STEPHENSON, 1),
}
CLOSED = ["fourbar", "fivebar", "watt", "watt1", "stephenson"]


def build(name, **kw):
    return Linkage(MECHS[name][0], "ground", **kw)


def random_thetas(rng, L, K):
    return rng.uniform(-math.pi, math.pi, (K, L.n_inputs))


def assert_closure(L, pos, rel=1e-9):
    """Every pair of joints of every link at its shape distance (relative 1e-9); ground fixed."""
    for link, sh in L.shape.items():
        names = list(sh)
        for j1, j2 in itertools.combinations(names, 2):
            want = np.linalg.norm(sh[j1] - sh[j2])
            got = np.linalg.norm(pos[:, L.jidx[j1]] - pos[:, L.jidx[j2]], axis=-1)
            np.testing.assert_array_less(np.abs(got - want), rel * max(want, 1.0))
    for j, xy in L.shape[L.ground].items():
        np.testing.assert_allclose(pos[:, L.jidx[j]], np.broadcast_to(xy, (len(pos), 2)), atol=1e-12)


def angle_in(a, lo, hi, tol=1e-12):
    """a (mod 2 pi) inside the unwrapped interval [lo, hi]."""
    k = np.ceil((lo - a) / (2 * math.pi) - 1e-13)
    return a + 2 * math.pi * k <= hi + tol


# ----------------------------------------------------------------------------------------------
# mobility and decomposition
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(MECHS))
def test_mobility_and_inputs(name):
    mech, M = MECHS[name]
    L = Linkage(mech, "ground")
    assert L.mobility == M
    assert L.n_inputs == M
    placed = {L.ground} | {s.link for s in L.steps if s.kind == "input"}
    placed |= {l for d in L.dyads for l in (d.link_a, d.link_b)}
    assert placed == set(mech)
    # every input pivoted on the ground link when possible
    g = set(mech["ground"])
    if name != "open2":
        assert all(i.pivot in g for i in L.inputs)
    assert all(i.ref_link == "ground" for i in L.inputs)


def test_grubler_formula():
    assert grubler(4, [2, 2, 2, 2]) == 1
    assert grubler(6, [2] * 7) == 1
    assert grubler(5, [2] * 5) == 2
    assert grubler(3, [2, 2, 2]) == 0
    assert grubler(4, [2, 3, 1]) == 9 - 2 - 4


def test_fourbar_decomposition():
    L = build("fourbar")
    assert [i.link for i in L.inputs] == ["crank"]
    (d,) = L.dyads
    assert (d.joint, d.link_a, d.p, d.link_b, d.q) == ("C", "coupler", "B", "rocker", "D")
    assert [s.kind for s in L.steps] == ["input", "rigid", "dyad", "rigid", "rigid"]
    assert L.joints == ["A", "D", "B", "C"]


def test_prefer_inputs_and_joint_order():
    L = Linkage(FOURBAR, "ground", prefer_inputs=["rocker"], joint_order=["A", "B", "C", "D"])
    assert [i.link for i in L.inputs] == ["rocker"]
    assert L.joints == ["A", "B", "C", "D"]
    assert L.fourbar.crank == "rocker" and L.fourbar.A == "D"


def test_ternary_links_place_their_third_joint():
    L = build("watt")
    rig = [s for s in L.steps if s.kind == "rigid" and s.link == "rocker"]
    assert rig and rig[0].joints == ("E",)
    L = build("stephenson")
    rig = [s for s in L.steps if s.kind == "rigid" and s.link == "coupler"]
    assert rig[0].joints == ("E",)
    assert [d.joint for d in L.dyads] == ["C", "G"]


def test_from_mechanism_prefers_the_motion_input():
    """A spec Mechanism: its joint order, and ``motion.input`` as the input when it can be one."""
    mech = load_spec(MODELS / "fourbar.yaml")
    L = Linkage.from_mechanism(mech)
    assert L.joints == mech.joint_names == ["A", "B", "C", "D"]
    assert [i.link for i in L.inputs] == ["crank"]
    rocker = mech.model_copy(update={"motion": Motion(input="rocker", range_deg=None, joint="D",
                                                       relative_to="ground")})
    assert [i.link for i in Linkage.from_mechanism(rocker).inputs] == ["rocker"]
    free = mech.model_copy(update={"motion": None})
    assert [i.link for i in Linkage.from_mechanism(free).inputs] == ["crank"]


# ----------------------------------------------------------------------------------------------
# errors
# ----------------------------------------------------------------------------------------------
def test_over_constrained_triangle():
    tri = {"ground": {"A": (0, 0), "B": (10, 0)}, "l1": {"A": (0, 0), "C": (8, 0)},
           "l2": {"B": (0, 0), "C": (8, 0)}}
    with pytest.raises(KinematicsError, match=r"over-constrained \(Grubler mobility 0\): links ground, l1, l2") as e:
        Linkage(tri, "ground")
    assert set(e.value.links) == {"ground", "l1", "l2"}


def test_over_constrained_fourbar_with_diagonal():
    mech = dict(FOURBAR, diagonal={"B": (0, 0), "D": (40, 0)})
    with pytest.raises(KinematicsError, match=r"over-constrained \(Grubler mobility 0\)"):
        Linkage(mech, "ground")
    mech = dict(FOURBAR, diag1={"B": (0, 0), "D": (40, 0)}, diag2={"A": (0, 0), "C": (50, 0)})
    with pytest.raises(KinematicsError, match=r"over-constrained \(Grubler mobility -1\)"):
        Linkage(mech, "ground")


def test_grubler_mismatch_not_solvable_by_dyads():
    # a bar welding two ground joints (-1) plus an open chain (+2): M = 1 but no decomposition
    mech = {"ground": {"A": (0, 0), "B": (10, 0), "O": (30, 0)}, "bar": {"A": (0, 0), "B": (10, 0)},
            "l1": {"O": (0, 0), "J": (30, 0)}, "l2": {"J": (0, 0), "T": (20, 0)}}
    with pytest.raises(KinematicsError, match=r"not solvable by dyads with 1 input") as e:
        Linkage(mech, "ground")
    assert "bar" in e.value.links


def test_disconnected():
    mech = dict(FOURBAR, lone={"X": (0, 0), "Y": (5, 0)})
    with pytest.raises(KinematicsError, match=r"disconnected: links lone") as e:
        Linkage(mech, "ground")
    assert e.value.links == ("lone",)


def test_fourbar_cannot_close():
    with pytest.raises(KinematicsError,
                       match=r"cannot close: link rocker \(100\) longer than the others together \(95\)") as e:
        Linkage(fourbar(50, 20, 25, 100), "ground")
    assert e.value.links == ("rocker",)
    with pytest.raises(KinematicsError, match=r"cannot move: link rocker"):
        Linkage(fourbar(50, 20, 25, 95), "ground")


def test_sixbar_cannot_close_names_dyad():
    mech = dict(WATT, link5={"E": (0, 0), "G": (5, 0)}, output={"F": (0, 0), "G": (5, 0)})
    with pytest.raises(KinematicsError, match=r"cannot close: dyad at joint G \(links link5, output") as e:
        Linkage(mech, "ground")
    assert set(e.value.links) == {"link5", "output"}


def test_bad_links():
    with pytest.raises(KinematicsError, match="fewer than two joints"):
        Linkage(dict(FOURBAR, stub={"B": (0, 0)}), "ground")
    with pytest.raises(KinematicsError, match="coincide"):
        Linkage(dict(FOURBAR, crank={"A": (0, 0), "B": (0, 0)}), "ground")
    with pytest.raises(KinematicsError, match="ground link 'base'"):
        Linkage(FOURBAR, "base")


def test_theta_shape_checked():
    L = build("fivebar")
    with pytest.raises(KinematicsError, match=r"need \(K, 2\)"):
        L.solve(np.zeros((3, 1)))
    with pytest.raises(KinematicsError, match="signs"):
        build("watt").solve(np.zeros((1, 1)), [1])


# ----------------------------------------------------------------------------------------------
# solve
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(MECHS))
def test_closure_at_random_poses(name):
    rng = np.random.default_rng(7)
    L = build(name)
    th = random_thetas(rng, L, 2000)
    n_ok = 0
    for br in L.branch_combinations():
        sol = L.solve(th, br)
        n_ok += sol.ok.sum()
        assert np.isnan(sol.pos[~sol.ok]).all()
        assert_closure(L, sol.pos[sol.ok])
        # frame angles agree with the positions and place every joint rigidly
        ang = L.link_angles(sol.pos[sol.ok])
        d = (ang - sol.ang[sol.ok] + math.pi) % (2 * math.pi) - math.pi
        assert np.abs(d).max() < 1e-9
        for link, sh in L.shape.items():
            j0 = next(iter(sh))
            for j, xy in sh.items():
                phi = ang[:, L.lidx[link]]
                v = xy - sh[j0]
                rot = np.stack([np.cos(phi) * v[0] - np.sin(phi) * v[1],
                                np.sin(phi) * v[0] + np.cos(phi) * v[1]], -1)
                np.testing.assert_allclose(sol.pos[sol.ok][:, L.jidx[j]],
                                           sol.pos[sol.ok][:, L.jidx[j0]] + rot, atol=1e-9)
        # branch signs of the solved poses are the requested ones
        if L.n_dyads:
            good = sol.ok & (sol.margin > 1e-9)
            assert (L.branch_of(sol.pos[good]) == np.asarray(br)).all()
    assert n_ok > 0


@pytest.mark.parametrize("name", CLOSED)
def test_full_rotation_on_plus_branch(name):
    """The fixtures assemble over the full input range on the all-(+1) branch."""
    L = build(name)
    g = np.linspace(-math.pi, math.pi, 181)
    th = np.stack(np.meshgrid(*[g] * L.n_inputs, indexing="ij"), -1).reshape(-1, L.n_inputs)
    sol = L.solve(th, np.ones(L.n_dyads))
    assert sol.ok.all()
    assert sol.margin.min() > 0.05 or name == "fivebar"


def test_open_chain_and_single_link():
    L = build("open2")
    sol = L.solve(np.array([[0.3, 1.0]]))
    J, T = sol.pos[0, L.jidx["J"]], sol.pos[0, L.jidx["T"]]
    np.testing.assert_allclose(J, 30 * np.array([math.cos(0.3), math.sin(0.3)]), atol=1e-12)
    np.testing.assert_allclose(T, J + 20 * np.array([math.cos(1.0), math.sin(1.0)]), atol=1e-12)
    L = build("single")
    sol = L.solve(np.zeros((4, 0)))
    assert sol.ok.all() and sol.pos.shape == (4, 2, 2)
    np.testing.assert_allclose(sol.pos[:, 1], [[10, 0]] * 4)
    assert (L.intervals(np.zeros((2, 0)), np.zeros((2, 0))).status == 1).all()


def test_margin_is_sine_of_transmission_angle():
    L = build("fourbar")
    th = np.linspace(-3, 3, 50)
    sol = L.solve(th, [1])
    B, C, D = (sol.pos[:, L.jidx[j]] for j in "BCD")
    u, v = B - C, D - C
    mu = np.arccos(np.sum(u * v, -1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1)))
    np.testing.assert_allclose(sol.margin, np.abs(np.sin(mu)), atol=1e-12)


def test_toggle_tolerance_scaled_to_lengths():
    L = Linkage(NON_GRASHOF, "ground")
    sol = L.solve(np.array([TOGGLE_NG, -TOGGLE_NG, TOGGLE_NG + 1e-7]), [1])
    assert sol.ok.tolist() == [True, True, False]
    assert sol.margin[0] < 1e-6
    assert_closure(L, sol.pos[:2])
    # large dimensions: same behaviour (the tolerance scales)
    big = Linkage(fourbar(5e4, 3.5e4, 3e4, 4e4), "ground")
    s2 = big.solve(np.array([TOGGLE_NG]), [1])
    assert s2.ok[0]
    assert_closure(big, s2.pos)


def test_place_rotates_and_translates():
    rng = np.random.default_rng(3)
    L = build("watt")
    sol = L.solve(random_thetas(rng, L, 20), [1, 1])
    psi = rng.uniform(-3, 3, 20)
    off = rng.uniform(-100, 100, (20, 2))
    bed = L.place(sol.pos, psi, off)
    np.testing.assert_allclose(bed[:, 0], L.place(sol.pos[:, :1], psi, off)[:, 0])
    assert_closure(L, L.place(bed - off[:, None], -psi, 0.0))
    d = L.link_angles(bed) - L.link_angles(sol.pos) - psi[:, None]
    assert np.abs((d + math.pi) % (2 * math.pi) - math.pi).max() < 1e-9
    # the ground-frame origin goes to offset
    np.testing.assert_allclose(L.place(np.zeros((20, 1, 2)), psi, off)[:, 0], off)


# ----------------------------------------------------------------------------------------------
# intervals
# ----------------------------------------------------------------------------------------------
def _check_intervals(L, rng, br, lo, hi, samples=200, refine=None):
    """Sample inside each box (corners included): all solved values inside; status honest. ``refine``:
    (pieces, depth) of :func:`pipeline.kinematics.intervals.refine_unknown` applied to the enclosure."""
    K, m = lo.shape
    I = L.intervals(lo, hi, br, refine=refine)
    u = rng.uniform(0, 1, (K, samples, m))
    corners = np.array(list(itertools.product([0.0, 1.0], repeat=m)))
    u[:, : len(corners)] = corners
    th = lo[:, None] + u * (hi - lo)[:, None]
    sol = L.solve(th.reshape(K * samples, m), br)
    pos = sol.pos.reshape(K, samples, -1, 2)
    ok = sol.ok.reshape(K, samples)
    ang = sol.ang.reshape(K, samples, -1)
    assert (I.ang_lo <= I.ang_hi).all()
    for k in range(K):
        o = ok[k]
        if I.status[k] == 0:
            assert not o.any(), f"box {k} pruned but closes"
            continue
        if I.status[k] == 1:
            assert o.all(), f"box {k} said to close everywhere"
        if not o.any():
            continue
        p = pos[k][o]
        assert (p >= I.pos_lo[k]).all() and (p <= I.pos_hi[k]).all(), f"box {k}: position outside"
        assert angle_in(ang[k][o], I.ang_lo[k], I.ang_hi[k]).all(), f"box {k}: angle outside"
    return I


@pytest.mark.parametrize("name", list(MECHS))
def test_intervals_conservative_fixtures(name):
    rng = np.random.default_rng(11)
    L = build(name)
    m = L.n_inputs
    for br in L.branch_combinations():
        K = 150
        c = rng.uniform(-math.pi, math.pi, (K, m))
        w = 10 ** rng.uniform(-4, 0.7, (K, m))
        _check_intervals(L, rng, br, c - w / 2, c + w / 2)


def test_intervals_conservative_random_fourbars():
    rng = np.random.default_rng(5)
    statuses = set()
    n = 0
    while n < 200:
        g, a, b, c = rng.uniform(5, 60, 4)
        try:
            L = Linkage(fourbar(g, a, b, c, point=rng.uniform(-30, 30, 2)), "ground")
        except KinematicsError:
            continue
        n += 1
        K = 60
        cc = rng.uniform(-math.pi, math.pi, (K, 1))
        w = 10 ** rng.uniform(-5, 0.8, (K, 1))
        I = _check_intervals(L, rng, [int(rng.choice([-1, 1]))], cc - w / 2, cc + w / 2, samples=150)
        statuses |= set(I.status.tolist())
    assert statuses == {0, 1, 2}


def test_intervals_conservative_random_sixbars():
    """Perturbed Watt/Stephenson dimensions; boxes of all sizes; every branch."""
    rng = np.random.default_rng(9)
    for base in (WATT, WATT1, STEPHENSON):
        for _ in range(15):
            mech = {l: {j: tuple(np.asarray(xy) * rng.uniform(0.85, 1.15)) if l != "ground" else xy
                        for j, xy in sh.items()} for l, sh in base.items()}
            try:
                L = Linkage(mech, "ground")
            except KinematicsError:
                continue
            for br in L.branch_combinations():
                cc = rng.uniform(-math.pi, math.pi, (40, 1))
                w = 10 ** rng.uniform(-4, 0.5, (40, 1))
                _check_intervals(L, rng, br, cc - w / 2, cc + w / 2, samples=100)


def _toggles(L, br, n=20001):
    """The inputs where a one-input linkage stops closing, to rounding (bisection of a fine scan)."""
    th = np.linspace(-math.pi, math.pi, n)
    ok = np.asarray(L.solve(th[:, None], br).ok, bool)
    out = []
    for k in np.flatnonzero(ok[1:] != ok[:-1]):
        a, b = th[k], th[k + 1]
        for _ in range(60):
            c = 0.5 * (a + b)
            if bool(L.solve(np.array([[c]]), br).ok[0]) == bool(ok[k]):
                a = c
            else:
                b = c
        out.append(0.5 * (a + b))
    return out


def _toggling_linkages(rng, n):
    """The non-Grashof fixture, ``n`` random non-Grashof four-bars (every one has toggles) and the
    Stephenson six-bar."""
    linkages = [Linkage(NON_GRASHOF, "ground")]
    while len(linkages) < n + 1:
        g, a, b, c = rng.uniform(5, 60, 4)
        s = np.sort([g, a, b, c])
        if s[0] + s[3] <= s[1] + s[2] or s[3] >= s[0] + s[1] + s[2] - 1:
            continue
        linkages.append(Linkage(fourbar(g, a, b, c, point=rng.uniform(-30, 30, 2)), "ground"))
    return linkages + [build("stephenson")]


def test_intervals_conservative_tiny_boxes_at_toggles():
    """Boxes from 1e-13 to 1e-6 rad wide on a toggle (non-Grashof four-bars, a Stephenson six-bar), where
    the intervals' padding is what keeps them conservative: every closing sample inside."""
    rng = np.random.default_rng(17)
    cases = 0
    for L in _toggling_linkages(rng, 5):
        for br in L.branch_combinations():
            for e in _toggles(L, br):
                w = 10 ** rng.uniform(-13, -6, (40, 1))
                c = e + rng.uniform(-0.5, 0.5, (40, 1)) * w
                I = _check_intervals(L, rng, br, c - w / 2, c + w / 2, samples=60)
                cases += int(np.sum(I.status == 2))
    assert cases >= 100


def test_refined_intervals_are_conservative_and_decide_boxes_near_toggles():
    """refine_unknown near the toggles of non-Grashof four-bars and a Stephenson six-bar, boxes 1e-4 to
    0.3 rad wide: every closing sample inside the refined enclosure, which is inside the plain one; the
    plain status 0 and 1 kept; and most boxes that the plain enclosure leaves unknown (status 2) though
    none of their samples closes are proved non-closing (status 0), which the plain one never does."""
    rng = np.random.default_rng(23)
    unknown_open = decided = 0
    for L in _toggling_linkages(rng, 4):
        for br in L.branch_combinations():
            for e in _toggles(L, br):
                w = 10 ** rng.uniform(-4, -0.5, (40, 1))
                c = e + rng.uniform(-1.5, 1.5, (40, 1)) * w
                lo, hi = c - w / 2, c + w / 2
                plain = L.intervals(lo, hi, br)
                I = _check_intervals(L, rng, br, lo, hi, samples=80, refine=(4, 2))
                st0 = np.asarray(plain.status)
                assert (I.status[st0 != 2] == st0[st0 != 2]).all()
                live = I.status != 0
                assert (I.pos_lo[live] >= plain.pos_lo[live]).all() and (I.pos_hi[live] <= plain.pos_hi[live]).all()
                assert (I.ang_hi - I.ang_lo <= plain.ang_hi - plain.ang_lo)[live].all()
                th = lo + rng.uniform(0, 1, (40, 200)) * w
                closes = np.asarray(L.solve(th.reshape(-1, 1), br).ok, bool).reshape(40, 200).any(1)
                cand = (st0 == 2) & ~closes
                unknown_open += int(cand.sum())
                decided += int((I.status[cand] == 0).sum())
    assert unknown_open >= 30
    assert decided >= 0.5 * unknown_open, (decided, unknown_open)


@pytest.mark.parametrize("name", CLOSED)
def test_intervals_shrink_linearly(name):
    L = build(name)
    rng = np.random.default_rng(2)
    c = rng.uniform(-math.pi, math.pi, (20, L.n_inputs))
    br = np.ones(L.n_dyads)
    c = c[L.solve(c, br).margin > 0.2][:5]
    widths = []
    for w in (1e-2, 1e-3, 1e-4):
        I = L.intervals(c - w / 2, c + w / 2, br)
        assert (I.status == 1).all()
        widths.append(((I.pos_hi - I.pos_lo).max(axis=(1, 2)), (I.ang_hi - I.ang_lo).max(axis=1)))
    for (p0, a0), (p1, a1) in zip(widths, widths[1:]):
        np.testing.assert_allclose(p0 / p1, 10, rtol=0.1)
        np.testing.assert_allclose(a0 / a1, 10, rtol=0.1)
    # and the widths are of the order of (lengths x input width)
    assert (widths[-1][0] < 1e-4 * 200).all()


def test_intervals_status_prune_and_certain():
    L = Linkage(NON_GRASHOF, "ground")
    I = L.intervals(np.array([[2.2], [1.0], [1.8]]), np.array([[2.6], [1.1], [2.0]]), [1])
    assert I.status.tolist() == [0, 1, 2]
    # unknown direction (P-Q box containing the origin) gives full angle intervals, still safe
    L = Linkage(dict(FIVEBAR, ground={"A": (0.0, 0.0), "E": (10.0, 0.0)}), "ground")
    I = _check_intervals(L, np.random.default_rng(0), [1], np.array([[-3.0, -3.0]]), np.array([[3.0, 3.0]]))
    assert (I.ang_hi - I.ang_lo)[0, L.lidx["left_coupler"]] >= 2 * math.pi


@settings(max_examples=200, deadline=None)
@given(st.floats(-10, 10), st.floats(0, 7), st.floats(0.1, 50))
def test_arc_box_exact(lo, w, r):
    bmin, bmax = arc_box(np.array(r), np.array(lo), np.array(lo + w))
    t = np.linspace(lo, lo + w, 20001)
    pts = r * np.stack([np.cos(t), np.sin(t)], -1)
    assert (pts >= bmin - 1e-12).all() and (pts <= bmax + 1e-12).all()
    tight = 1e-6 * r + r * (w / 20000) ** 2
    np.testing.assert_allclose(bmin, pts.min(0), atol=tight)
    np.testing.assert_allclose(bmax, pts.max(0), atol=tight)


# ----------------------------------------------------------------------------------------------
# branches
# ----------------------------------------------------------------------------------------------
def norton_rocker_angle(theta2, a, b, c, d, open_=True):
    """Norton, Design of Machinery, ch. 4: theta4 of the open (minus root) or crossed branch."""
    K1, K2, K3 = d / a, d / c, (a * a - b * b + c * c + d * d) / (2 * a * c)
    A = np.cos(theta2) - K1 - K2 * np.cos(theta2) + K3
    B = -2 * np.sin(theta2)
    C = K1 - (K2 + 1) * np.cos(theta2) + K3
    root = np.sqrt(B * B - 4 * A * C)
    return 2 * np.arctan2(-B - root if open_ else -B + root, 2 * A)


def test_open_crossed_drawn_example():
    """Crank straight up: the open assembly is the convex quadrilateral with C above the ground."""
    L = build("fourbar")
    assert L.branch_signs_for("open").tolist() == [1]
    assert L.branch_signs_for("crossed").tolist() == [-1]
    sol = L.solve(np.array([math.pi / 2]), L.branch_signs_for("open"))
    C = sol.pos[0, L.jidx["C"]]
    # drawn by hand: B = (0, 20), |BD| = sqrt(2900); along B->D x = (55^2 - 40^2 + 2900) /
    # (2 sqrt(2900)) = 40.157, h = sqrt(55^2 - x^2) = 37.580 to the left: C = (51.242, 39.981)
    np.testing.assert_allclose(C, [51.242, 39.981], atol=1e-3)
    A, B, D = (sol.pos[0, L.jidx[j]] for j in "ABD")
    quad = np.array([A, B, C, D])
    e = np.roll(quad, -1, 0) - quad
    turns = e[:, 0] * np.roll(e, -1, 0)[:, 1] - e[:, 1] * np.roll(e, -1, 0)[:, 0]
    assert (turns < 0).all()  # convex (clockwise A, B, C, D)
    assert L.branch_names(L.branch_of(sol.pos)[0]) == ["open"]
    sol = L.solve(np.array([math.pi / 2]), L.branch_signs_for("crossed"))
    assert sol.pos[0, L.jidx["C"], 1] < 0
    assert L.branch_report(sol.pos[0])["C"] == {
        "sign": -1, "name": "crossed", "links": ["coupler", "rocker"], "p": "B", "q": "D"}


@pytest.mark.parametrize("dims", [(50, 20, 55, 40), (50, 35, 30, 40), (20, 40, 50, 45), (50, 40, 20, 45)])
def test_open_matches_norton_everywhere(dims):
    g, a, b, c = dims
    L = Linkage(fourbar(g, a, b, c), "ground")
    th = np.linspace(-math.pi, math.pi, 721)
    for name in ("open", "crossed"):
        sol = L.solve(th, L.branch_signs_for(name))
        ok = sol.ok & (sol.margin > 1e-6)
        phi4 = sol.ang[ok, L.lidx["rocker"]]
        ref = norton_rocker_angle(th[ok], a, b, c, g, open_=(name == "open"))
        diff = (phi4 - ref + math.pi) % (2 * math.pi) - math.pi
        assert np.abs(diff).max() < 1e-9


def test_open_follows_input_roles_and_ordering():
    # the same mechanism listed in another order / driven by the rocker: open is defined with
    # the input as the crank (A its pivot), cross(D - B, C - B) > 0
    for kw, mech in (({}, dict(reversed(list(FOURBAR.items())))),
                     ({"prefer_inputs": ["rocker"]}, FOURBAR)):
        L = Linkage(mech, "ground", **kw)
        fb = L.fourbar
        sol = L.solve(np.linspace(-3, 3, 40), L.branch_signs_for("open"))
        if not sol.ok.any():
            continue
        p = sol.pos[sol.ok]
        B, C, D = (p[:, L.jidx[j]] for j in (fb.B, fb.C, fb.D))
        u, v = D - B, C - B
        assert (u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0] > 0).all()


def test_branch_signs_for_dicts_and_errors():
    L = build("watt")
    assert L.branch_signs_for({"G": -1}).tolist() == [0, -1]
    assert L.branch_signs_for({"C": 1, "G": -1}).tolist() == [1, -1]
    assert [s.tolist() for s in L.branch_combinations({"G": -1})] == [[1, -1], [-1, -1]]
    with pytest.raises(KinematicsError, match="E is not a dyad joint"):
        L.branch_signs_for({"E": 1})
    with pytest.raises(KinematicsError, match="only defined for a four-bar"):
        L.branch_signs_for("open")
    with pytest.raises(KinematicsError, match="sign must be"):
        L.branch_signs_for({"G": 2})
    with pytest.raises(KinematicsError, match="must be 'open'"):
        build("fourbar").branch_signs_for("elbow-up")
    assert L.branch_names([1, -1]) == ["C:left", "G:right"]
    sol = L.solve(np.array([0.5]), [1, -1])
    assert L.branch_of(sol.pos).tolist() == [[1, -1]]


# ----------------------------------------------------------------------------------------------
# Grashof, circuits, sweeps
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "mech, kind, cranks",
    [
        (FOURBAR, "crank-rocker", ("crank",)),
        (fourbar(50, 40, 55, 20), "crank-rocker", ("rocker",)),
        (fourbar(20, 40, 50, 45), "double-crank", ("crank", "rocker")),
        (fourbar(50, 40, 20, 45), "double-rocker", ()),
        (NON_GRASHOF, "triple-rocker", ()),
        (PARALLELOGRAM, "change-point", ()),
    ],
)
def test_grashof(mech, kind, cranks):
    g = Linkage(mech, "ground").grashof()
    assert g.kind == kind and g.cranks == cranks
    assert g.grashof == (g.s + g.l <= g.p + g.q + 1e-9)
    assert build("watt").grashof() is None


def test_sweep_full_rotation_crank_rocker():
    L = build("fourbar")
    th = np.linspace(0, 2 * math.pi, 361)
    for br in ([1], [-1]):
        sw = L.sweep(th, br)
        assert sw.events == [] and sw.reached.all() and sw.ok.all()
        assert (L.branch_of(sw.pos) == br[0]).all()  # never switches branch
        np.testing.assert_allclose(sw.pos[0], sw.pos[-1], atol=1e-9)


def test_sweep_reports_toggle_non_grashof():
    L = Linkage(NON_GRASHOF, "ground")
    th = np.linspace(0.0, 3.0, 301)
    sw = L.sweep(th, [1])
    (ev,) = sw.events
    assert ev.kind == "toggle" and ev.joint == "C" and set(ev.links) == {"coupler", "rocker"}
    assert abs(ev.theta[0] - TOGGLE_NG) < 1e-9
    assert sw.reached[: ev.index + 1].all() and not sw.reached[ev.index + 1:].any()
    assert (L.branch_of(sw.pos[sw.ok & sw.reached]) == 1).all()
    # starting outside the workspace
    sw = L.sweep(np.linspace(2.5, 3.0, 5), [1])
    assert sw.events[0].kind == "not-assembled" and not sw.reached.any()


def test_sweep_reports_branch_point_change_point():
    L = Linkage(PARALLELOGRAM, "ground")
    sw = L.sweep(np.linspace(1.0, 4.0, 200), [1])
    assert sw.events and sw.events[0].kind == "branch-point"
    assert abs(sw.events[0].theta[0] - math.pi) < 1e-6


def test_reachable_interval_and_circuits():
    L = build("fourbar")
    r = L.reachable_interval([1], 0, 0.3)
    assert r.full and r.lo <= 0.3 <= r.hi
    assert len(L.circuits()) == 2  # Grashof crank-rocker: open and crossed never meet
    assert not L.same_circuit(0.0, [1], 0.0, [-1])
    assert L.same_circuit(0.0, [1], 2.0, [1])

    L = Linkage(NON_GRASHOF, "ground")
    r = L.reachable_interval([-1], 0, 0.5)
    assert not r.full
    np.testing.assert_allclose([r.lo, r.hi], [-TOGGLE_NG, TOGGLE_NG], atol=1e-9)
    assert len(L.circuits()) == 1 and L.same_circuit(0.0, [1], 0.0, [-1])

    # the crank-rocker driven by its rocker: the rocker swings between the two toggles of the
    # crank-coupler dyad (|A-C| = 75 or 35), two circuits, each through both signs
    L = Linkage(FOURBAR, "ground", prefer_inputs=["rocker"])
    r = L.reachable_interval([1], 0, 1.8)
    lo, hi = math.acos((75**2 - 4100) / 4000), math.acos((35**2 - 4100) / 4000)
    np.testing.assert_allclose([r.lo, r.hi], [lo, hi], atol=1e-9)
    assert len(L.circuits()) == 2
    assert L.same_circuit(1.8, [1], 1.8, [-1]) and not L.same_circuit(1.8, [1], -1.8, [1])
    with pytest.raises(KinematicsError, match="does not assemble"):
        L.reachable_interval([1], 0, 0.0)


def test_stephenson_partial_circuit():
    L = build("stephenson")
    r = L.reachable_interval([-1, 1], 0, 2.0)
    assert not r.full and r.lo < 2.0 < r.hi and 4.5 < r.hi - r.lo < 5.0
    assert L.reachable_interval([1, -1], 0, 2.0).full
    assert L.same_circuit(2.0, [-1, 1], 2.0, [-1, -1])


def test_reachable_interval_two_inputs():
    L = build("fivebar")
    r = L.reachable_interval([1], 0, [0.3, 2.0])
    assert r.full


def test_closing_branches_and_interval_input_checks():
    assert len(build("stephenson").closing_branches) == 4
    L = build("fourbar")
    with pytest.raises(KinematicsError, match="theta_lo <= theta_hi"):
        L.intervals(np.array([[1.0]]), np.array([[0.5]]), [1])
    I = L.intervals(np.array([1.0]), np.array([1.5]), "open")
    assert I.status.tolist() == [1]


def test_intervals_conservative_random_fivebars():
    """Two-input boxes, including ones where the coupler joints' boxes overlap (unknown angle)."""
    rng = np.random.default_rng(21)
    n = 0
    while n < 40:
        g, a1, b1, b2, a2 = rng.uniform(5, 60, 5)
        mech = {"ground": {"A": (0.0, 0.0), "E": (g, 0.0)}, "left": {"A": (0.0, 0.0), "B": (a1, 0.0)},
                "lc": {"B": (0.0, 0.0), "C": (b1, 0.0), "T": tuple(rng.uniform(-20, 20, 2))},
                "rc": {"C": (0.0, 0.0), "D": (b2, 0.0)}, "right": {"E": (0.0, 0.0), "D": (a2, 0.0)}}
        try:
            L = Linkage(mech, "ground")
        except KinematicsError:
            continue
        n += 1
        cc = rng.uniform(-math.pi, math.pi, (40, 2))
        w = 10 ** rng.uniform(-4, 0.8, (40, 2))
        _check_intervals(L, rng, [int(rng.choice([-1, 1]))], cc - w / 2, cc + w / 2, samples=120)
