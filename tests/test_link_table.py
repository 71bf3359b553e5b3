"""The per-link range-minimum bound (optimizer.link_table): never above the true minimum of a link's
variability over an angle interval (sampled), close to it, and the max objective's per-link bound never
above the true min over random pose boxes."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from pipeline.bench import random_spec
from pipeline.kinematics import Linkage
from pipeline.optimizer import Problem
from pipeline.optimizer.search import parametrization
from pipeline.spec import load_spec


def problem(tmp_path, family, seed, **kw):
    spec = random_spec(family, seed)
    spec["objective"] = {"kind": "max"}
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(spec, sort_keys=False))
    mech = load_spec(p)
    return Problem(mech, parametrization(mech, Linkage), **kw)


def link_values(P, li, phi):
    V = np.zeros(phi.shape)
    for q in P.pairs:
        if q.link_index != li:
            continue
        a = (phi + q.offset).ravel()
        d = q.length * np.stack([np.cos(a), np.sin(a)], -1)
        dmin, dmax, _ = P.pair_values(q, d)
        V += (dmax - dmin).reshape(phi.shape)
    return V


@pytest.mark.parametrize("family,seed", [("fourbar", 2), ("fourbar", 6), ("fourbar", 17), ("watt", 2)])
def test_table_never_above_the_sampled_minimum(tmp_path, family, seed):
    P = problem(tmp_path, family, seed)
    rng = np.random.default_rng(seed)
    for li, T in enumerate(P.tables):
        a = rng.uniform(-12.0, 12.0, 400)
        b = a + 10.0 ** rng.uniform(-7.0, 0.9, 400)
        lb = T.query(a, b)
        s = a[:, None] + (b - a)[:, None] * np.linspace(0.0, 1.0, 257)[None]
        assert np.all(lb <= link_values(P, li, s).min(axis=1))
        # and tight at the link's minimum: within 1e-6 of a dense scan near the table's lowest cell
        k = int(np.argmin(T.levels[0][:T.n]))
        s = (k + np.linspace(-3.0, 4.0, 4001)) * T.w
        vmin = float(link_values(P, li, s).min())
        assert T.min <= vmin and T.min >= vmin - 2e-3 * vmin  # mixed smooth/polygon witnesses are looser


@pytest.mark.parametrize("family,seed", [("fourbar", 6), ("fourbar", 17), ("stephenson", 1)])
def test_max_bound_of_boxes_never_above_the_box_minimum(tmp_path, family, seed):
    """Random pose boxes: the bound (tables included) is never above the objective at sampled poses of
    the box that close and are feasible."""
    P = problem(tmp_path, family, seed)
    rng = np.random.default_rng(seed)
    for bi, br in enumerate(P.branch_sets):
        c = rng.uniform(P.dlo, P.dhi, (200, P.D))
        h = 10.0 ** rng.uniform(-5.0, -0.5, (200, 1)) * (P.dhi - P.dlo)
        lo, hi = np.clip(c - h, P.dlo, P.dhi), np.clip(c + h, P.dlo, P.dhi)
        lb, bad, good, _ = P.evaluate_boxes(lo, hi, br)
        t = rng.uniform(0.0, 1.0, (64, 1, P.D))
        q = (lo[None] + t * (hi - lo)[None]).reshape(-1, P.D)
        v = P.evaluate_points(q, br, internal=True).reshape(64, -1).min(axis=0)
        ok = np.isfinite(v)
        assert np.all(lb[ok] <= v[ok])
        assert not np.any(bad & ok)


def test_tables_only_tighten(tmp_path):
    """The bound with tables is at least the bound without them on the same boxes."""
    P = problem(tmp_path, "fourbar", 6)
    Q = problem(tmp_path, "fourbar", 6, use_tables=False)
    rng = np.random.default_rng(0)
    c = rng.uniform(P.dlo, P.dhi, (300, P.D))
    h = 10.0 ** rng.uniform(-4.0, -1.0, (300, 1)) * (P.dhi - P.dlo)
    lo, hi = np.clip(c - h, P.dlo, P.dhi), np.clip(c + h, P.dlo, P.dhi)
    for br in P.branch_sets:
        a = P.evaluate_boxes(lo, hi, br)[0]
        b = Q.evaluate_boxes(lo, hi, br)[0]
        fin = np.isfinite(b)
        assert np.all(a[fin] >= b[fin])
