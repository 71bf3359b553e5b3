"""The fan of witnesses in the second-order bound (pipeline/optimizer/second_order.py): side witnesses
taken at other angles of a pair's range raise its constant, exactly (the minimum over the range of the
best minorant) and never above the variability."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from pipeline.bench import random_spec
from pipeline.kinematics import Linkage
from pipeline.optimizer import second_order as so
from pipeline.optimizer.problem import Problem
from pipeline.optimizer.search import parametrization
from pipeline.spec import load_spec


def test_fan_gain_is_the_exact_minimum_of_the_best_minorant():
    """_fan_gain's constant F' = min over x in [dlo, dhi] of max_k q_k(x) - S0 x, against a dense scan of
    x: never above the scan's minimum (a valid constant) and within the scan's resolution of it (exact:
    the candidates are the range's ends and the lines' crossings); an invalid side witness (value -inf)
    is ignored; with no side witness the gain is 0."""
    rng = np.random.default_rng(3)
    n = 400
    dlo = -rng.uniform(0.0, 0.5, n)
    dhi = rng.uniform(0.0, 0.5, n)
    F0, S0, K = rng.uniform(0, 1, n), rng.normal(0, 0.3, n), rng.uniform(0.01, 2.0, n)
    sides = []
    for f in so.FAN:
        dl = dlo + f * (dhi - dlo)
        F = F0 + S0 * dl + rng.normal(0, 0.02, n)  # near the centre's minorant, above or below it
        S = S0 + rng.normal(0, 0.3, n)
        pen = rng.uniform(0, 0.01, n)
        sides.append((dl, F, S, pen))
    bad = np.zeros(n, bool)
    bad[::7] = True
    sides[1] = (sides[1][0], np.where(bad, -np.inf, sides[1][1]), sides[1][2], sides[1][3])
    gain = so._fan_gain(F0, S0, K, dlo, dhi, sides)
    x = dlo[:, None] + np.linspace(0, 1, 20001) * (dhi - dlo)[:, None]
    q = [F0[:, None] + S0[:, None] * x - 0.5 * K[:, None] * x ** 2]
    for k, (dl, F, S, pen) in enumerate(sides):
        qk = F[:, None] - pen[:, None] + S[:, None] * (x - dl[:, None]) - 0.5 * K[:, None] * (x - dl[:, None]) ** 2
        q.append(np.where(bad[:, None], -np.inf, qk) if k == 1 else qk)
    brute = (np.max(q, axis=0) - S0[:, None] * x).min(1)
    base = F0 - 0.5 * K * np.maximum(dhi, -dlo) ** 2
    assert np.all(base + gain <= brute + 1e-12)
    # the scan's minimum is above the true one by at most its step times the function's slope
    # (each piece q_k(x) - S0 x has slope S_k - K (x - delta_k) - S0, the centre's -K x)
    reach = np.maximum(dhi, -dlo)
    slope = np.maximum(K * reach, np.abs(S0) + np.max([np.abs(S) + K * (reach + np.abs(dl))
                                                       for dl, _, S, _ in sides], axis=0))
    assert np.all(base + gain >= brute - slope * (dhi - dlo) / 20000 - 1e-12)
    assert np.all(gain >= 0) and (gain > 1e-3).mean() > 0.5
    assert np.all(np.abs(so._fan_gain(F0, S0, K, dlo, dhi, [])) <= 1e-15)


def _problem(tmp_path, family, seed):
    p = tmp_path / f"{family}{seed}.yaml"
    p.write_text(yaml.safe_dump(random_spec(family, seed), sort_keys=False))
    mech = load_spec(p)
    return Problem(mech, parametrization(mech, Linkage))


@pytest.mark.parametrize("family,seed", [("fourbar", 9), ("fourbar", 2), ("fourbar_field", 1),
                                         ("fourbar_field", 2)])
def test_fan_raises_the_bound_and_stays_below_sampled_values(tmp_path, monkeypatch, family, seed):
    """On random boxes the bound with the fan is never below the bound without it, higher on most wide
    boxes, and never above the objective sampled at the box's feasible poses (uniform and field
    four-bars, the field's scale terms included)."""
    P = _problem(tmp_path, family, seed)
    rng = np.random.default_rng(seed)
    raised = checked = total = 0
    for br in P.branch_sets:
        c = rng.uniform(P.dlo, P.dhi, (60, P.D))
        w = (P.dhi - P.dlo) * 10.0 ** rng.uniform(-2.5, -1.0, (60, P.D))
        lo, hi = np.maximum(c - w / 2, P.dlo), np.minimum(c + w / 2, P.dhi)
        with_fan, bad, _, _ = P.evaluate_boxes(lo, hi, br)
        monkeypatch.setattr(so, "FAN", ())
        without, _, _, _ = P.evaluate_boxes(lo, hi, br)
        monkeypatch.undo()
        fin = np.isfinite(without) & ~bad
        assert np.all(with_fan[fin] >= without[fin] - 1e-12)
        raised += int(np.sum(with_fan[fin] > without[fin] + 1e-9))
        total += int(fin.sum())
        for k in np.flatnonzero(fin):
            q = rng.uniform(lo[k], hi[k], (600, P.D))
            v = P.evaluate_points(q, br, internal=True)
            if np.isfinite(v).any():
                checked += 1
                assert with_fan[k] <= v.min(), (lo[k], hi[k], with_fan[k], v.min())
    assert checked >= 20 and raised > 0.5 * total, (checked, raised, total)
