"""Link floors (pipeline.optimizer.floors): one link alone bounds a max objective under a field."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.bench import random_spec
from pipeline.optimizer import optimize, parametrization, problem_for
from pipeline.optimizer.floors import floor_problems, largest_link

from test_optimizer import write_spec


def _problem(tmp_path, family, seed):
    from pipeline.kinematics import Linkage

    mech = write_spec(tmp_path, random_spec(family, seed))
    return mech, problem_for(mech, parametrization(mech, Linkage), None, gap=1e-6)


def _feasible_poses(P, n, seed=0):
    """Random feasible poses (q, branch set) of P, with every link's variability there (K, links)."""
    rng = np.random.default_rng(seed)
    out = []
    for br in P.branch_sets:
        q = rng.uniform(P.dlo, P.dhi, (n, P.D))
        v = P.evaluate_points(q, br)
        ok = np.isfinite(v)
        pos, _ = P.poses(q[ok], br)
        out.append(P.objective_at(pos, q[ok, 0])[1])
    return np.concatenate(out)


@pytest.mark.parametrize("seed", [17, 22])
def test_a_link_floor_bounds_that_link_at_every_feasible_pose_of_the_mechanism(tmp_path, seed):
    """Each link's floor problem, searched to its certified lower bound, bounds that link's variability at
    20,000 random feasible poses of the whole mechanism (field four-bars 17, grid, and 22, radial), and for
    the link that decides the optimum it comes within the gap of the mechanism's optimum."""
    mech, P = _problem(tmp_path, "fourbar_field", seed)
    floors = floor_problems(P)
    assert list(floors) == P.links
    per_link = _feasible_poses(P, 20_000)
    assert len(per_link) > 1000
    bounds = {}
    for li, (name, Pl) in enumerate(floors.items()):
        assert Pl.m == 0 and Pl.links == [name] and Pl.margin == P.margin
        res = optimize(Pl.mech, gap=Pl.gap, workers=1, time_limit=None, margin=P.margin)
        assert res.certified
        bounds[name] = res.lower_bound
        assert np.all(per_link[:, li] >= res.lower_bound), name
    whole = optimize(mech, workers=1, time_limit=None)
    assert whole.certified
    assert max(bounds.values()) >= whole.value * (1.0 - 1e-6)  # one link alone decides these optima


def test_floors_apply_only_to_a_max_under_a_field(tmp_path):
    """No floor problems for a sum or weighted objective under a field, nor for a uniform field's max (its
    per-link tables are exact there)."""
    for family, seed in (("fourbar_field", 0), ("fourbar_field", 3), ("fourbar", 2)):
        mech, P = _problem(tmp_path, family, seed)
        assert (P.kind != "max" or P.uniform) and floor_problems(P) == {}
    mech, P = _problem(tmp_path, "fourbar_field", 6)
    assert P.kind == "max" and not P.uniform and len(floor_problems(P)) == 4


def test_the_floor_certifies_a_grid_field_minimax_decided_by_one_link(tmp_path, monkeypatch):
    """Random field four-bar 17 (grid, max): the rocker alone decides the optimum, with the other pose
    variables free around it. With the link floor the search certifies within 40,000 boxes (it needed
    144,412 without), and without floors it does not."""
    import pipeline.optimizer.search as S

    mech = write_spec(tmp_path, random_spec("fourbar_field", 17))
    res = optimize(mech, workers=1, time_limit=None, max_boxes=40_000)
    assert res.certified, (res.gap, res.boxes)
    assert largest_link(res.problem, res.q, res.branches) == "rocker"
    # the pose JSON says which floor was searched and what it proved
    (fl,) = res.to_json()["search"]["link_floors"]
    assert fl["link"] == "rocker" and fl["boxes"] > 0 and fl["stop"] in ("gap reached", "bound reached its use")
    assert res.value * (1 - 1e-6) <= fl["lower_bound"] <= res.value and res.lower_bound >= fl["lower_bound"]
    monkeypatch.setattr(S, "FLOOR_ROUNDS", math.inf)
    bare = optimize(mech, workers=1, time_limit=None, max_boxes=40_000)
    assert not bare.certified


def test_a_floor_search_is_abandoned_when_its_link_cannot_reach_the_bound(tmp_path):
    """search._floor: a floor asked to reach far above what its link can (the mechanism's bound ten times
    the link's minimum) stops after its first grid, with a valid bound below that minimum; asked for the
    link that decides the optimum, it reaches within half the gap of the optimum."""
    from pipeline.optimizer.search import _Pool, _floor

    mech, P = _problem(tmp_path, "fourbar_field", 17)
    floors = floor_problems(P)
    pool = _Pool([P, *floors.values()], 1)
    best = optimize(floors["crank"].mech, gap=1e-7, workers=1, time_limit=None, margin=P.margin).value
    f, used, why = _floor(floors["crank"], pool, 10 * best, 10 * best, 1e-6, 10**6, None, math.inf)
    assert used <= 1024 and f <= best and why == "incumbent below the floor's use"
    own = optimize(floors["rocker"].mech, gap=1e-8, workers=1, time_limit=None, margin=P.margin)
    f, used, why = _floor(floors["rocker"], pool, 0.99 * own.value, own.value, 1e-6, 10**6, None, math.inf)
    assert own.value * (1 - 0.5e-6) <= f <= own.value
