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
from pipeline import accuracy_model as AM
from pipeline.errors import SpecError
from pipeline.regions import make_region
from pipeline.spec import load_spec, load_spec_data

ROOT = Path(__file__).resolve().parent.parent
FOURBAR = ROOT / "models" / "fourbar.yaml"


def _bare_text() -> str:
    """models/fourbar.yaml without its accuracy: line."""
    return "".join(l for l in FOURBAR.read_text().splitlines(keepends=True) if not l.startswith("accuracy:"))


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


@pytest.fixture(scope="module")
def watt():
    """The Watt six-bar (two loops, ternary ground and rocker), the point on its output link, SDM-like
    clearance 0.05 mm (at 0.1 mm the remainder no longer contracts near 23 deg: refused, see below)."""
    from pipeline.optimizer import optimize

    mech = load_spec_data(_raw("watt.yaml", point={"link": "output", "at": [20, 5]}), ROOT / "models/watt.yaml")
    res = optimize(mech)
    return A.model_for(mech, res.positions, clearance={j: 0.05 for j in mech.joint_names})


@pytest.mark.parametrize("which", ["fourbar", "watt"])
def test_sensitivities_are_the_exact_derivatives(request, which):
    m = request.getfixturevalue(which)
    m = m[2] if isinstance(m, tuple) else m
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


def test_point_set_samples_are_the_measured_points_equiprobably():
    R = make_region({"points": [[0, 0], [0.1, 0], [0, 0.1], [0.05, 0.02], [-0.05, -0.05]]}).reduced(50.0)
    p = A.sample_region(R, 50_000, np.random.default_rng(1))
    pts, counts = np.unique(p, axis=0, return_counts=True)
    assert len(pts) == 5 and counts.min() > 0.18 * 50_000  # 1/5 each, also the points reduced away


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
    ({"point": {"link": "coupler", "at": [1, 0]}, "range_deg": [0, 400]}, "accuracy.range_deg", "more than 360"),
])
def test_bad_accuracy_specs_are_one_line_naming_file_and_field(tmp_path, acc, field, needle):
    text = _bare_text() + "accuracy: " + json.dumps(acc).replace('".nan"', ".nan") + "\n"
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
    f.write_text(_bare_text() + "accuracy: {point: {link: coupler, at: [27.5, 0]}}\n")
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
    f.write_text(_bare_text() + "accuracy: {point: {link: nope, at: [0, 0]}}\n")
    p = _run("accuracy", str(f), "--samples", "10")
    assert p.returncode == 2 and p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "accuracy.point.link" in lines[0] and str(f) in lines[0]
    g = tmp_path / "plain.yaml"
    g.write_text(_bare_text())
    p = _run("accuracy", str(g), "--samples", "10")  # no accuracy: section
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "accuracy" in p.stderr


def test_placement_first_order_is_linear_in_the_region_size(fourbar):
    mech, pos, m = fourbar
    from pipeline.regions import BoxRegion

    big = A.AccuracyModel(m.lk, m.br, pos, {j: BoxRegion(2 * R.hx, 2 * R.hy) for j, R in m.regions.items()},
                          {}, m.out, m.at, m.range_deg)
    th = np.radians(np.arange(0.25, 360, 0.5))
    h1, _ = m.first_order(m.linearize(th)["Jp"], True, False, 128)
    h2, _ = big.first_order(big.linearize(th)["Jp"], True, False, 128)
    assert np.allclose(h2, 2 * h1, rtol=1e-12, atol=0)
    # the remainder is second order: doubling the regions multiplies it by about 4 (never by less than 2)
    w1, w2 = m.worst_case(use_c=False), big.worst_case(use_c=False)
    assert w2.remainder_mm > 2 * w1.remainder_mm


def test_a_field_scales_each_region_as_at_its_build_position():
    from pipeline.optimizer import optimize

    mech = load_spec_data(_raw("fourbar_field.yaml"), ROOT / "models/fourbar_field.yaml")
    res = optimize(mech)
    m = A.model_for(mech, res.positions)
    for j in m.joints:
        s = mech.field.scale(np.asarray(res.positions[j], float))
        assert m.regions[j].hx == pytest.approx(mech.regions[j].hx * s[0], rel=1e-12)
        assert m.regions[j].hy == pytest.approx(mech.regions[j].hy * s[1], rel=1e-12)
    wc = m.worst_case()
    assert m.monte_carlo(3000, seed=2).per_sample.max() <= wc.bound_mm
    assert m.lower_bound(wc)[0] <= wc.bound_mm


def test_an_accuracy_range_the_input_cannot_turn_through_is_a_spec_error(tmp_path):
    f = tmp_path / "r.yaml"
    f.write_text(_bare_text().replace("motion: {input: crank, range_deg: [0, 360]}", "motion: {input: rocker}")
                 + "accuracy: {point: {link: coupler, at: [1, 0]}, range_deg: [0, 300]}\n")
    with pytest.raises(SpecError) as ei:
        load_spec(f)
    assert str(ei.value).startswith(f"{f}: accuracy.range_deg: link 'rocker' cannot turn through [0, 300] deg")


