"""Static, swept, circuit and mesh checks: pass cases, seeded failures, certificates, agreement."""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from pipeline import verify

from pipeline import checks
from pipeline.checks import kinematic, motion_layers, swept  # internals tested below
from pipeline import clearance as cl
from pipeline.errors import CheckError, PipelineError
from pipeline.fabrication import resolve
from pipeline.kinematics import Linkage
from pipeline.parts import Assembly, Disc, Prism, plan_parts
from pipeline.spec import load_spec

ROOT = Path(__file__).resolve().parent.parent
FOURBAR = ROOT / "models" / "fourbar.yaml"

#: Layers that keep the paper's four-bar clear through a full crank turn: the coupler, which sweeps
#: across the ground link and over the pivots A and D, goes on top, above every pin and cap column.
GOOD = {"ground": 0, "crank": 1, "rocker": 2, "coupler": 3}

WATT = """name: watt
units: mm
process:
  bed: [250, 250]
  tolerance: {box: [0.10, 0.025]}
joints: {A: {}, B: {}, C: {}, D: {}, E: {}, F: {}, G: {}}
links:
  ground: {joints: [A, D, F], shape: {A: [0, 0], D: [50, 0], F: [95, 10]}}
  crank: {joints: [A, B], length: 20}
  coupler: {joints: [B, C], length: 55}
  rocker: {joints: [D, C, E], shape: {D: [0, 0], C: [40, 0], E: [25, -20]}}
  link5: {joints: [E, G], length: 50}
  output: {joints: [F, G], length: 35}
motion: {input: crank, range_deg: [0, 360]}
fabrication:
  process: fdm
  link: {template: bar, width: 10, thickness: 4}
  joint: {kind: pin, pin_d: 5.0, radial_clearance: 0.3, axial_clearance: 0.3}
"""
#: A clear stacking of the Watt II six-bar (found from swept_conflicts and swept_columns).
WATT_LAYERS = {"ground": 0, "crank": 1, "coupler": 3, "rocker": 2, "link5": 3, "output": 1}


def _pose(L, theta, signs, psi=0.3, offset=(100.0, 100.0)):
    s = L.solve([[theta]], signs)
    assert s.ok[0]
    return L.positions_dict(L.place(s.pos, psi, offset)[0])


@pytest.fixture(scope="module")
def fourbar():
    m = load_spec(FOURBAR)
    L = Linkage.from_mechanism(m)
    fab = resolve(m)
    P = _pose(L, 1.0, [1])
    return m, L, fab, P


@pytest.fixture(scope="module")
def good(fourbar):
    m, L, fab, P = fourbar
    return plan_parts(m, P, GOOD, fab)


@pytest.fixture(scope="module")
def watt(tmp_path_factory):
    p = tmp_path_factory.mktemp("watt") / "watt.yaml"
    p.write_text(WATT)
    m = load_spec(p)
    L = Linkage.from_mechanism(m)
    fab = resolve(m)
    P = _pose(L, 1.0, [1, 1], psi=0.0, offset=(60.0, 80.0))
    return m, L, fab, P


def _replace_prism(asm: Assembly, part: str, index: int, **kw) -> Assembly:
    parts = []
    for p in asm.parts:
        if p.name == part:
            pr = list(p.prisms)
            pr[index] = dataclasses.replace(pr[index], **kw)
            p = dataclasses.replace(p, prisms=tuple(pr))
        parts.append(p)
    return dataclasses.replace(asm, parts=parts)


# --------------------------------------------------------------------------------------- static
def test_static_passes_with_designed_clearances(good):
    st = checks.static_check(good)
    assert st.verdict, [p.to_json() for p in st.failures]
    assert len(st.pairs) == 6
    designed = [p for p in st.pairs if p.kind == "designed"]
    assert len(designed) == 4
    for p in designed:  # the pin/bore gaps are exactly the designed ones, nothing closer
        assert p.measured["radial"] == pytest.approx(0.3, abs=1e-9)
        assert p.measured["axial"] == pytest.approx(0.4, abs=1e-9)  # 0.3 up to two 0.2 mm layers
        assert p.min_gap == pytest.approx(0.3, abs=1e-9)
        assert not p.intersects


