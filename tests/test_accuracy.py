"""Output-point accuracy (issue 12): exact sensitivities, a proved worst case that brute force over the
corners of the regions confirms, a reproducible Monte Carlo below it, the spec and the command."""
from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline import accuracy as A
from pipeline.errors import SpecError
from pipeline.regions import make_region
from pipeline.spec import load_spec, load_spec_data

ROOT = Path(__file__).resolve().parent.parent
FOURBAR = ROOT / "models" / "fourbar.yaml"


def _raw(name="fourbar.yaml", **acc):
    raw = yaml.safe_load((ROOT / "models" / name).read_text())
    raw["accuracy"] = acc or {"point": {"link": "coupler", "at": [27.5, 0]}}
    return raw


@pytest.fixture(scope="module")
def fourbar():
    from pipeline.optimizer import optimize

    mech = load_spec_data(_raw(), FOURBAR)
    res = optimize(mech)
    return mech, res.positions, A.model_for(mech, res.positions)


def _corners(m):
    """Every combination of box corners (2^(2J), J, 2)."""
    hs = [np.array([m.regions[j].hx, m.regions[j].hy]) for j in m.joints]
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=2 * len(hs)))).reshape(-1, len(hs), 2)
    return signs * np.array(hs)[None]


def _brute(m, e, d, theta):
    """Max exact deviation over the samples (e, d) and the angles."""
    Y0 = m.point(theta)
    best = 0.0
    for s in range(0, len(e), 64):
        best = max(best, float(np.nanmax(m.deviation(theta, e[s:s + 64], d[s:s + 64], nominal=Y0))))
    return best


