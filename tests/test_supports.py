"""Nothing prints over air: unsupported regions, designed supports, their clearance, per process."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from pipeline import clearance as cl
from pipeline import fabrication
from pipeline.checks import check_assembly, static_check
from pipeline.parts import Assembly, plan_parts
from pipeline.spec import load_spec
from pipeline.supports import (add_supports, analyse, is_support, rules_for, sacrificial_layers,
                               support_check, support_summary)

from gallery_plans import MODELS, ROOT, plan, pose

PRINTED = [m for m in MODELS
           if load_spec(ROOT / "models" / f"{m}.yaml").fabrication.process in ("fdm", "sla")]


@pytest.fixture(scope="module")
def supported():
    return {m: add_supports(plan(m)[2], plan(m)[1].process) for m in MODELS}


def _body(q):
    s = cl.as_shape(q.profile)
    return s, [(np.asarray(h.center, float), float(h.r)) for h in q.holes]


def _sd(q1, q2) -> float:
    (a, ha), (b, hb) = _body(q1), _body(q2)
    return float(cl.body_sd(a, a.centers, ha, b, b.centers, hb)[0])


def test_process_data_has_support_rules_with_sources():
    procs = fabrication.load_processes()
    assert procs["fdm"].needs_support and procs["sla"].needs_support
    assert not procs["sls"].needs_support and not procs["mjf"].needs_support
    assert procs["sdm"].needs_support and procs["sdm"].support_contact_layers == 0
    for k in ("fdm", "sla"):
        p = procs[k]
        assert p.max_bridge_mm > 0 and 0 < p.max_overhang_deg < 90 and p.support_contact_layers >= 1
        assert any("bridge" in s for s in p.sources)
    import yaml

    raw = yaml.safe_load((ROOT / "templates" / "processes.yaml").read_text())["processes"]
    assert all("max_bridge_mm" in v and "needs_support" in v for v in raw.values())


@pytest.mark.parametrize("name", PRINTED)
def test_nothing_left_over_air_beyond_the_bridge_limit(supported, name):
    fab = plan(name)[1]
    info = supported[name].supports
    assert info["kind"] == "designed"
    assert info["ok"], [f for f in info["faces"] if not f["ok"]]
    limit = 0.5 * fab.process.max_bridge_mm
    for f in info["faces"]:
        assert f["residual"] == 0 or f["reach"] <= limit, f
    # the checks re-verify a plan from the rules it recorded (the build's process data, --templates
    # included), not from the bundled processes.yaml: the same answer
    again = support_check(supported[name])
    assert again["ok"] and again["residual_area"] == pytest.approx(info["residual_area"])


@pytest.mark.parametrize("name", PRINTED)
def test_supports_keep_their_clearance(supported, name):
    asm = supported[name]
    rules = rules_for(asm)
    sup = [p for p in asm.parts if is_support(p)]
    held = {r["part"]: r["holds"] for r in asm.supports["remove_after_printing"]}
    others = [p for p in asm.parts if not is_support(p)]
    for s in sup:
        (z0, z1) = s.z_span
        for q in s.prisms:
            for p in others:
                for r in p.prisms:
                    dz = max(r.z0 - z1, z0 - r.z1)  # > 0: apart in z
                    if dz >= rules.contact_gap - 1e-9:
                        continue  # above or below by at least the contact gap
                    # beside it in plan: never within the clearance (it neither touches nor bridges)
                    assert _sd(q, r) >= rules.clearance - 1e-6, (s.name, p.name)
        # it holds its part from one contact gap below, and stands on the bed or a part
        hp = asm.part(held[s.name])
        assert any(abs(r.z0 - z1 - rules.contact_gap) < 1e-9 and _sd(s.prisms[0], r) < 0
                   for r in hp.prisms), s.name
    st = static_check(asm)
    assert st.verdict, [p.to_json() for p in st.failures]


def test_static_check_catches_a_support_touching_a_joint():
    asm = add_supports(plan("fourbar")[2], plan("fourbar")[1].process)
    s = next(p for p in asm.parts if is_support(p) and p.z_span[0] == 0.0)  # from the bed
    q = s.prisms[0]
    # grow one support rectangle into everything around it (the parts on the bed, their joints)
    fat = dataclasses.replace(q, profile=type(q.profile)(q.profile.centers, q.profile.radii + 40.0))
    bad = dataclasses.replace(asm, parts=[dataclasses.replace(p, prisms=(fat,) + p.prisms[1:])
                                          if p is s else p for p in asm.parts])
    st = static_check(bad)
    assert not st.verdict
    assert any(s.name in (f.a, f.b) for f in st.failures)


def test_a_link_forced_to_float_is_detected_and_supported():
    _, fab, asm = plan("fourbar")
    g = fab.layer_grid
    bottom = next(l for l, k in asm.layers.items() if k == 0)  # the link on the bed
    # the whole stack lifted by 10 layers: the link on the bed floats too
    js = asm.to_json()
    for p in js["parts"]:
        for q in p["prisms"]:
            q["z0"], q["z1"] = g.z(g.index(q["z0"]) + 10), g.z(g.index(q["z1"]) + 10)
    floating = Assembly.from_json(js)
    an = analyse(floating, fab.process, design=False)
    face = next(f for f in an.faces if f.part == bottom and f.prism == 0)
    assert face.supported == 0 and face.unsupported == pytest.approx(face.area)
    assert not an.to_json()["ok"]
    fixed = add_supports(floating, fab.process)
    held = {r["holds"] for r in fixed.supports["remove_after_printing"]}
    assert bottom in held and fixed.supports["ok"]
    gs = [p for p in fixed.parts if is_support(p) and p.name.startswith(f"support_{bottom}_")]
    # from the bed up to one empty layer (the contact gap) below the link's bottom at z(10)
    assert gs and all(p.z_span == (0.0, g.z(9)) for p in gs)
    # the same plan with its supports removed (but its record kept) fails the checks
    stripped = dataclasses.replace(fixed, parts=[p for p in fixed.parts if not is_support(p)])
    stripped.supports = fixed.supports
    assert not support_check(stripped, fab.process)["ok"]


def test_checks_json_and_plan_carry_the_supports(supported):
    mech, fab, _ = plan("fourbar")
    lk = pose("fourbar")[4]
    asm = supported["fourbar"]
    res = check_assembly(mech, lk, asm)
    assert res["verdict"] == "pass", res["offending_pairs"]
    assert res["supports"]["ok"] and res["supports"]["support_volume"] > 0
    assert {r["part"] for r in res["supports"]["remove_after_printing"]} == {
        p.name for p in asm.parts if is_support(p)}
    # supports move with no link: they are not in the sweep
    assert not any(p["a"].startswith("support_") or p["b"].startswith("support_")
                   for p in res["swept"]["pairs"])
    back = Assembly.from_json(json.loads(json.dumps(asm.to_json())))
    assert back.supports == asm.supports and [p.kind for p in back.parts] == [p.kind for p in asm.parts]
    line = support_summary(asm)
    assert line.startswith("supports: ") and "remove after printing" in line


@pytest.mark.parametrize("process", ["sls", "mjf"])
def test_powder_processes_get_no_supports(tmp_path, process):
    src = (ROOT / "models" / "fourbar.yaml").read_text().replace("process: fdm", f"process: {process}")
    src = src.replace("radial_clearance: 0.3", "radial_clearance: 0.45").replace(
        "axial_clearance: 0.3", "axial_clearance: 0.45")
    p = tmp_path / "fourbar.yaml"
    p.write_text(src)
    mech = load_spec(p)
    fab = fabrication.resolve(mech)
    _, _, positions, layers, _ = pose("fourbar")
    asm = add_supports(plan_parts(mech, positions, layers, fab), fab.process)
    assert not any(is_support(q) for q in asm.parts)
    assert asm.supports["kind"] == "none" and asm.supports["ok"]
    assert "none needed" in support_summary(asm)


def test_sdm_lists_its_support_material_per_layer(supported):
    from pipeline.handoff import build_plan, schema_errors

    mech, fab, _ = plan("sdm_fourbar")
    asm = supported["sdm_fourbar"]
    assert not any(is_support(p) for p in asm.parts) and asm.supports["kind"] == "sacrificial"
    layers = sacrificial_layers(asm)
    assert layers[0]["z0"] == 0.0 and layers[-1]["z1"] == asm.height
    assert all(a["z1"] == b["z0"] for a, b in zip(layers, layers[1:]))
    assert all(r["support_area"] > 0 and r["part_area"] > 0 for r in layers)
    bp = build_plan(mech, {"joints": {k: list(v) for k, v in asm.joints.items()}}, asm, fab=fab)
    assert bp["supports"]["layers"] == layers and bp["supports"]["kind"] == "sacrificial"
    schema = json.loads((ROOT / "docs" / "build_plan.schema.json").read_text())
    assert schema_errors(bp, schema) == []


def test_layer_tie_break_takes_the_least_support_without_more_layers():
    from pipeline.layers import assign_layers

    links, conf = ["a", "b", "c"], [frozenset(("a", "b")), frozenset(("b", "c"))]
    first = assign_layers(links, conf)
    assert first == {"a": 1, "b": 0, "c": 1}  # the most constrained link first, at the bottom
    # a score that prefers b on top: same number of layers, the lowest score wins
    best = assign_layers(links, conf, score=lambda lay: lay["a"] + lay["c"] - lay["b"])
    assert best == {"a": 0, "b": 1, "c": 0}
    assert max(best.values()) == max(first.values())


def test_fourbar_layers_have_the_least_support_among_the_candidates():
    from pipeline.checks import swept_columns, swept_conflicts
    from pipeline.layers import assign_layers, max_layers_for_height, static_conflicts
    from pipeline.supports import support_score

    mech, fab, positions, layers, lk = pose("fourbar")
    score = support_score(mech, positions, fab)
    conf = static_conflicts(mech, positions, fab) | swept_conflicts(mech, positions, fab, linkage=lk)
    cols = swept_columns(mech, positions, fab, linkage=lk)
    links = ["ground", "crank", "coupler", "rocker"]
    seen = []
    assign_layers(links, conf, None, max_layers_for_height(fab), columns=cols,
                  score=lambda lay: seen.append(dict(lay)) or 0.0)
    assert len(seen) > 1 and layers in seen
    assert score(layers) == min(score(c) for c in seen)
