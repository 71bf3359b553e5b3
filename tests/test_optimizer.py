"""The certified optimizer against dense scans, closed forms and the paper's examples."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.errors import InfeasibleError
from pipeline.layers import same_layer_pairs
from pipeline.optimizer import TWO_PI, optimize
from pipeline.spec import load_spec

MODELS = Path(__file__).resolve().parent.parent / "models"


def write_spec(tmp_path: Path, data: dict, name: str = "m"):
    data = {"name": name, "units": "mm", **data}
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return load_spec(p)


def dense_best(res, n_per_dim=(720,), refine=True):
    """Best feasible objective of a dense grid over the pose variables, refined locally."""
    P = res.problem
    best = math.inf
    best_q = None
    best_br = None
    for br in P.branch_sets:
        axes = [np.linspace(P.dlo[k], P.dhi[k], n_per_dim[min(k, len(n_per_dim) - 1)], endpoint=False)
                for k in range(P.D)]
        grids = np.meshgrid(*axes, indexing="ij")
        q = np.stack([g.ravel() for g in grids], -1)
        v = P.evaluate_points(q, br)
        k = int(np.argmin(v))
        if v[k] < best:
            best, best_q, best_br = float(v[k]), q[k], br
    if refine and best_q is not None:
        # pattern search around the best grid point (feasibility kept: infeasible -> inf)
        step = (P.dhi - P.dlo) / np.array([n_per_dim[min(k, len(n_per_dim) - 1)] for k in range(P.D)])
        q = best_q.copy()
        for _ in range(60):
            improved = False
            for k in range(P.D):
                for sgn in (1, -1):
                    t = q.copy()
                    t[k] += sgn * step[k]
                    v = float(P.evaluate_points(t[None], best_br)[0])
                    if v < best:
                        best, q, improved = v, t, True
            if not improved:
                step = step / 2
                if np.all(step < 1e-9):
                    break
    return best


# ------------------------------------------------------------------------------------ single link
def link_spec(tmp_path, ta, tb, field=None, name="l"):
    proc = {"bed": [200, 200], "tolerance": ta}
    if field:
        proc["field"] = field
    return write_spec(tmp_path, {"process": proc, "joints": {"A": {}, "B": {"tolerance": tb}},
                                 "links": {"bar": {"joints": ["A", "B"], "length": 50}}}, name)


def test_paper_link_two_optima_along_tighter_axis():
    res = optimize(load_spec(MODELS / "link.yaml"))
    assert res.certified and res.gap <= 1e-6
    angles = sorted(o["angle_deg"] for o in res.optima)
    assert len(angles) == 2
    assert angles[0] == pytest.approx(90.0, abs=1e-3)
    assert angles[1] == pytest.approx(270.0, abs=1e-3)
    # variability along Y: 2*(hy_A + hy_B) + second-order terms, exactly D_max - D_min of the boxes
    L, hxa, hya, hxb, hyb = 50, 0.10, 0.025, 0.05, 0.02
    dmax = math.hypot(hxa + hxb, L + hya + hyb)
    dmin = L - hya - hyb
    assert res.value == pytest.approx(dmax - dmin, rel=1e-6)


@pytest.mark.parametrize("kind", ["box", "ellipse", "polygon", "points"])
def test_single_link_against_dense_scan(tmp_path, kind):
    regions = {
        "box": ({"box": [0.08, 0.03]}, {"box": {"hx": 0.05, "hy": 0.02, "angle_deg": 25}}),
        "ellipse": ({"ellipse": {"a": 0.1, "b": 0.03, "angle_deg": 10}}, {"ellipse": {"a": 0.05, "b": 0.02, "angle_deg": -30}}),
        "polygon": ({"polygon": [[0.1, 0], [0.02, 0.02], [0, 0.08], [-0.02, 0.02], [-0.1, 0], [0, -0.05]]},
                    {"polygon": [[0.05, 0], [0, 0.01], [-0.05, 0.02], [-0.02, -0.02]]}),
        "points": ({"points": [[0.05, 0.01], [-0.04, 0.02], [0.0, -0.03], [0.01, 0.0]]}, {"circle": 0.02}),
    }[kind]
    res = optimize(link_spec(tmp_path, *regions))
    assert res.certified
    P = res.problem
    psi = np.linspace(0, TWO_PI, 36000, endpoint=False)
    scan = float(np.min(P.evaluate_points(psi[:, None], ())))
    assert res.value <= scan * (1 + 1e-6)     # never worse than the dense scan beyond the gap
    assert res.lower_bound <= scan + 1e-12     # the bound is a bound
    assert res.value - res.lower_bound <= 1e-6 * res.value + 1e-15


def test_two_circles_every_orientation_optimal(tmp_path):
    res = optimize(link_spec(tmp_path, {"circle": 0.05}, {"circle": 0.02}))
    assert res.value == pytest.approx(2 * (0.05 + 0.02), abs=1e-12)
    assert len(res.optima) == 1
    o = res.optima[0]
    assert o["to_deg"] - o["from_deg"] == pytest.approx(360.0)


def test_single_link_linear_field_prefers_small_scale(tmp_path):
    field = {"linear": {"gradient": [0.002, 0.0], "origin": [0, 0]}}
    res = optimize(link_spec(tmp_path, {"box": [0.1, 0.025]}, {"box": [0.05, 0.02]}, field))
    assert res.certified
    xs = [p[0] for p in res.positions.values()]
    assert min(xs) == pytest.approx(0.0, abs=1e-3)  # pushed to the low-scale edge (no margin)
    grid = dense_best(res, (72, 21, 21))
    assert res.value <= grid * (1 + 1e-6)
    assert res.lower_bound <= grid


# ------------------------------------------------------------------------------------ four-bars
def fourbar_spec(tmp_path, lengths, min_angle=20.0, field=None, tol=None, name="fb"):
    g, c, k, r = lengths
    proc = {"bed": [200, 200], "tolerance": tol or {"box": [0.10, 0.025]}}
    if field:
        proc["field"] = field
    return write_spec(tmp_path, {
        "process": proc,
        "joints": {"A": {}, "B": {}, "C": {}, "D": {}},
        "links": {"ground": {"joints": ["A", "D"], "length": g}, "crank": {"joints": ["A", "B"], "length": c},
                  "coupler": {"joints": ["B", "C"], "length": k}, "rocker": {"joints": ["D", "C"], "length": r}},
        "constraints": {"min_link_angle_deg": min_angle, "bed_margin": 5, "min_joint_spacing": 8},
    }, name)


def closure_error(res):
    m = res.mech
    worst = 0.0
    for name, link in m.links.items():
        for i, j, L in m.link_pairs(name):
            d = math.dist(res.positions[i], res.positions[j])
            worst = max(worst, abs(d - L) / L)
    return worst


def test_paper_fourbar_certified_and_feasible():
    mech = load_spec(MODELS / "fourbar.yaml")
    res = optimize(mech)
    assert res.certified and res.gap <= 1e-6
    assert closure_error(res) <= 1e-9
    js = res.to_json()
    assert js["constraints"]["min_link_angle"]["value"] >= 20.0 - 1e-9
    assert all(c["satisfied"] for c in js["constraints"].values())
    # the fully folded pose the regions suggest (every link along Y) violates the minimum link angle
    P = res.problem
    folded = np.array([[math.pi / 2, 0.0]])
    for br in P.branch_sets:
        pos, ok = P.poses(folded, br)
        if ok[0]:
            assert not P.cons.feasible(pos, P.lk.link_angles(pos), True)[0]
    grid = dense_best(res, (360, 360))
    assert res.value <= grid * (1 + 1e-6) and res.lower_bound <= grid


@pytest.mark.parametrize("seed", range(4))
def test_random_fourbars_against_refined_grid(tmp_path, seed):
    rng = np.random.default_rng(seed)
    while True:
        lengths = [float(v) for v in rng.uniform(15, 60, 4)]
        s = np.sort(lengths)
        if s[3] < s[0] + s[1] + s[2] - 5:
            break
    tol = [{"box": [0.10, 0.025]}, {"ellipse": {"a": 0.08, "b": 0.03, "angle_deg": 30}}][seed % 2]
    res = optimize(fourbar_spec(tmp_path, lengths, min_angle=round(float(rng.uniform(5, 30)), 3), tol=tol))
    assert res.certified
    assert closure_error(res) <= 1e-9
    grid = dense_best(res, (180, 180))
    assert res.value <= grid * (1 + 1e-6)  # never worse than the grid beyond the certified gap
    assert res.lower_bound <= grid


def test_fourbar_linear_field_against_grid(tmp_path):
    field = {"linear": {"gradient": [0.002, 0.0], "origin": [0, 0]}}
    res = optimize(fourbar_spec(tmp_path, (50, 20, 55, 40), field=field), gap=1e-5)
    assert res.certified
    assert closure_error(res) <= 1e-9
    grid = dense_best(res, (48, 48, 12, 12))
    assert res.value <= grid * (1 + 1e-5) and res.lower_bound <= grid


def test_unmeetable_constraint_is_named(tmp_path):
    with pytest.raises(InfeasibleError, match="min_joint_spacing"):
        mech = fourbar_spec(tmp_path, (50, 20, 55, 40), min_angle=0.0)
        raw = dict(mech.raw)
        raw["constraints"] = {"min_joint_spacing": 60}
        mech = write_spec(tmp_path, {k: v for k, v in raw.items() if k not in ("name", "units")}, "inf")
        optimize(mech)


@pytest.mark.parametrize("branch", ["open", "crossed"])
def test_required_branch_is_honoured(tmp_path, branch):
    raw = yaml.safe_load((MODELS / "fourbar.yaml").read_text())
    raw["branch"] = branch
    raw.pop("fabrication")
    p = tmp_path / "b.yaml"
    p.write_text(yaml.safe_dump(raw))
    res = optimize(load_spec(p))
    js = res.to_json()
    assert js["pose"]["branch"] == branch
    assert js["pose"]["branches"]["C"]["name"] == branch
    assert len(res.problem.branch_sets) == 1
    free = optimize(load_spec(MODELS / "fourbar.yaml"))
    assert res.value >= free.lower_bound  # restricting the branch cannot beat the global bound


def test_six_bars_and_five_bar_certified():
    for name in ("watt", "stephenson", "fivebar"):
        res = optimize(load_spec(MODELS / f"{name}.yaml"))
        assert res.certified and res.gap <= 1e-6, name
        assert closure_error(res) <= 1e-9
        js = res.to_json()
        assert all(c["satisfied"] for c in js["constraints"].values())
        assert set(js["pose"]["branches"]) == {d.joint for d in res.problem.lk.dyads}


@pytest.mark.parametrize("model", ["watt", "fivebar"])
def test_mechanisms_against_grid(model):
    res = optimize(load_spec(MODELS / f"{model}.yaml"))
    n = (120, 120) if res.problem.D == 2 else (48, 48, 48)
    grid = dense_best(res, n)
    assert res.value <= grid * (1 + 1e-6) and res.lower_bound <= grid


def test_links_sharing_a_layer_do_not_cross_in_the_pose(tmp_path):
    raw = yaml.safe_load((MODELS / "fourbar.yaml").read_text())
    raw["fabrication"]["layers"] = {"ground": 0, "coupler": 0, "crank": 1, "rocker": 1}
    p = tmp_path / "layers.yaml"
    p.write_text(yaml.safe_dump(raw))
    mech = load_spec(p)
    pairs = same_layer_pairs(mech)  # the fabrication's data, passed in as pipeline optimize/build do
    assert {frozenset((a, b)) for a, b, *_ in pairs} == {frozenset(("ground", "coupler")), frozenset(("crank", "rocker"))}
    res = optimize(mech, same_layer=pairs)
    js = res.to_json()
    c = js["constraints"]["layer_non_crossing"]
    assert c["satisfied"] and c["value"] >= 0
    assert res.certified
    free = optimize(load_spec(MODELS / "fourbar.yaml"))
    # the free optimum puts ground and coupler within clearance of each other (so the rule matters)
    ev = res.problem.cons.evaluate(np.array([[free.positions[j] for j in res.problem.joints]]),
                                   res.problem.lk.link_angles(np.array([[free.positions[j] for j in res.problem.joints]])), True)
    assert not ev["layer_non_crossing"][3][0]
    assert res.value >= free.lower_bound


@pytest.mark.parametrize("seed", range(3))
def test_random_watt_sixbars_against_grid(tmp_path, seed):
    """Perturbed Watt II six-bars (ternary ground and rocker) with random angle limits."""
    rng = np.random.default_rng(100 + seed)
    raw = yaml.safe_load((MODELS / "watt.yaml").read_text())
    raw.pop("fabrication")
    raw.pop("motion")
    for name, link in raw["links"].items():
        if "length" in link:
            link["length"] = round(float(link["length"] * rng.uniform(0.93, 1.07)), 3)
        else:
            link["shape"] = {j: [round(float(v * rng.uniform(0.95, 1.05)), 3) for v in xy] for j, xy in link["shape"].items()}
    raw["constraints"]["min_link_angle_deg"] = round(float(rng.uniform(5, 20)), 2)
    p = tmp_path / f"w{seed}.yaml"
    p.write_text(yaml.safe_dump(raw))
    res = optimize(load_spec(p))
    assert res.certified
    assert closure_error(res) <= 1e-9
    grid = dense_best(res, (120, 120))
    assert res.value <= grid * (1 + 1e-6) and res.lower_bound <= grid


@pytest.mark.parametrize("seed", [1, 2])
def test_the_lower_bound_never_falls_during_a_search(tmp_path, seed):
    """A part of a split box keeps its parent's bound where its own comes out lower (both are valid on
    it): the lower bound the search reports after each round never falls. Random four-bars 1 and 2,
    whose parts' own bounds fall below their parents' (without the inheritance the reported bound drops
    in some rounds)."""
    from pipeline.bench import random_spec

    mech = write_spec(tmp_path, random_spec("fourbar", seed))
    rec = []
    res = optimize(mech, workers=1, time_limit=None, progress=lambda ub, lb, n: rec.append((ub, lb)))
    assert res.certified and len(rec) >= 8
    ub, lb = np.array(rec).T
    falls = (np.diff(lb) < 0) & (lb[1:] < ub[1:])  # (a better incumbent below the bound ends the search)
    assert not falls.any(), np.flatnonzero(falls)


def test_split_boxes_tile_each_box_along_its_costliest_axes():
    """search.split_boxes: the 2^k parts of each box tile it (inside it, pairwise disjoint, volumes
    summing to its own), and each bisection takes the axis of largest score, that score halved after:
    a box whose first axis costs more than twice the second is cut in four slabs across the first,
    one with equal scores into quarters across both."""
    from pipeline.optimizer.search import split_boxes

    rng = np.random.default_rng(3)
    lo = rng.uniform(-1, 1, (40, 3))
    hi = lo + rng.uniform(0.1, 2, (40, 3))
    score = rng.uniform(0, 1, (40, 3))
    for k in (1, 2, 3, 4):
        plo, phi, parent = split_boxes(lo, hi, score, k)
        assert len(plo) == len(lo) * 2 ** k
        vol = np.prod(phi - plo, axis=1)
        assert np.allclose(np.bincount(parent, vol), np.prod(hi - lo, axis=1), rtol=1e-12)
        assert np.all(plo >= lo[parent]) and np.all(phi <= hi[parent])
        for b in range(len(lo)):
            r = np.flatnonzero(parent == b)
            ov = np.minimum(phi[r, None], phi[None, r]) - np.maximum(plo[r, None], plo[None, r])
            inter = np.prod(np.clip(ov, 0, None), axis=2)
            assert np.allclose(inter[~np.eye(len(r), dtype=bool)], 0.0)
    one = np.array([[0.0, 0.0]]), np.array([[1.0, 1.0]])
    plo, phi, _ = split_boxes(*one, np.array([[4.5, 1.0]]), 2)
    assert sorted(plo[:, 0]) == [0.0, 0.25, 0.5, 0.75] and np.all(phi[:, 1] == 1.0)
    plo, phi, _ = split_boxes(*one, np.array([[1.0, 1.0]]), 2)
    assert sorted(map(tuple, plo)) == [(0.0, 0.0), (0.0, 0.5), (0.5, 0.0), (0.5, 0.5)]


def test_rounds_split_few_boxes_more_ways():
    """search._levels: a round of n selected boxes splits each in 2^k parts, the most that keep it
    within ROUND_PARTS * batch boxes (at least 2 parts, at most 2^MAX_LEVELS)."""
    from pipeline.optimizer.search import MAX_LEVELS, ROUND_PARTS, _levels

    batch = 512
    for n in range(1, batch + 1):
        k = _levels(n, batch)
        assert 1 <= k <= MAX_LEVELS
        assert k == 1 or n * 2 ** k <= ROUND_PARTS * batch
        assert k == MAX_LEVELS or n * 2 ** (k + 1) > ROUND_PARTS * batch
    assert _levels(batch, batch) == 2 and _levels(1, batch) == MAX_LEVELS


def test_workers_do_not_change_the_search(tmp_path, monkeypatch):
    """The search's rounds evaluated by two forked workers (rounds of 256 boxes or more, _Pool) give
    the very boxes, bounds and optimum of one process: a field four-bar to a box limit."""
    from pipeline.bench import random_spec
    import pipeline.optimizer.search as S

    mech = write_spec(tmp_path, random_spec("fourbar_field", 23))
    pooled = []
    ev = S._Pool.eval

    def spy(self, P, LO, HI, BR, cut=math.inf):
        pooled.append(self.pool is not None or (self.n > 1 and len(LO) >= self.min_boxes))
        return ev(self, P, LO, HI, BR, cut)

    monkeypatch.setattr(S._Pool, "eval", spy)
    one = optimize(mech, workers=1, time_limit=None, max_boxes=12_000)
    assert not any(pooled)
    two = optimize(mech, workers=2, time_limit=None, max_boxes=12_000)
    assert sum(pooled) >= 5
    assert (one.boxes, one.value, one.lower_bound) == (two.boxes, two.value, two.lower_bound)
    assert np.array_equal(one.q, two.q)


def test_a_search_without_a_time_limit_does_not_depend_on_the_round_times(tmp_path, monkeypatch):
    """Only a search with a time limit halves its batch after a slow round (ROUND_SECONDS): without one,
    the boxes visited and the figures at a box limit are the same however long each round takes (a
    loaded machine must not change a search). Every round counts as slow here, against none."""
    from pipeline.bench import random_spec
    import pipeline.optimizer.search as S

    mech = write_spec(tmp_path, random_spec("fourbar", 11))
    monkeypatch.setattr(S, "ROUND_SECONDS", math.inf)
    calm = optimize(mech, workers=1, time_limit=None, max_boxes=4_000)
    monkeypatch.setattr(S, "ROUND_SECONDS", 0.0)
    slow = optimize(mech, workers=1, time_limit=None, max_boxes=4_000)
    assert (calm.boxes, calm.value, calm.lower_bound) == (slow.boxes, slow.value, slow.lower_bound)
    assert np.array_equal(calm.q, slow.q)
    # with a limit, the slow rounds do halve the batch: the same box limit is reached in other boxes
    limited = optimize(mech, workers=1, time_limit=3600.0, max_boxes=4_000)
    assert (limited.boxes, limited.lower_bound) != (calm.boxes, calm.lower_bound)


class _AxisGains:
    """A stand-in for the search's pool: a box's bound rises by gains[a] per unit of axis a's width removed
    (so a bisection along a gains gains[a] * width / 2)."""

    def __init__(self, gains):
        self.gains = np.asarray(gains, float)

    def eval(self, P, LO, HI, BR, cut=math.inf):
        lb = -((HI - LO) * self.gains).sum(1)
        return lb, np.full(len(LO), np.inf), np.zeros(LO.shape)


def test_calibration_rescales_each_axis_by_its_measured_gain_over_its_score():
    """search._calibrate: with equal scores, the multipliers are the axes' gains relative to the best
    (floored at 1e-3 of it); with scores that already match the gains, all 1; gains capped at the
    pruning level; no gain at all keeps the previous multipliers."""
    from pipeline.optimizer.search import _calibrate

    n = 6
    lo, hi = np.zeros((n, 3)), np.ones((n, 3))
    lb = -np.full(n, 1.0 + 10.0 + 0.0)
    br = np.zeros(n, int)
    calib0 = np.array([0.5, 0.5, 0.5])
    m, used = _calibrate(None, _AxisGains([1.0, 10.0, 0.0]), lo, hi, br, lb, np.ones((n, 3)), math.inf, calib0)
    np.testing.assert_allclose(m, [0.1, 1.0, 1e-3])
    assert used == 2 * 3 * n
    m, _ = _calibrate(None, _AxisGains([1.0, 10.0, 4.0]), lo, hi, br, -np.full(n, 15.0),
                      np.tile([1.0, 10.0, 4.0], (n, 1)), math.inf, calib0)
    np.testing.assert_allclose(m, [1.0, 1.0, 1.0])
    # a cut just above the box's bound: every axis' half reaches it, the gains are equal (capped)
    m, _ = _calibrate(None, _AxisGains([1.0, 10.0, 4.0]), lo, hi, br, -np.full(n, 15.0), np.ones((n, 3)),
                      -14.9, calib0)
    np.testing.assert_allclose(m, [1.0, 1.0, 1.0])
    m, _ = _calibrate(None, _AxisGains([0.0, 0.0, 0.0]), lo, hi, br, -np.zeros(n), np.ones((n, 3)), math.inf, calib0)
    np.testing.assert_array_equal(m, calib0)


class _OneHalf:
    """A stand-in pool: a bisection along axis 0 raises the bound of its upper half from -1 to 0 and leaves
    the lower half's at -1 (the box's own); one along axis 1 raises both halves to -0.7."""

    def eval(self, P, LO, HI, BR, cut=math.inf):
        w = HI - LO
        lb = np.where(w[:, 0] < 1.0, np.where(LO[:, 0] >= 0.5, 0.0, -1.0), np.where(w[:, 1] < 1.0, -0.7, -1.0))
        return lb, np.full(len(LO), np.inf), np.zeros(LO.shape)


def test_calibration_counts_a_split_that_prunes_one_half():
    """search._calibrate rates an axis by the mean of its two halves' rises (PROBE_MIX): a split that
    lifts one half by 1 and leaves the other where the box was gains 0.5, above a split that lifts both
    by 0.3, where the smaller half alone rated it 0 (then the floor multiplier: the axis was never split
    again, and random field four-bar 13 stalled)."""
    from pipeline.optimizer.search import PROBE_MIX, _calibrate

    n = 4
    m, _ = _calibrate(None, _OneHalf(), np.zeros((n, 2)), np.ones((n, 2)), np.zeros(n, int), -np.ones(n),
                      np.ones((n, 2)), math.inf, np.ones(2))
    gains = np.array([PROBE_MIX * 1.0, 0.3])
    np.testing.assert_allclose(m, gains / gains.max())
    assert m[0] == 1.0  # the one-half split is the better one


def test_calibrated_splits_certify_a_grid_field_fourbar_in_far_fewer_boxes(tmp_path):
    """Random field four-bar 5 (grid, weighted): its static split scores rated the offset's axes far above
    the input, whose splits gained most; with the calibrated scores (PROBE_EVERY) the search certifies
    within 40,000 boxes, where it needed 102,460 before."""
    from pipeline.bench import random_spec

    res = optimize(write_spec(tmp_path, random_spec("fourbar_field", 5)), workers=1, time_limit=None,
                   max_boxes=40_000)
    assert res.certified, (res.gap, res.boxes)