def test_seeded_zero_clearance_caught(good):
    """Bore of the crank at A shrunk to the pin: radial clearance zero -> fails, ground-crank."""
    crank = good.part("crank")
    pr = crank.prisms[0]
    holes = tuple(Disc(h.center, 2.5) if np.hypot(*(np.subtract(h.center, good.joints["A"]))) < 1e-9
                  else h for h in pr.holes)
    bad = _replace_prism(good, "crank", 0, holes=holes)
    st = checks.static_check(bad)
    assert not st.verdict
    f = {(p.a, p.b): p for p in st.failures}
    assert set(f) == {("ground", "crank")}
    assert f["ground", "crank"].component == "radial"
    assert f["ground", "crank"].min_gap == pytest.approx(0.0, abs=1e-9)


def test_seeded_zero_clearance_by_design_caught(good):
    """The plan itself designs the joint at A with zero radial clearance (bore = pin): the
    designed value is below the process minimum (processes.yaml), so the check still fails."""
    crank = good.part("crank")
    pr = crank.prisms[0]
    holes = tuple(Disc(h.center, 2.5) if np.hypot(*(np.subtract(h.center, good.joints["A"]))) < 1e-9
                  else h for h in pr.holes)
    bad = _replace_prism(good, "crank", 0, holes=holes)
    bad = dataclasses.replace(bad, clearance_pairs=[
        dataclasses.replace(c, bore_r=c.pin_r, radial=0.0) if c.joint == "A" else c
        for c in bad.clearance_pairs])
    st = checks.static_check(bad)
    f = {(p.a, p.b): p for p in st.failures}
    assert set(f) == {("ground", "crank")}
    assert f["ground", "crank"].required == pytest.approx(0.2)  # FDM minimum radial clearance


def test_seeded_pin_too_thick_intersects(good):
    ground = good.part("ground")
    i = next(k for k, q in enumerate(ground.prisms) if isinstance(q.profile, Disc) and q.profile.r == 2.5)
    q = ground.prisms[i]
    bad = _replace_prism(good, "ground", i, profile=Disc(q.profile.center, 3.0))
    st = checks.static_check(bad)
    worst = st.worst
    assert not st.verdict and worst.intersects and worst.min_gap == pytest.approx(-0.2, abs=1e-9)


def test_seeded_pin_longer_than_its_stack(good):
    """The ground's pin at A runs up through the coupler's layer: the coupler sweeps over A."""
    ground = good.part("ground")
    A = good.joints["A"]
    i = next(k for k, q in enumerate(ground.prisms)
             if isinstance(q.profile, Disc) and q.profile.r == 2.5
             and np.hypot(*(np.subtract(q.profile.center, A))) < 1e-9)
    top = max(p.z_span[1] for p in good.parts)
    bad = _replace_prism(good, "ground", i, z1=top + 2.0)
    m = load_spec(FOURBAR)
    L = Linkage.from_mechanism(m)
    st = checks.static_check(bad)
    sw = checks.swept_check(m, L, bad)
    offenders = {(p.a, p.b) for p in st.failures} | {(p["a"], p["b"]) for p in sw.failures}
    assert ("ground", "coupler") in offenders
    assert not sw.verdict


# ---------------------------------------------------------------------------------------- swept
def test_swept_passes(fourbar, good):
    m, L, fab, P = fourbar
    sw = checks.swept_check(m, L, good)
    assert sw.verdict, sw.failures
    assert sw.full and sw.range_deg == (0.0, 360.0)
    assert sw.branch_names == ["open"]
    # pin/bore gaps are constant and certified exactly at the designed clearance
    pin = [p for p in sw.pairs if p["component"] == "radial"]
    assert pin and all(p["certified_min_gap"] == pytest.approx(0.3, abs=1e-9) for p in pin)


def test_gap_curve_without_a_swept_result_uses_the_working_range(fourbar, good):
    """Without a swept result, swept_gap_curve takes the working range from the spec's motion
    (motion_range) and gives the same curve as with the swept check's range."""
    m, L, fab, P = fourbar
    sw = checks.swept_check(m, L, good).to_json()
    own = checks.swept_gap_curve(m, good)
    given = checks.swept_gap_curve(m, good, sw)
    assert own["angle_deg"][[0, -1]] == pytest.approx(sw["range_deg"])
    assert np.array_equal(own["min_gap"], given["min_gap"]) and np.all(np.isfinite(own["min_gap"]))


