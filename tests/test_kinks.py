"""D_max kinks in the second-order bound (pipeline/optimizer/kinks.py: the runner-up witness mixed in)
and the field's first-order bound over pieces of the direction interval (Problem._subdivided with
Problem.scaled_lip): never above sampled objective values, for every runner-up weight; second order at
a kink where the one-witness bound is first order."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

import pipeline.optimizer.second_order as SO
from pipeline.bench import random_spec
from pipeline.kinematics import Linkage
from pipeline.optimizer import kinks
from pipeline.optimizer.problem import Problem
from pipeline.optimizer.search import parametrization
from pipeline.spec import load_spec
from test_field_order import _random_box, boxes_checked
from test_kinematics import _toggles


def _problem(tmp_path, family, seed):
    p = tmp_path / f"{family}{seed}.yaml"
    p.write_text(yaml.safe_dump(random_spec(family, seed), sort_keys=False))
    mech = load_spec(p)
    return Problem(mech, parametrization(mech, Linkage))


def _second_order(P, lo, hi, br, linear_scales):
    fr = P.box_frame(lo, hi, br)
    sc = None if P.uniform else P.box_scales(fr)
    return P._second_order(lo, hi, br, fr["ang_lo"], fr["ang_hi"], fr["status"], sc,
                           linear_scales=linear_scales), fr


@pytest.mark.parametrize("family,seed", [("fourbar", 7), ("fourbar_field", 1), ("fourbar_field", 2),
                                         ("fourbar_field", 7)])
def test_every_runner_up_weight_gives_a_bound_below_sampled_values(tmp_path, family, seed, monkeypatch):
    """Every pair's runner-up weight mu drawn at random in [0, 1] (not searched), every box treated as
    tied: the second-order bound (one-witness and field-linear variants) is never above the objective
    sampled at the box's feasible poses."""
    P = _problem(tmp_path, family, seed)
    rng = np.random.default_rng(seed)

    def random_mix(bound, D, W, lam, lb, tie, iters=0):
        D["mu"][:] = rng.uniform(0, 1, D["mu"].shape)
        return bound(W, lam=lam)
    monkeypatch.setattr(kinks, "tie_mask", lambda dval, dslope, dmax, K: np.ones(len(dval), bool))
    monkeypatch.setattr(SO, "_mix_ties", random_mix)
    checked = 0
    for br in P.branch_sets:
        for _ in range(60):
            lo, hi = _random_box(P, rng, -4, -1)
            q = rng.uniform(lo, hi, (1500, P.D))
            q[:16] = [[lo[k] if (m >> k) & 1 else hi[k] for k in range(P.D)] for m in range(16)]
            v = P.evaluate_points(q, br, internal=True)
            if not np.isfinite(v).any():
                continue
            for ls in ((False, True) if not P.uniform else (False,)):
                lb, _ = _second_order(P, lo[None], hi[None], br, ls)
                if np.isfinite(lb[0]):
                    checked += 1
                    assert lb[0] <= v.min(), (lo, hi, ls, lb[0], v.min())
    assert checked >= 10


@pytest.mark.parametrize("family,seed", [("fourbar", 7), ("fourbar_field", 7)])
def test_the_mixture_only_raises_the_bound(tmp_path, family, seed, monkeypatch):
    """The searched runner-up weights never lower the second-order bound of the one-witness bound
    (mu = 0 is one of the weights) and raise it on some boxes."""
    P = _problem(tmp_path, family, seed)
    rng = np.random.default_rng(1)
    n = 1500
    c = rng.uniform(P.dlo, P.dhi, (n, P.D))
    w = (P.dhi - P.dlo) / 2.0 ** rng.integers(5, 13, (n, 1))
    lo, hi = c - w / 2, c + w / 2
    br = P.branch_sets[0]
    # the bed margin's term comes after the mixture (coordinate ascent from either start): held out of
    # both, so that the comparison is the mixture's alone
    monkeypatch.setattr(SO, "_bed_lagrangian", lambda P_, bound, D, W, lam, lb, *a, **k: lb)
    with_mix, _ = _second_order(P, lo, hi, br, not P.uniform)
    monkeypatch.setattr(SO, "_runner_up", lambda *a, **k: None)
    without, _ = _second_order(P, lo, hi, br, not P.uniform)
    f = np.isfinite(without)
    assert f.sum() > 100
    assert np.all(with_mix[f] >= without[f])
    assert np.sum(with_mix[f] > without[f] + 1e-12) >= 5