def test_sensitivities_are_the_exact_derivatives(fourbar):
    _, _, m = fourbar
    th = np.radians([0.0, 47.0, 133.0, 250.0, 359.0])
    lin = m.linearize(th)
    J, O = len(m.joints), len(m.offsets)
    Y0 = m.point(th)[0]
    h = 1e-7
    for p in range(m.P):
        e, d = np.zeros((2, J, 2)), np.zeros((2, O, 2))
        tgt = e if p < 2 * J else d
        q = p if p < 2 * J else p - 2 * J
        tgt[0, q // 2, q % 2], tgt[1, q // 2, q % 2] = h, -h
        Y = m.point(th, e, d)
        central = (Y[0] - Y[1]) / (2 * h)
        assert np.abs(central - lin["Jp"][:, :, p]).max() < 1e-6 * (1 + np.abs(lin["Jp"]).max())


def test_a_built_linkage_without_errors_is_the_nominal_one(fourbar):
    mech, _, m = fourbar
    th = np.radians(np.arange(0, 360, 10.0))
    sol = m.lk.solve(th[:, None], m.br)
    B, C = sol.pos[:, m.lk.jidx["B"]], sol.pos[:, m.lk.jidx["C"]]
    assert np.abs(m.point(th)[0] - 0.5 * (B + C)).max() < 1e-12
    assert np.all(m.deviation(th) == 0)


def test_placement_worst_case_bounds_every_corner_combination_and_is_close(fourbar):
    _, _, m = fourbar
    wc = m.worst_case(use_c=False)
    th = np.radians(np.concatenate([np.arange(0, 360, 0.5), wc.theta_deg]))
    e = _corners(m)  # 256 combinations of the box corners
    brute = _brute(m, e, np.zeros((len(e), len(m.offsets), 2)), th)
    assert brute <= wc.bound_mm
    ratio = wc.bound_mm / brute  # measured 1.057 (first order 0.1767, remainder 0.0119, exact corners 0.1784)
    assert ratio < 1.10, ratio


def test_worst_case_bounds_corners_with_extreme_clearance_and_is_close(fourbar):
    _, _, m = fourbar
    wc = m.worst_case()
    th = np.radians(np.arange(0, 360, 1.0))
    lin = m.linearize(th)
    e = _corners(m)
    J = len(m.joints)
    Y0 = m.point(th)[0]
    n = len(e)
    brute = 0.0
    for t in np.radians(np.arange(0, 360, 360 / 32)):  # clearance offsets at the extreme directions of u
        U = np.broadcast_to([math.cos(t), math.sin(t)], (len(th), 2))
        _, d = m.extreme_errors(lin["Jp"], U, use_e=False)  # (K, O, 2): per angle
        # every corner combination with every angle's offsets, each solved at its own angle
        Y = m.point(np.repeat(th, n)[:, None], np.tile(e, (len(th), 1, 1)), np.repeat(d, n, 0))[:, 0]
        dv = Y - np.repeat(Y0, n, 0)
        brute = max(brute, float(np.hypot(dv[:, 0], dv[:, 1]).max()))
    assert brute <= wc.bound_mm
    ratio = wc.bound_mm / brute  # measured 1.071: 1.5367 against 1.4346 (first order 1.4115 + remainder 0.1251)
    assert ratio < 1.10, ratio
    lb, _ = m.lower_bound(wc)
    assert brute - 1e-9 <= lb <= wc.bound_mm  # the first-order maximiser's extreme errors find the corners' worst


def test_clearance_only_worst_case_bounds_its_lower_bound(fourbar):
    _, _, m = fourbar
    wc = m.worst_case(use_e=False)
    lb, _ = m.lower_bound(wc, use_e=False)
    assert lb <= wc.bound_mm < 1.08 * lb  # measured 1.048


def test_monte_carlo_is_reproducible_for_a_seed(fourbar):
    _, _, m = fourbar
    a, b = m.monte_carlo(2000, seed=7), m.monte_carlo(2000, seed=7)
    assert np.array_equal(a.per_sample, b.per_sample)
    assert not np.array_equal(a.per_sample, m.monte_carlo(2000, seed=8).per_sample)
    # chunking does not change the draw
    c = m.monte_carlo(2000, seed=7, chunk_configs=3600)
    assert np.array_equal(a.per_sample, c.per_sample)


def test_monte_carlo_max_never_exceeds_the_worst_case(fourbar):
    _, _, m = fourbar
    mc = m.monte_carlo(20_000, seed=1)
    assert mc.per_sample.max() <= m.worst_case().bound_mm
    assert mc.quantile(0.5) <= mc.quantile(0.95) <= mc.quantile(0.997) <= mc.per_sample.max()
    pl = m.monte_carlo(5000, seed=1, chunk_configs=10**6)
    assert pl.per_sample.max() > 0


def test_monte_carlo_p50_error_shrinks_as_one_over_sqrt_n(fourbar):
    _, _, m = fourbar
    sd = {}
    for n in (200, 3200):
        est = [np.median(m.monte_carlo(n, seed=s, n_angles=36).per_sample) for s in range(24)]
        sd[n] = float(np.std(est))
    ratio = sd[200] / sd[3200]  # 1/sqrt(N): 4
    assert 2.5 < ratio < 6.5, (sd, ratio)


@pytest.mark.parametrize("obj", [{"box": [0.1, 0.025]}, {"box": {"hx": 0.1, "hy": 0.02, "angle_deg": 30}},
                                 {"ellipse": {"a": 0.1, "b": 0.03, "angle_deg": 20}}, {"circle": 0.05},
                                 {"polygon": [[-0.1, -0.05], [0.1, -0.05], [0.0, 0.1], [0.0, 0.0]]}])
def test_samples_lie_in_their_region_and_fill_it(obj):
    R = make_region(obj)
    p = A.sample_region(R, 20000, np.random.default_rng(0))
    t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    U = np.stack([np.cos(t), np.sin(t)], -1)
    proj = p @ U.T
    assert np.all(proj.max(0) <= R.support(U) + 1e-12)  # inside the hull
    assert np.all(proj.max(0) >= 0.9 * R.support(U))  # and reaching its extent


def test_gripper_tip_bounds_hold():
    from pipeline.optimizer import optimize

    mech = load_spec_data(_raw("gripper.yaml", point={"link": "coupler", "at": [60, 18]}), ROOT / "models/gripper.yaml")
    res = optimize(mech)
    a = A.analyse(mech, res.positions, samples=3000, seed=0)
    assert a.mc.per_sample.max() <= a.worst.bound_mm
    assert a.lower_bound_mm <= a.worst.bound_mm < 1.2 * a.lower_bound_mm  # measured 1.112
    js = A.accuracy_json(a)
    assert set(js) >= {"point", "range_deg", "worst_case_mm", "placement_mm", "clearance_mm", "worst_at_deg",
                       "lower_bound_mm", "monte_carlo"}
    assert set(js["monte_carlo"]) >= {"samples", "seed", "p50_mm", "p95_mm", "p997_mm", "max_mm"}


@pytest.mark.parametrize("acc, field, needle", [
    ({"point": {"link": "couple", "at": [1, 0]}}, "accuracy.point.link", "unknown link 'couple'; did you mean 'coupler'?"),
    ({"point": {"link": "coupler", "at": [1, 0]}, "rang_deg": [0, 1]}, "accuracy", "unknown key 'rang_deg'"),
    ({"point": {"link": "coupler", "at": [1, ".nan"]}}, "accuracy.point.at[1]", "must be finite"),
    ({"point": {"link": "coupler", "at": [1]}}, "accuracy.point.at", "expected a list of 2 numbers"),
    ({"point": {"link": "coupler"}}, "accuracy.point.at", "required but missing"),
    ({"point": {"link": "coupler", "at": [1, 0]}, "range_deg": [10, 5]}, "accuracy.range_deg", "lo < hi"),
    ({"point": {"link": "coupler", "at": [1, 0]}, "range_deg": "all"}, "accuracy.range_deg", "expected a list of 2"),
    ({"point": "coupler"}, "accuracy.point", "expected a mapping"),
])
def test_bad_accuracy_specs_are_one_line_naming_file_and_field(tmp_path, acc, field, needle):
    text = FOURBAR.read_text() + "accuracy: " + json.dumps(acc).replace('".nan"', ".nan") + "\n"
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(SpecError) as ei:
        load_spec(f)
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith(f"{f}: {field}: "), msg
    assert needle in msg, msg


def _run(*args):
    return subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)


