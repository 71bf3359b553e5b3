"""Seeded random specs per family against dense grids; scale-correct certificates; proved infeasibility."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.bench import grid_best, random_spec
from pipeline.errors import InfeasibleError, SpecError
from pipeline.optimizer import ScaleError, optimize
from pipeline.spec import load_spec

MODELS = Path(__file__).resolve().parent.parent / "models"


def load(tmp_path, data, name="s"):
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return load_spec(p)


def closure_error(res):
    m = res.mech
    worst = 0.0
    for name in m.links:
        for i, j, L in m.link_pairs(name):
            worst = max(worst, abs(float(np.hypot(*np.subtract(res.positions[i], res.positions[j]))) - L) / L)
    return worst


# (family, seed, grid cells per pose variable): a few of each family, the fields covered by fourbar_field's
# cycle (seed % 3: linear, radial, grid); fourbar seed 3 has its optimum on the minimum link angle (the
# Lagrangian term of the bound), seed 4 is weighted
CASES = [("fourbar", 1, 400), ("fourbar", 3, 400), ("fourbar", 4, 400), ("fourbar_field", 0, 14),
         ("fourbar_field", 1, 14), ("fourbar_field", 2, 14), ("watt", 0, 150), ("stephenson", 1, 150),
         # slider-cranks (issue 13): box and polygon regions, sum and weighted, seed 3 with a two-joint rail,
         # seed 4 a max objective whose largest link is the rail alone (its offsets' bound decides)
         ("slider_crank", 0, 150), ("slider_crank", 1, 150), ("slider_crank", 3, 150), ("slider_crank", 7, 150),
         ("slider_crank", 4, 150)]


@pytest.mark.parametrize("family,seed,n", CASES)
def test_random_spec_never_worse_than_grid_and_bound_holds(tmp_path, family, seed, n):
    """The returned pose is never worse than the dense grid's best feasible point (beyond the gap the
    result states), and no grid point lies below the lower bound, certified or not."""
    res = optimize(load(tmp_path, random_spec(family, seed)), time_limit=20)
    assert closure_error(res) <= 1e-9
    js = res.to_json()
    assert all(c["satisfied"] for c in js["constraints"].values())
    # the objective is the spec's combination of the reported per-link variabilities
    var = {k: v["variability"] for k, v in js["links"].items()}
    o = res.mech.objective
    want = max(var.values()) if o.kind == "max" else sum(o.weights[k] * v for k, v in var.items())
    assert js["objective"]["value"] == pytest.approx(want, rel=1e-9)
    g = grid_best(res.problem, n)
    assert res.lower_bound <= g
    assert res.value <= g * (1 + max(res.gap, 1e-6))
    if res.certified:
        assert res.gap <= 1e-6
    else:
        assert res.stop != "gap reached" and res.to_json()["objective"]["certified"] is False
    if (family, seed) == ("fourbar", 3):  # the case whose optimum lies on its minimum link angle
        c = js["constraints"]["min_link_angle"]
        assert c["value"] == pytest.approx(c["limit"], abs=1e-5)
    if family == "fourbar_field":  # the cycle covers every field kind: linear, radial, grid by seed % 3
        assert ("linear", "radial", "grid")[seed % 3] in random_spec(family, seed)["process"]["field"]


def fourbar_raw():
    raw = yaml.safe_load((MODELS / "fourbar.yaml").read_text())
    raw.pop("fabrication")
    return raw


def test_tiny_weights_certify_at_their_scale(tmp_path):
    """The smallest admissible weights (1e-6 each) scale the objective exactly; the certificate keeps its
    relative gap (all weights 1e-300 used to be 'certified' with gap 0.38 through an absolute slack; such
    weights are now refused by the spec, see below)."""
    ref = optimize(load(tmp_path, fourbar_raw(), "ref"))
    raw = fourbar_raw()
    raw["objective"] = {"kind": "weighted", "weights": {k: 1e-6 for k in raw["links"]}}
    res = optimize(load(tmp_path, raw, "w"))
    assert res.certified and res.gap <= 1e-6
    assert res.value == pytest.approx(ref.value * 1e-6, rel=2e-6)
    assert res.lower_bound <= res.value and res.lower_bound >= res.value * (1 - 1e-6)
    assert res.to_json()["objective"]["value"] == pytest.approx(res.value, rel=1e-9)


@pytest.mark.parametrize("change,field", [
    (lambda r: r.update(objective={"kind": "weighted", "weights": {k: 1e-300 for k in r["links"]}}),
     "objective.weights."),
    (lambda r: r["process"].update(tolerance={"box": [1e-12, 1e-12]}), "process.tolerance"),
    (lambda r: r["process"].update(bed=[1e15, 1e15]), "process.bed"),
])
def test_scales_outside_the_admissible_ranges_are_refused_by_the_spec(tmp_path, change, field):
    raw = fourbar_raw()
    change(raw)
    with pytest.raises(SpecError) as e:
        load(tmp_path, raw)
    assert e.value.path.startswith(field) and "must be in" in str(e.value)


@pytest.mark.parametrize("change", [
    lambda r: r["process"].update(tolerance={"box": [1e-6, 1e-6]}),
    lambda r: r["process"].update(tolerance={"box": [1e-6, 1e-6]}, bed=[1e5, 1e5]),
])
def test_scales_double_precision_cannot_carry_are_refused(tmp_path, change):
    """Within the spec's ranges, a 1e-6 mm region on a 55 mm link still cannot carry a relative gap of
    1e-6 in double precision: the optimizer refuses it (ScaleError names the field) instead of
    calling a rounding-level gap certified."""
    raw = fourbar_raw()
    change(raw)
    with pytest.raises(ScaleError) as e:
        optimize(load(tmp_path, raw))
    assert e.value.path == "process.tolerance"
    assert "cannot be certified" in str(e.value) and str(e.value).startswith(str(tmp_path))


def test_infeasibility_is_proved_by_the_search(tmp_path):
    raw = fourbar_raw()
    raw["constraints"]["min_joint_spacing"] = 60
    with pytest.raises(InfeasibleError) as e:
        optimize(load(tmp_path, raw))
    assert e.value.proved is True
    assert "proved: all" in str(e.value) and "constraints.min_joint_spacing" in str(e.value)


def test_a_stop_before_the_gap_is_reported(tmp_path):
    mech = load(tmp_path, fourbar_raw())
    res = optimize(mech, max_boxes=300)
    js = res.to_json()["objective"]
    assert res.certified is False and js["certified"] is False
    assert js["stop"].startswith("box limit")
    assert js["gap"] > 1e-6 and js["lower_bound"] <= js["value"]
    # no time at all: the first chunk of the initial grid is still evaluated, so there is a pose to
    # report, and nothing more is claimed
    res = optimize(mech, time_limit=0.0)
    js = res.to_json()["objective"]
    assert res.certified is False and js["stop"].startswith("time limit") and js["lower_bound"] <= js["value"]



@pytest.mark.parametrize("seed", [0, 3])
def test_linear_field_offset_elimination_against_a_grid_over_the_offset(tmp_path, seed):
    """Under a linear field with star-shaped regions the bed offset is eliminated (pushed against the
    gradient): a dense grid over psi, theta and the offset (x, y) never beats the certified value nor
    its lower bound."""
    from pipeline.kinematics import Linkage
    from pipeline.optimizer import Problem

    res = optimize(load(tmp_path, random_spec("fourbar_field", seed)), time_limit=20)
    assert res.problem.corner and res.problem.D == 2
    full = Problem(res.mech, res.problem.lk, eliminate_offset=False)
    assert full.D == 4
    g = grid_best(full, 16)
    assert res.lower_bound <= g and res.value <= g * (1 + max(res.gap, 1e-6))
    if res.certified:
        # the eliminated search's optimum is a pose of the full problem too
        q = np.concatenate([res.q, res.to_json()["pose"]["offset"]])
        v = float(full.evaluate_points(q[None], res.branches)[0])
        assert v == pytest.approx(res.value, rel=1e-9)


@pytest.mark.parametrize("model", ["fourbar", "fivebar"])
def test_symmetries_change_nothing_but_the_work(model):
    """The half-turn and mirror reductions are exact: the reduced search and the full one agree within the
    gap and each one's lower bound holds for the other's value."""
    mech = load_spec(MODELS / f"{model}.yaml")
    red = optimize(mech)
    full = optimize(mech, symmetries=False)
    assert red.to_json()["search"]["symmetries"] == ["half-turn", "mirror"]
    assert full.to_json()["search"]["symmetries"] == []
    assert red.certified and full.certified
    assert red.lower_bound <= full.value and full.lower_bound <= red.value
    assert red.value == pytest.approx(full.value, rel=2e-6)
    assert red.boxes < full.boxes


ASYMMETRIC = {"polygon": [[0.08, 0.0], [0.01, 0.05], [-0.04, 0.02], [-0.03, -0.06]]}


def test_half_turn_when_each_link_joins_one_region(tmp_path):
    """Every joint in one region that is not centrally symmetric: each M = R (+) (-R) is, so turning the
    whole mechanism by pi changes no variability. The half-turn reduction is taken, the objective is
    invariant under it at random poses, and the reduced search agrees with the full one. With one
    joint in another asymmetric region it is not taken."""
    raw = fourbar_raw()
    raw["process"]["tolerance"] = ASYMMETRIC
    mech = load(tmp_path, raw)
    red = optimize(mech)
    full = optimize(mech, symmetries=False)
    assert red.to_json()["search"]["symmetries"] == ["half-turn"]
    P = red.problem
    rng = np.random.default_rng(3)
    q = rng.uniform(P.dlo, P.dhi, (400, P.D))
    q2 = q.copy()
    q2[:, 0] += np.pi
    for br in P.branch_sets:
        v, v2 = P.evaluate_points(q, br), P.evaluate_points(q2, br)
        fin = np.isfinite(v)
        assert fin.sum() > 50 and np.array_equal(fin, np.isfinite(v2))
        np.testing.assert_allclose(v2[fin], v[fin], rtol=1e-12)
    assert red.certified and full.certified
    assert red.lower_bound <= full.value and full.lower_bound <= red.value
    assert red.value == pytest.approx(full.value, rel=2e-6)
    raw["joints"]["C"] = {"tolerance": {"polygon": [[0.06, 0.0], [0.0, 0.04], [-0.05, -0.03]]}}
    assert optimize(load(tmp_path, raw, "c")).to_json()["search"]["symmetries"] == []


def test_no_mirror_for_asymmetric_regions(tmp_path):
    raw = fourbar_raw()
    raw["joints"]["B"] = {"tolerance": {"box": {"hx": 0.1, "hy": 0.03, "angle_deg": 20}}}
    res = optimize(load(tmp_path, raw))
    assert res.to_json()["search"]["symmetries"] == ["half-turn"]
    raw["joints"]["B"] = {"tolerance": {"points": [[0.05, 0.0], [-0.02, 0.03], [0.0, -0.04]]}}
    res = optimize(load(tmp_path, raw, "p"))
    assert res.to_json()["search"]["symmetries"] == []