def test_second_order_at_a_kink_of_a_single_link(tmp_path):
    """A link between two box regions: its variability is smallest with the link on a machine axis,
    where D_max has a kink (two vertex pairs tie). Around that direction the one-witness bound loses
    linearly in the box width; with the runner-up mixed in, with its square."""
    p = tmp_path / "link.yaml"
    p.write_text(yaml.safe_dump({
        "name": "l", "units": "mm", "process": {"bed": [200, 200], "tolerance": {"box": [0.05, 0.02]}},
        "joints": {"A": {}, "B": {"tolerance": {"box": [0.03, 0.01]}}},
        "links": {"bar": {"joints": ["A", "B"], "length": 50}}}, sort_keys=False))
    mech = load_spec(p)
    P = Problem(mech, parametrization(mech, Linkage))
    br = P.branch_sets[0]
    phi = np.linspace(0, 2 * np.pi, 20001)
    v = P.evaluate_points(phi[:, None], br, internal=True)
    q = round(phi[int(np.argmin(v))] / (np.pi / 2)) * (np.pi / 2)  # on a machine axis: the kink
    vq = float(P.evaluate_points(np.array([[q]]), br, internal=True)[0])

    def loss(h, mix=True):
        lo, hi = np.array([[q - h]]), np.array([[q + h]])
        if mix:
            lb, _ = _second_order(P, lo, hi, br, False)
        else:
            orig = SO._runner_up
            SO._runner_up = lambda *a, **k: None
            try:
                lb, _ = _second_order(P, lo, hi, br, False)
            finally:
                SO._runner_up = orig
        return vq - lb[0]
    a, b = loss(1e-3), loss(1e-4)
    assert 0 <= b < 0.03 * a, (a, b)  # second order: 1/100 for a tenth of the width
    a0, b0 = loss(1e-3, False), loss(1e-4, False)
    assert b0 > 0.05 * a0  # the one-witness bound: first order
    assert a < 0.1 * a0


@pytest.mark.parametrize("seed", [1, 2, 6, 9])  # radial, grid, linear (offset searched), linear (eliminated)
def test_field_box_bound_never_above_sampled_values(tmp_path, seed):
    """evaluate_boxes' bound under a field (the first-order bound over FIELD_PIECES pieces of each pair's
    direction interval with the scaled Lipschitz constant, and the second-order bounds) is never above
    the objective sampled at the box's feasible poses."""
    P = _problem(tmp_path, "fourbar_field", seed)
    assert boxes_checked(P, np.random.default_rng(seed), 80, -3.5, -0.5) >= 10


@pytest.mark.parametrize("seed", [1, 2])
def test_scaled_lipschitz_pieces_never_above_sampled_values(tmp_path, seed):
    """Problem.scaled_lip (from the scales at hand, not the bed's largest) never exceeds the pair's
    bed-wide constant, and the pieces bound with it, reusing the middle piece's value, stays below the
    pair's variability sampled over the interval at the same scales."""
    P = _problem(tmp_path, "fourbar_field", seed)
    rng = np.random.default_rng(seed)
    n = 60
    smin, smax = P.field.scale_range(np.zeros((1, 2)), np.array([P.bed]))
    for pr in P.pairs:
        a_lo = rng.uniform(0, 2 * np.pi, n)
        a_hi = a_lo + 10.0 ** rng.uniform(-4, 0.3, n)
        si, sj = (rng.uniform(smin[0], smax[0], (n, 2)) for _ in range(2))
        lip = P.scaled_lip(pr, si, sj)
        assert np.all(lip <= pr.lip)
        c = 0.5 * (a_lo + a_hi)
        dmin, dmax, err = P.pair_values(pr, pr.length * np.stack([np.cos(c), np.sin(c)], -1), si, sj)
        lb = P._subdivided(pr, a_lo, a_hi, si, sj, 3, lip, dmax - dmin - 2 * err)
        np.testing.assert_allclose(lb, P._subdivided(pr, a_lo, a_hi, si, sj, 3, lip), rtol=0, atol=1e-12)
        t = np.linspace(0, 1, 401)
        ang = (a_lo[:, None] + t * (a_hi - a_lo)[:, None]).ravel()
        d = pr.length * np.stack([np.cos(ang), np.sin(ang)], -1)
        rep = (lambda s: np.repeat(s, len(t), axis=0))
        dmin, dmax, _ = P.pair_values(pr, d, rep(si), rep(sj))
        v = (dmax - dmin).reshape(n, len(t)).min(axis=1)
        assert np.all(lb <= v), (pr.link, np.max(lb - v))