def test_cli_accuracy_spec_and_dir(tmp_path):
    f = tmp_path / "fourbar.yaml"
    f.write_text(FOURBAR.read_text() + "accuracy: {point: {link: coupler, at: [27.5, 0]}}\n")
    p = _run("accuracy", str(f), "--samples", "500", "--json")
    assert p.returncode == 0, p.stderr
    js = json.loads(p.stdout)
    assert js["lower_bound_mm"] <= js["worst_case_mm"] and js["monte_carlo"]["max_mm"] <= js["worst_case_mm"]
    assert js["monte_carlo"]["samples"] == 500
    # a built output's folder: its pose.json and spec.yaml (the pose as the search found it)
    from pipeline.optimizer import optimize

    d = tmp_path / "out"
    d.mkdir()
    (d / "spec.yaml").write_text(f.read_text())
    (d / "pose.json").write_text(json.dumps({"mechanism": "fourbar",
                                             "joints": optimize(load_spec(f)).positions}))
    q = _run("accuracy", str(d), "--samples", "500", "--json")
    assert q.returncode == 0, q.stderr
    assert json.loads(q.stdout) == js
    t = _run("accuracy", str(d), "--samples", "200")
    assert t.returncode == 0 and "worst case" in t.stdout and "Monte Carlo" in t.stdout


def test_cli_accuracy_bad_spec_is_one_line_exit_2(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text(FOURBAR.read_text() + "accuracy: {point: {link: nope, at: [0, 0]}}\n")
    p = _run("accuracy", str(f), "--samples", "10")
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "accuracy.point.link" in lines[0] and str(f) in lines[0]
    p = _run("accuracy", str(FOURBAR), "--samples", "10")  # no accuracy: section
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "accuracy" in p.stderr