def test_seeded_two_links_one_layer_collide_in_sweep(fourbar):
    """Ground and coupler share layer 0: clear in the build pose, they collide half way round."""
    m, L, fab, P = fourbar
    lay = {"ground": 0, "coupler": 0, "crank": 1, "rocker": 1}
    asm = plan_parts(m, P, lay, fab)
    assert checks.static_check(asm).verdict  # the static check alone would let it through
    sw = checks.swept_check(m, L, asm)
    assert not sw.verdict
    f = [p for p in sw.failures if {p["a"], p["b"]} == {"ground", "coupler"}]
    assert f and f[0]["first_violation_deg"] is not None and f[0]["min_gap"] < 0
    # and the motion-aware conflicts put them on different layers
    conf = checks.swept_conflicts(m, P, fab, linkage=L)
    assert frozenset(("ground", "coupler")) in conf
    assert frozenset(("crank", "rocker")) not in conf


def test_first_violation_is_the_onset(fourbar):
    m, L, fab, P = fourbar
    asm = plan_parts(m, P, {"ground": 0, "coupler": 0, "crank": 1, "rocker": 1}, fab)
    kin = kinematic._Kin(L, asm.joints)
    sw = checks.swept_check(m, L, asm, motion={"lo": kin.theta_b, "hi": kin.theta_b + 2 * math.pi,
                                               "full": True, "source": "test", "events": []})
    f = next(p for p in sw.failures if {p["a"], p["b"]} == {"ground", "coupler"})
    onset = math.radians(f["first_violation_deg"])
    # dense exact check: clear (>= 0.3) just before the onset, violating just after
    bodies = checks.bodies_of(asm)
    body = {(b.part, b.index): b for b in bodies}
    a, b = body[("ground", f["prisms"][0])], body[("coupler", f["prisms"][1])]
    ths = np.linspace(kin.theta_b, onset - 1e-6, 2000)
    sol = L.solve(ths[:, None], kin.signs_b)
    ang_b = L.solve([[kin.theta_b]], kin.signs_b).ang[0]
    gb, cb = kin.to_ground([a, b])
    mg, mc = kinematic._movers(kin, [gb, cb])
    ca, ha = kinematic._place(kin, mg, sol.pos, sol.ang - ang_b)
    cc, hc = kinematic._place(kin, mc, sol.pos, sol.ang - ang_b)
    g, _ = cl.body_sd(gb.shape, ca, ha, cb.shape, cc, hc)
    assert g.min() >= 0.3 - 1e-9
    sol2 = L.solve([[onset + 1e-6]], kin.signs_b)
    ca, ha = kinematic._place(kin, mg, sol2.pos, sol2.ang - ang_b)
    cc, hc = kinematic._place(kin, mc, sol2.pos, sol2.ang - ang_b)
    assert cl.body_sd(gb.shape, ca, ha, cb.shape, cc, hc)[0][0] < 0.3


@pytest.mark.parametrize("mechanism", ["fourbar", "watt"])
def test_sweep_certificate_holds_under_dense_sampling(mechanism, fourbar, watt):
    """Link outlines on one plane, requirement just below the true minimum of each pair: the
    certified per-interval lower bounds must hold at 16 dense samples inside every interval."""
    m, L, fab, P = fourbar if mechanism == "fourbar" else watt
    bodies = motion_layers._outline_bodies(m, P, fab)
    # first a coarse run to learn the minima, then a tight requirement to force refinement
    kin, rngd, pairs, _, sw, res = swept._sweep_bodies(m, L, P, bodies, None, 0.0, same_z=True)
    LO, HI, M, G, LB, SM, SG = res
    apart = [p for p in range(len(pairs)) if SG[p].min() > 1.0]
    assert apart
    req = float(min(SG[p].min() for p in apart)) - 0.2
    kin, rngd, pairs, _, sw, res = swept._sweep_bodies(m, L, P, bodies, None, req, same_z=True)
    LO, HI, M, G, LB, SM, SG = res
    assert (HI - LO).min() < (HI - LO).max()  # refinement happened
    t = (np.arange(16) + 0.5) / 16
    dense = (LO[:, None] + t[None] * (HI - LO)[:, None]).reshape(-1)
    gd = sw.gaps(dense).reshape(len(pairs), len(LO), 16)
    slack = gd.min(axis=2) - LB  # >= 0: no sample below its interval's certified bound
    assert slack.min() >= -1e-9
    # and certified pairs really keep the requirement everywhere we look
    for p in apart:
        if LB[p].min() >= req:
            assert gd[p].min() >= req - 1e-9