@pytest.mark.parametrize("family,seed", [("fourbar", 11), ("fourbar", 13), ("stephenson", 6), ("fourbar_field", 13)])
def test_toggle_boxes_bound_below_sampled_values(tmp_path, family, seed):
    """Boxes that hold a toggle (some configuration does not close, status 2): the second-order bound
    with the links' angle changes from their intervals is finite on some of them, also where the box's
    centre does not close (expanded about the intervals' midpoints then), and, like evaluate_boxes'
    bound, never above the objective sampled at the box's closing feasible poses. The boxes straddle
    the inputs' closing limits, found on a fine scan of each branch set."""
    P = _problem(tmp_path, family, seed)
    rng = np.random.default_rng(seed)
    th = np.linspace(0, 2 * np.pi, 20001)
    finite = checked = open_centre = 0
    for br in P.branch_sets:
        ok = np.asarray(P.lk.solve(th[:, None], np.asarray(br, int)).ok, bool)
        edges = th[np.flatnonzero(ok[1:] != ok[:-1])]
        for e in np.repeat(edges, 30 if P.D > 2 else 12):  # with the offset most boxes miss the bed
            w = (P.dhi - P.dlo) * 10.0 ** rng.uniform(-5, -2, P.D)
            c = rng.uniform(P.dlo, P.dhi)
            c[1] = e + rng.uniform(-0.3, 0.3) * w[1]
            lo, hi = np.maximum(c - w / 2, P.dlo), np.minimum(c + w / 2, P.dhi)
            q = rng.uniform(lo, hi, (1500, P.D))  # drawn first: which boxes are drawn depends on no bound
            lb2, fr = _second_order(P, lo[None], hi[None], br, False)
            if fr["status"][0] != 2:
                continue
            v = P.evaluate_points(q, br, internal=True)
            lb = P.evaluate_boxes(lo[None], hi[None], br)[0][0]
            if np.isfinite(v).any():
                checked += 1
                finite += bool(np.isfinite(lb2[0]))
                open_centre += bool(np.isfinite(lb2[0]) and not fr["cok"][0])
                assert lb2[0] <= v.min() and lb <= v.min(), (lo, hi, lb2[0], lb, v.min())
    assert checked >= 10 and finite >= 5
    if not P.line_terms:  # where the toggle bound applies (the scales not linearised, as here)
        assert open_centre >= 3, open_centre


def test_split_axes_take_the_input_at_a_toggle(tmp_path):
    """At a toggle the links' angles spread like the square root of the input's width: a box on a fold,
    its input 1e-6 rad wide and its rotation 1e-5, is split along the input, although the static rule
    (the sensitivities times the widths) would split the rotation. An input as narrow as its rounding
    (SPLIT_RESOLUTION) is no longer split."""
    from pipeline.optimizer.problem import SPLIT_RESOLUTION, split_scores

    P = _problem(tmp_path, "stephenson", 6)
    folds = [(br, e) for br in P.branch_sets for e in _toggles(P.lk, np.asarray(br, int))]
    assert len(folds) >= 2
    rng = np.random.default_rng(0)
    checked = 0
    for br, e in folds:
        c = np.array([rng.uniform(0, np.pi), e % (2 * np.pi)])
        for wt in (1e-6, 0.5 * SPLIT_RESOLUTION * (P.dhi[1] - P.dlo[1])):
            w = np.array([1e-5, wt])
            lo, hi = c - w / 2, c + w / 2
            fr = P.box_frame(lo[None], hi[None], br)
            if fr["status"][0] == 0:
                continue
            static = int(np.argmax(w * P.sens))
            ax = int(np.argmax(split_scores(P, lo[None], hi[None], fr)[0]))
            assert static == 0
            assert ax == (1 if wt == 1e-6 else 0), (e, wt, fr["status"][0])
            assert int(np.argmax(P.evaluate_boxes(lo[None], hi[None], br, split=True)[4][0])) == ax
            checked += 1
    assert checked >= 2


def test_boxes_past_a_toggle_are_proved_to_close_nowhere(tmp_path, monkeypatch):
    """A radial-field four-bar (seed 13, its optimum next to a toggle of the input): boxes of the pose
    wholly past a toggle (0.005 to 0.05 rad of input, starting within a fifth of that past it) close
    nowhere, and the refined interval kinematics
    (problem.TOGGLE_PIECES, TOGGLE_DEPTH) prove nearly all of them surely infeasible. The plain enclosure
    leaves a share of them unknown, and those kept the search's lowest boxes alive: their bounds lay
    below the optimum."""
    import pipeline.optimizer.problem as PM

    P = _problem(tmp_path, "fourbar_field", 13)
    rng = np.random.default_rng(3)
    folds = [(br, e) for br in P.branch_sets for e in _toggles(P.lk, np.asarray(br, int))]
    assert len(folds) >= 2
    boxes = []
    for br, e in folds:
        b = np.asarray(br, int)
        side = 1.0 if not P.lk.solve(np.array([[e + 1e-4]]), b).ok[0] else -1.0  # where it stops closing
        for _ in range(30):
            w = 10 ** rng.uniform(np.log10(0.005), np.log10(0.05))
            t0 = e + side * rng.uniform(1e-4, 0.2 * w)  # just past the fold, where the plain one is weakest
            t = sorted((t0, t0 + side * w))
            c = rng.uniform(P.dlo, P.dhi)
            lo, hi = c - 0.02 * (P.dhi - P.dlo), c + 0.02 * (P.dhi - P.dlo)
            lo[1], hi[1] = t
            th = rng.uniform(t[0], t[1], (400, 1))
            assert not P.lk.solve(th, b).ok.any()
            boxes.append((br, lo, hi))

    def proved(pieces):
        monkeypatch.setattr(PM, "TOGGLE_PIECES", pieces)
        return sum(bool(P.evaluate_boxes(lo[None], hi[None], br)[1][0]) for br, lo, hi in boxes)

    refined, plain = proved(4), proved(1)
    assert refined >= 0.9 * len(boxes), (refined, len(boxes))
    assert plain <= 0.8 * len(boxes), (plain, len(boxes))
