"""build_plan.json for the SDM planner: valid against docs/build_plan.schema.json, coordinates equal
to the pose, insertion order, layer spans equal to the plan, regions scaled by the field."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from pipeline import handoff, jsonio
from pipeline.errors import PipelineError

ROOT = Path(__file__).resolve().parent.parent
MODELS = ROOT / "models"


def _dir(spec: Path, out: Path) -> tuple[Path, dict, object]:
    """pose.json + plan.json + spec.yaml, as the build writes them (numpy stages only)."""
    from pipeline.fabrication import resolve
    from pipeline.layers import plan_layers
    from pipeline.optimizer import optimize
    from pipeline.parts import plan_parts
    from pipeline.spec import load_spec

    mech = load_spec(spec)
    res = optimize(mech)
    js = res.to_json()
    fab = resolve(mech)
    asm = plan_parts(mech, res.positions, plan_layers(mech, res.positions, fab), fab)
    out.mkdir(parents=True)
    (out / "pose.json").write_text(jsonio.dumps(js))  # the build's encoder (pipeline.jsonio)
    (out / "plan.json").write_text(jsonio.dumps(asm.to_json()))
    shutil.copy(spec, out / "spec.yaml")
    return out, json.loads((out / "pose.json").read_text()), asm


@pytest.fixture(scope="module")
def schema():
    s = handoff.load_schema()
    assert s["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    return s


SDM_SPEC = """# four-bar built by SDM with prefabricated shaft and bushing joints
name: fourbar_sdm
units: mm
process:
  bed: [200, 200]
  tolerance: {box: [0.10, 0.025]}
joints: {A: {}, B: {}, C: {}, D: {tolerance: {circle: 0.03}}}
links:
  ground:  {joints: [A, D], length: 50}
  crank:   {joints: [A, B], length: 20}
  coupler: {joints: [B, C], length: 55}
  rocker:  {joints: [D, C], length: 40}
constraints: {min_link_angle_deg: 20, bed_margin: 5, min_joint_spacing: 8}
fabrication:
  process: sdm
  link: {template: bar, width: 10, thickness: 4}
  joint: {kind: insert, shaft_d: 3.0, bushing_od: 6.0, bushing_len: 3.0}