def test_a_range_the_linkage_cannot_make_is_refused_in_one_line(fourbar):
    from pipeline.kinematics import Linkage

    mech, pos, m = fourbar
    lk = Linkage.from_mechanism(mech, prefer_inputs=["rocker"])  # the rocker driven over a whole turn
    g = AM._ground_frame(lk, pos)
    bad = A.AccuracyModel(lk, lk.branch_of(g)[0], pos, m.regions, {}, "coupler", m.at, (0, 360))
    with pytest.raises(A.AccuracyError) as ei:
        bad.worst_case()
    assert "\n" not in str(ei.value) and "does not close" in str(ei.value)


def test_cli_accuracy_refuses_a_folder_without_a_pose(tmp_path):
    (tmp_path / "spec.yaml").write_text(FOURBAR.read_text())
    (tmp_path / "pose.json").write_text(json.dumps({"joints": {"A": [0, 0]}}))
    p = _run("accuracy", str(tmp_path), "--samples", "10")
    assert p.returncode == 2 and p.stdout == "" and len(p.stderr.strip().splitlines()) == 1
    assert "pose.json" in p.stderr


def test_six_bar_bounds_hold_and_large_clearance_is_refused(watt):
    m = watt
    wc = m.worst_case()
    lb, _ = m.lower_bound(wc)
    mc = m.monte_carlo(3000, seed=0)
    assert mc.per_sample.max() <= wc.bound_mm
    assert lb <= wc.bound_mm < 1.15 * lb  # measured 1.102
    loose = A.AccuracyModel(m.lk, m.br, m.positions, m.regions, {j: 0.1 for j in m.joints}, m.out, m.at,
                            m.range_deg)
    with pytest.raises(A.AccuracyError, match="does not contract"):
        loose.worst_case()


def test_check_re_derives_the_accuracy_section(fourbar):
    from types import SimpleNamespace

    from pipeline import verify

    mech, pos, _ = fourbar
    js = A.accuracy_json(A.analyse(mech, pos, samples=500, seed=3))

    def failures(pose):
        c = verify._Check("pose", ["pose.json"], "")
        verify._accuracy_check(SimpleNamespace(pose=pose, mech=mech), c, pos)
        return c.failures

    assert failures({"accuracy": js}) == []
    bad = failures({"accuracy": dict(js, worst_case_mm=0.5 * js["worst_case_mm"])})
    assert len(bad) == 1 and bad[0].startswith("pose.json: accuracy.worst_case_mm: ")
    assert failures({}) == ["pose.json: accuracy: missing (spec.yaml names an output point)"]


def test_a_build_says_not_certified_rather_than_failing_or_guessing(watt):
    m = watt
    mech = load_spec_data(_raw("watt.yaml", point={"link": "output", "at": [20, 5]}), ROOT / "models/watt.yaml")
    sec = A.accuracy_section(mech, m.positions, samples=100)  # FDM clearance 0.3 mm: not certifiable
    assert set(sec) == {"point", "error", "monte_carlo"} and "does not contract" in sec["error"]
    assert "NOT certified" in A.accuracy_text("watt", sec)


# ---------------------------------------------------------------------------------------------------
# objective: {kind: accuracy}: the build pose chosen for the output point (pipeline.optimizer.output_accuracy)

def _acc_mech(name="fourbar.yaml", kind="accuracy", field=None):
    raw = _raw(name)
    raw["objective"] = {"kind": kind}
    if field is not None:
        raw["process"]["field"] = field
    return load_spec_data(raw, ROOT / "models" / name)


def _problem(mech):
    from pipeline.optimizer import problem_for
    from pipeline.optimizer.search import parametrization
    from pipeline.kinematics import Linkage

    return problem_for(mech, parametrization(mech, Linkage), A.joint_clearances(mech))


RADIAL = {"radial": {"center": [100, 100], "rate": 0.004}}


@pytest.mark.parametrize("kind", ["accuracy", "accuracy_p997"])
def test_an_accuracy_objective_without_an_accuracy_section_is_one_line_naming_objective_kind(tmp_path, kind):
    f = tmp_path / "noacc.yaml"
    f.write_text(_bare_text().replace("objective: {kind: sum}", f"objective: {{kind: {kind}}}"))
    with pytest.raises(SpecError) as ei:
        load_spec(f)
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith(f"{f}: objective.kind: "), msg
    assert "accuracy:" in msg


def test_split_sensitivities_rotated_are_the_poses_and_the_objective_bounds_the_worst_case(fourbar):
    mech, pos, m = fourbar
    th, _ = m.cells(0.5)
    l0, l1 = m.linearize(th), m.linearize(th, split=True)
    for j in m.joints:
        tot = sum(l1["Jp"][:, :, 2 * i:2 * i + 2] @ AM._R(-m.Phi[l])
                  for i, (jj, l) in enumerate(m.incidences) if jj == j)
        assert np.abs(tot - l0["Jp"][:, :, 2 * m.ji[j]:2 * m.ji[j] + 2]).max() < 1e-12
    pt = m.pose_terms()
    Phi = {l: np.array([m.Phi[l]]) for l in m.lk.link_names}
    S = np.ones((1, len(m.joints), 2))
    wc = m.worst_case()
    h1, _ = m.first_order(l0["Jp"], True, False, 128)  # the placement part of the first order
    F = pt.support_sum(Phi, S).reshape(h1.shape)
    assert np.abs(F - h1).max() < 1e-12
    assert pt.value(Phi, S)[0] >= wc.bound_mm - 1e-12  # the remainder for every pose holds this one's