def test_sixbar_static_and_sweep_pass(watt):
    m, L, fab, P = watt
    asm = plan_parts(m, P, WATT_LAYERS, fab)
    st = checks.static_check(asm)
    assert st.verdict
    sw = checks.swept_check(m, L, asm)
    assert sw.verdict, sw.failures
    assert sw.full and len(sw.branch) == 2


def test_swept_columns_find_pin_crossings(fourbar):
    m, L, fab, P = fourbar
    cols = {c.joint: c for c in checks.swept_columns(m, P, fab, linkage=L)}
    assert "coupler" in cols["A"].blockers  # the coupler sweeps over the crank pivot
    assert "ground" in cols["B"].blockers  # the crank pin B passes over the ground link


# ---------------------------------------------------------------------------------- branches
def test_seeded_build_pose_on_wrong_circuit(fourbar):
    m, L, fab, P = fourbar
    crossed = _pose(L, 1.0, [-1])
    res = checks.circuit_check(L, crossed, "open")
    assert not res.ok and res.grashof == "crank-rocker"
    assert res.build_branch == ["crossed"] and res.circuit == [[-1]]
    assert "disassembly" in res.message
    assert checks.circuit_check(L, P, "open").ok
    assert checks.circuit_check(L, crossed, "crossed").ok
    asm = plan_parts(m, crossed, GOOD, fab)
    out = checks.check_assembly(m, L, asm, working_branch="open")
    assert out["verdict"] == "fail" and not out["circuit"]["ok"]


def test_non_grashof_single_circuit_and_reachable_range(tmp_path):
    """A triple rocker (non-Grashof): one circuit through the toggles; the default range is the
    reachable interval, with its toggles reported; a spec range beyond it is refused."""
    text = FOURBAR.read_text().replace("length: 20", "length: 70").replace(
        "motion: {input: crank, range_deg: [0, 360]}", "")
    p = tmp_path / "rocker.yaml"
    p.write_text(text)
    m = load_spec(p)
    L = Linkage.from_mechanism(m)
    assert L.grashof().kind == "triple-rocker"
    P = _pose(L, 1.2, [1])
    res = checks.circuit_check(L, P, "crossed")
    assert res.ok and sorted(map(tuple, res.circuit)) == [(-1,), (1,)]
    kin = kinematic._Kin(L, P)
    rng = checks.motion_range(m, kin, kin.signs_b)
    assert not rng["full"] and len(rng["events"]) == 2
    assert rng["lo"] < kin.theta_b < rng["hi"]
    m2 = m.model_copy(update={"motion": m.motion.__class__(input="crank", range_deg=(0.0, 360.0),
                                                            joint="A", relative_to="ground")}) \
        if m.motion is not None else None
    if m2 is None:
        from pipeline.spec import Motion
        m2 = m.model_copy(update={"motion": Motion(input="crank", range_deg=(0.0, 360.0), joint="A",
                                                   relative_to="ground")})
    with pytest.raises(CheckError, match="not reachable on the build circuit"):
        checks.motion_range(m2, kin, kin.signs_b)


def test_build_pose_must_be_a_configuration(fourbar, good):
    m, L, fab, P = fourbar
    wrong = dict(P)
    wrong["C"] = (wrong["C"][0] + 1.0, wrong["C"][1])
    with pytest.raises(CheckError, match="not a configuration"):
        kinematic._Kin(L, wrong).check_pose(100.0)