"""


@pytest.mark.parametrize("model", ["link", "fourbar", "fourbar_field"])
def test_plan_validates_and_matches_the_pose(tmp_path, schema, model):
    d, pose, asm = _dir(MODELS / f"{model}.yaml", tmp_path / model)
    path = handoff.write_build_plan(d)
    plan = json.loads(path.read_text())
    assert handoff.schema_errors(plan, schema) == []
    assert plan["units"] == "mm" and plan["schema_version"] == handoff.SCHEMA_VERSION
    # coordinates equal the pose, exactly
    assert {j["joint"] for j in plan["joints"]} == set(pose["joints"])
    for j in plan["joints"]:
        assert [j["x"], j["y"]] == pose["joints"][j["joint"]]
    # insertion order: by z of the lowest link at the joint, then name; order = index
    keys = [(j["z"], j["joint"]) for j in plan["joints"]]
    assert keys == sorted(keys)
    assert [j["order"] for j in plan["joints"]] == list(range(len(plan["joints"])))
    # z: the bottom of the lowest link at the joint; links bottom first
    for j in plan["joints"]:
        zs = [asm.layer_z[l][0] for l in j["links"]]
        assert zs == sorted(zs) and j["z"] == zs[0] == asm.layer_z[j["owner"]][0]
        assert j["z_top"] == max(asm.layer_z[l][1] for l in j["links"])
    # link layer spans equal the plan's
    assert {l["link"] for l in plan["links"]} == set(asm.layer_z)
    for l in plan["links"]:
        assert (l["z0"], l["z1"]) == tuple(asm.layer_z[l["link"]])
        assert l["layer"] == asm.layers[l["link"]]
    assert [l["z0"] for l in plan["links"]] == sorted(l["z0"] for l in plan["links"])
    # the same plan from (mech, pose, assembly)
    from pipeline.spec import load_spec

    assert jsonio.clean(handoff.build_plan(load_spec(d / "spec.yaml"), pose, asm)) == plan
    assert jsonio.clean(handoff.build_plan(load_spec(d / "spec.yaml"), pose, asm.to_json())) == plan


def test_regions_are_scaled_by_the_field(tmp_path):
    from pipeline.spec import load_spec

    d, pose, asm = _dir(MODELS / "fourbar_field.yaml", tmp_path / "ff")
    plan = handoff.build_plan(d)
    mech = load_spec(d / "spec.yaml")
    assert plan["machine"]["field"] == "linear"
    for j in plan["joints"]:
        s = mech.field.scale(np.array([[j["x"], j["y"]]]))[0]
        t = j["tolerance"]
        assert t["scale"] == pytest.approx(list(s), rel=jsonio.RELATIVE)
        R = mech.regions[j["joint"]]
        assert t["kind"] == "box"
        assert t["hx"] == pytest.approx(R.hx * s[0], rel=jsonio.RELATIVE)
        assert t["hy"] == pytest.approx(R.hy * s[1], rel=jsonio.RELATIVE)
        assert np.allclose(t["bbox"], [[-t["hx"], -t["hy"]], [t["hx"], t["hy"]]], rtol=1e-12, atol=0)
        assert s[0] > 1.0  # the linear field grows from the bed origin


def test_uniform_regions_and_pin_inserts(tmp_path):
    d, pose, asm = _dir(MODELS / "fourbar.yaml", tmp_path / "fb")
    plan = handoff.build_plan(d)
    for j in plan["joints"]:
        assert j["tolerance"] == {"kind": "box", "hx": 0.1, "hy": 0.025, "angle_deg": 0.0, "scale": [1.0, 1.0],
                                  "circumradius": pytest.approx(np.hypot(0.1, 0.025)),
                                  "bbox": [[-0.1, -0.025], [0.1, 0.025]]}
        ins = j["insert"]
        assert ins["type"] == "pin" and ins["printed"] is True
        assert ins["bore_d"] == pytest.approx(ins["pin_d"] + 2 * ins["radial_clearance"])
        assert ins["cap_d"] > ins["bore_d"]
    assert plan["steps"] == []


def test_single_link_has_nothing_to_insert(tmp_path):
    d, pose, asm = _dir(MODELS / "link.yaml", tmp_path / "link")
    plan = handoff.build_plan(d)
    assert [j["insert"] for j in plan["joints"]] == [{"type": "none"}, {"type": "none"}]
    kinds = {j["joint"]: (j["tolerance"]["hx"], j["tolerance"]["hy"]) for j in plan["joints"]}
    assert kinds == {"A": (0.1, 0.025), "B": (0.05, 0.02)}


def test_sdm_inserts_and_steps(tmp_path, schema):
    from pipeline.optimizer import optimize
    from pipeline.spec import load_spec

    spec = tmp_path / "fourbar_sdm.yaml"
    spec.write_text(SDM_SPEC)
    mech = load_spec(spec)
    pose = optimize(mech).to_json()
    plan = handoff.build_plan(mech, pose)  # no assembly: planned here
    assert handoff.schema_errors(plan, schema) == []
    assert plan["process"] == "sdm" and plan["plan_source"].startswith("planned here")
    for j in plan["joints"]:
        ins = j["insert"]
        assert ins["type"] == "insert" and ins["printed"] is False
        assert ins["shaft_d"] == 3.0 and ins["bushing_od"] == 6.0 and ins["bushing_len"] == 3.0
        assert ins["bore_d"] == pytest.approx(3.0 + 2 * ins["radial_clearance"])
    d = {j["joint"]: j for j in plan["joints"]}
    assert d["D"]["tolerance"]["kind"] == "circle" and d["D"]["tolerance"]["r"] == 0.03
    # every insert solid has a step: one shaft per joint and a bushing per other link at it
    parts = {s["part"] for s in plan["steps"]}
    for j in plan["joints"]:
        assert f"{j['joint']}_shaft" in parts
        for l in j["links"][1:]:
            assert f"{j['joint']}_bushing_{l}" in parts
    for s in plan["steps"]:
        assert [s["x"], s["y"]] == pose["joints"][s["joint"]]
    assert [s["order"] for s in plan["steps"]] == list(range(len(plan["steps"])))
    assert [s["after_z"] for s in plan["steps"]] == sorted(s["after_z"] for s in plan["steps"])


def test_validator_catches_bad_plans(tmp_path, schema):
    d, pose, asm = _dir(MODELS / "fourbar.yaml", tmp_path / "fb")
    plan = handoff.build_plan(d)
    bad = json.loads(json.dumps(plan))
    bad["joints"][0]["x"] = "12"
    del bad["links"][0]["z0"]
    del bad["joints"][1]["tolerance"]["hx"]
    bad["joints"][2]["insert"]["type"] = "glue"
    bad["units"] = "inch"
    bad["extra"] = 1
    errs = handoff.schema_errors(bad, schema)
    for frag in ("joints[0].x: expected number", "links[0]: missing 'z0'", "joints[1].tolerance: missing 'hx'",
                 "joints[2].insert.type", "$.units", "unexpected key 'extra'"):
        assert any(frag in e for e in errs), (frag, errs)


def test_region_json_kinds():
    from pipeline.regions import make_region

    e = handoff.region_json(make_region({"ellipse": {"a": 0.2, "b": 0.1, "angle_deg": 30}}), (1.5, 1.5))
    assert e["kind"] == "ellipse" and e["a"] == pytest.approx(0.3) and e["b"] == pytest.approx(0.15)
    assert e["angle_deg"] == pytest.approx(30)
    c = handoff.region_json(make_region({"circle": 0.05}))
    assert c["kind"] == "circle" and c["r"] == 0.05 and c["bbox"] == [[-0.05, -0.05], [0.05, 0.05]]
    p = handoff.region_json(make_region({"polygon": [[-0.1, -0.1], [0.1, -0.1], [0, 0.2]]}), (2.0, 1.0))
    assert p["kind"] == "polygon" and np.allclose(p["bbox"], [[-0.2, -0.1], [0.2, 0.2]])
    q = handoff.region_json(make_region({"points": [[0, 0], [0.1, 0.02]]}))
    assert q["kind"] == "points" and len(q["points"]) == 2
    sk = handoff.region_json(make_region({"box": {"hx": 0.1, "hy": 0.02, "angle_deg": 30}}), (1.2, 1.0))
    assert sk["kind"] == "polygon"  # a skewed box under a non-uniform scale is a parallelogram


def test_missing_pose_is_an_error(tmp_path):
    with pytest.raises(PipelineError):
        handoff.build_plan(tmp_path)