@pytest.mark.parametrize("field", [None, RADIAL])
def test_the_box_lower_bound_is_never_above_sampled_values_in_random_boxes(field):
    mech = _acc_mech(field=field)
    P = _problem(mech)
    rng = np.random.default_rng(3)
    B = 40
    for br in P.branch_sets:
        c = P.dlo + rng.uniform(0, 1, (B, P.D)) * (P.dhi - P.dlo)
        w = rng.uniform(0.002, 0.3, (B, P.D)) * (P.dhi - P.dlo)
        lo, hi = np.maximum(c - w, P.dlo), np.minimum(c + w, P.dhi)
        lb, bad, good, ubx = P.evaluate_boxes(lo, hi, br)
        checked = 0
        for b in range(B):
            q = lo[b] + rng.uniform(0, 1, (64, P.D)) * (hi[b] - lo[b])
            pos, ok = P.poses(q, br)
            if ok.any():  # the bound is for the poses the search keeps: those that meet the constraints
                pk = pos[ok][P.cons.feasible(pos[ok], P.lk.link_angles(pos[ok]), P.uniform)]
                v = P.accuracy_values(pk) if len(pk) else np.zeros(0)
                v = v[np.isfinite(v)]
                if len(v):
                    checked += 1
                    assert lb[b] <= v.min() + 1e-12, (b, lb[b], v.min())
        assert checked >= B // 8


@pytest.fixture(scope="module")
def acc_optimum():
    from pipeline.optimizer import optimize

    mech = _acc_mech()
    return mech, optimize(mech, gap=1e-4, time_limit=300, clearance=A.joint_clearances(mech))


def test_the_accuracy_optimum_is_certified_and_a_dense_grid_finds_nothing_below_its_bound(acc_optimum):
    mech, res = acc_optimum
    assert res.certified and res.gap <= 1e-4
    js = res.to_json()
    assert js["objective"]["kind"] == "accuracy" and js["objective"]["certified"]
    P = res.problem
    g = np.stack(np.meshgrid(np.linspace(0, 2 * math.pi, 90, endpoint=False),
                             np.linspace(0, 2 * math.pi, 90, endpoint=False)), -1).reshape(-1, 2)
    for br in P.branch_sets:
        v = P.evaluate_points(g, br)
        assert np.nanmin(v) >= res.lower_bound * (1 - 1e-12)
    # the value is the objective at the reported pose
    pos = np.array([[res.positions[j] for j in P.joints]])
    assert P.accuracy_values(pos)[0] == pytest.approx(res.value, rel=1e-12)


@pytest.mark.parametrize("field", [None, {"linear": {"gradient": [0.002, 0], "origin": [0, 0]}}])
def test_the_accuracy_optimal_pose_is_never_worse_for_accuracy_than_the_variability_optimal_one(field, acc_optimum):
    from pipeline.optimizer import optimize

    if field is None:
        mech, res = acc_optimum
    else:
        mech = _acc_mech(field=field)
        res = optimize(mech, gap=1e-4, time_limit=300, clearance=A.joint_clearances(mech))
    assert res.certified
    vmech = load_spec_data({**_raw(), **({"process": {**_raw()["process"], "field": field}} if field else {})}, FOURBAR)
    vres = optimize(vmech)
    P = res.problem
    at_var = P.accuracy_values(np.array([[vres.positions[j] for j in P.joints]]))[0]
    assert res.value <= at_var * (1 + 1e-4)
    assert res.lower_bound <= at_var
    # and the proved worst case pose.json reports (the pose's own remainder) follows
    wa = A.model_for(mech, res.positions).worst_case().bound_mm
    wv = A.model_for(mech, vres.positions).worst_case().bound_mm
    assert wa <= wv * (1 + 1e-4)


def test_p997_local_search_uses_common_random_numbers_and_only_improves(acc_optimum):
    from pipeline.optimizer import output_accuracy as OA

    mech, res = acc_optimum
    P = _problem(_acc_mech(kind="accuracy_p997"))
    bi = P.branch_sets.index(tuple(res.branches))
    pos = np.array([[res.positions[j] for j in P.joints]])
    v0 = P.accuracy_values(pos, True)[0]
    assert P.accuracy_values(pos, True)[0] == v0  # the same draws every time
    q, b, v = OA.p997_search(P, [(res.q, bi)], (P.dhi - P.dlo) * 1e-2, iters=2)
    assert v <= v0
    assert P.objective_at(pos)[0][0] == v0  # pose.json's value: the p99.7 at the pose