# ----------------------------------------------------------------------------------------- mesh
def test_mesh_check_agrees_with_exact(good):
    ce = good.chord_error
    meshes = checks.plan_meshes(good, ce)
    st = {(p.a, p.b): p for p in checks.static_check(good).pairs}
    search = 5.0
    res = checks.mesh_check(meshes, ce, {"default": good.clearance}, good.contacts, search=search)
    assert res.verdict, res.pairs
    assert all("NoError" in s for s in res.statuses.values())
    for p in res.pairs:
        exact = st[(p["a"], p["b"])].min_gap
        if exact < search - 2 * ce:
            assert abs(p["min_gap"] - exact) <= 2 * ce + 1e-6, (p, exact)
        assert p["intersection_volume"] == 0.0


def test_mesh_check_catches_volume_intersection(good):
    """A pin wholly buried in another part's material (no surface crosses another): surface
    collision tests miss it, the intersection volume does not; the static check agrees."""
    ground, crank = good.part("ground"), good.part("crank")
    i = next(k for k, q in enumerate(ground.prisms) if isinstance(q.profile, Disc) and q.profile.r == 2.5)
    body = crank.prisms[0]
    mid = np.mean(body.profile.centers, axis=0)
    buried = Prism(body.z0 + 1.0, body.z1 - 1.0, Disc(tuple(mid), 1.0))
    bad = _replace_prism(good, "ground", i, z0=buried.z0, z1=buried.z1, profile=buried.profile)
    res = checks.mesh_check(checks.plan_meshes(bad, bad.chord_error), bad.chord_error,
                            {"default": bad.clearance}, bad.contacts)
    f = {(p["a"], p["b"]): p for p in res.pairs if not p["ok"]}
    assert not res.verdict and set(f) == {("ground", "crank")}
    ce = bad.chord_error  # the mesh is inscribed: between the discs of radius r - ce and r
    assert np.pi * (1.0 - ce) ** 2 * 2.0 <= f["ground", "crank"]["intersection_volume"] <= np.pi * 2.0
    st = checks.static_check(bad)
    assert {(p.a, p.b) for p in st.failures} >= {("ground", "crank")}
    assert next(p for p in st.pairs if (p.a, p.b) == ("ground", "crank")).intersects


def test_mesh_check_catches_small_gap(good):
    """A pin 0.2 mm too thick for its bore leaves 0.1 mm: below 0.3 - 2 chord errors."""
    ground = good.part("ground")
    i = next(k for k, q in enumerate(ground.prisms) if isinstance(q.profile, Disc) and q.profile.r == 2.5)
    q = ground.prisms[i]
    bad = _replace_prism(good, "ground", i, profile=Disc(q.profile.center, 2.7))
    res = checks.mesh_check(checks.plan_meshes(bad, bad.chord_error), bad.chord_error,
                            {"default": bad.clearance}, bad.contacts)
    f = [p for p in res.pairs if not p["ok"]]
    assert {(p["a"], p["b"]) for p in f} == {("ground", "crank")}
    assert f[0]["intersection_volume"] == 0.0
    assert f[0]["min_gap"] == pytest.approx(0.1, abs=2 * bad.chord_error)


def test_brep_distances_agree_with_exact(good):
    """OCCT BRepExtrema on the CAD solids equals the exact 2.5D gaps (pin/bore and far pairs)."""
    from pipeline import cad

    solids = cad.build_solids(good)
    static = checks.static_check(good).pairs
    for p in static:
        d = cad.brep_distance(solids[p.a], solids[p.b])
        assert d == pytest.approx(max(p.min_gap, 0.0), abs=1e-7), (p.a, p.b)
    # the CAD's own meshes (absolute chord error) confirm within two chord errors
    ce = good.chord_error
    meshes = {k: cad.tessellate(v, ce, name=k) for k, v in solids.items()}
    res = checks.mesh_check(meshes, ce, {"default": good.clearance}, good.contacts, search=5.0)
    assert res.verdict, res.pairs
    for p, q in zip(static, res.pairs):
        assert (p.a, p.b) == (q["a"], q["b"])
        if p.min_gap < 5.0 - 2 * ce:
            assert abs(q["min_gap"] - p.min_gap) <= 2 * ce + 1e-6


# --------------------------------------------------------------------------------- checks.json
def test_run_checks_refuses_a_directory_it_cannot_verify(tmp_path, good):
    """A hand-made directory (a plan and a pose, no hashed manifest, no spec copy) is not checked as if
    it were a build: the missing input is named (exit 2). Whole outputs: tests/test_verify.py."""
    d = tmp_path / "out"
    d.mkdir()
    (d / "plan.json").write_text(json.dumps(good.to_json()))
    (d / "pose.json").write_text(json.dumps({"joints": {k: list(v) for k, v in good.joints.items()}}))
    with pytest.raises(PipelineError, match="manifest.json: missing"):
        verify.run_checks(d)
    (d / "manifest.json").write_text(json.dumps({"spec": str(FOURBAR), "layers": GOOD}))
    with pytest.raises(PipelineError, match="manifest.json: name: missing"):
        verify.run_checks(d)
    assert not (d / "checks.json").exists()


# ------------------------------------------------------------------------ every model in models/
MODELS = sorted((ROOT / "models").glob("*.yaml"))


@pytest.mark.parametrize("path", MODELS, ids=[p.stem for p in MODELS])
def test_every_model_builds_clear_with_motion_aware_layers(path):
    """Registry test: each model in a pose on its spec branch, layers from the swept conflicts,
    passes the static, circuit, swept and (plan-mesh) manifold3d checks (re-running the checks on a
    real build of every model is tests/test_models.py's job)."""
    m = load_spec(path)
    L = Linkage.from_mechanism(m)
    fab = resolve(m)
    signs = L.branch_signs_for(m.branch) if L.n_dyads else np.zeros(0, int)
    signs = np.where(signs == 0, 1, signs)
    s = L.solve(np.full((1, L.n_inputs), 1.0), signs)
    assert s.ok[0]
    c = 0.5 * (s.pos[0].min(0) + s.pos[0].max(0))
    P = L.positions_dict(L.place(s.pos, 0.0, np.asarray(m.bed) / 2 - c)[0])
    from pipeline.build import rail_positions

    P = rail_positions(m, P, {"pose": {"psi_deg": 0.0}})  # placed unturned: a ground rail's axis
    lay = checks.motion_aware_layers(m, P, fab, linkage=L)
    asm = plan_parts(m, P, lay, fab)
    out = checks.check_assembly(m, L, asm, meshes=checks.plan_meshes(asm, asm.chord_error))
    assert out["verdict"] == "pass", out["offending_pairs"] or out["swept"].get("error")


def test_designed_contacts_are_contacts_not_the_smallest_gap():
    """Issue 15: an SDM insert seated in its pocket (gap 0 by design) was reported as the build's
    "min gap 0.0000 mm (ground-A_shaft)". The worst gap is over real gaps; contacts are summarised."""
    from pipeline.checks import motion_aware_layers

    m = load_spec(ROOT / "models" / "sdm_fourbar.yaml")
    L = Linkage.from_mechanism(m)
    fab = resolve(m)
    P = _pose(L, 1.0, [1])
    asm = plan_parts(m, P, motion_aware_layers(m, P, fab, linkage=L), fab)
    assert asm.contacts
    res = checks.check_assembly(m, L, asm)
    for part in ("static", "swept"):
        w = res[part]["worst"]
        assert w["kind"] != "contact" and w["min_gap"] > 0, (part, w)
        cs = res[part]["contacts"]
        assert cs["pairs"] == len(asm.contacts) and cs["seated"] is True
        assert "ground-A_shaft" in cs["names"] or "A_shaft-ground" in cs["names"]
    # a pocket that intersects its insert is still caught (contacts must touch, not overlap)
    contact_pairs = [p for p in res["static"]["pairs"] if p["kind"] == "contact"]
    assert all(p["ok"] and not p["intersects"] for p in contact_pairs)
    curve = checks.swept_gap_curve(m, asm)
    assert float(np.min(curve["min_gap"])) > 0  # the plotted minimum is over gaps, not contacts
    from pipeline.build import _summary

    text = _summary(m, {"objective": {"value": 1.0, "lower_bound": 1.0, "gap": 0.0}}, res, Path("out/x"),
                    {"files": {"a.step": {}, "parts/ground.stl": {}}, "unhashed": {"timings.json": ""}})
    assert "min gap 0.0000" not in text and f"designed contacts: {len(asm.contacts)} insert-pocket pairs seated" in text
    assert "manifest.json" in text and "timings.json" in text and "parts/ (1 files)" in text
