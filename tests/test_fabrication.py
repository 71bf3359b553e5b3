"""Fabrication data, defaults and overrides, and every bad-input case (refused before any CAD)."""
from __future__ import annotations

import sys

import pytest

from pipeline import fabrication
from pipeline.errors import FabricationError
from pipeline.fabrication import load_processes, resolve, validate
from pipeline.layers import plan_layers
from pipeline.parts import plan_parts

from test_parts import fourbar

PROCESSES = ("fdm", "sla", "sls", "mjf", "sdm")


def test_process_data_has_sources_and_sane_limits():
    procs = load_processes()
    assert set(PROCESSES) <= set(procs)
    for name in PROCESSES:
        p = procs[name]
        assert p.sources and all(isinstance(s, str) and len(s) > 20 for s in p.sources)
        assert 0 < p.radial_clearance_min <= p.radial_clearance
        assert 0 < p.axial_clearance_min <= p.axial_clearance
        assert p.min_wall > 0 and p.layer_height > 0 and p.max_height > 0
        assert 0 < p.chord_fraction <= 0.1
    fdm = procs["fdm"]
    assert fdm.axial_clearance_min >= fdm.layer_height  # at least one layer
    assert 0.2 <= fdm.radial_clearance <= 0.4
    assert 0.15 <= procs["sla"].radial_clearance <= 0.3
    assert 0.3 <= procs["sls"].radial_clearance <= 0.6
    assert 0.4 <= procs["mjf"].radial_clearance <= 0.5


def test_fdm_defaults_without_fabrication_section():
    mech, _ = fourbar(None)
    fab = resolve(mech)
    assert fab.process.name == "fdm"
    j = fab.joints["A"]
    assert j.kind == "pin"
    assert j.params.radial_clearance == fab.process.radial_clearance
    assert j.params.axial_clearance == fab.process.axial_clearance
    assert j.feature.bore_d == pytest.approx(j.params.pin_d + 2 * j.params.radial_clearance)
    assert j.feature.cap_d > j.feature.bore_d
    assert fab.links["ground"].template == "base" and fab.links["crank"].template == "bar"
    assert fab.chord_error == pytest.approx(min(fab.process.chord_max, 0.1 * fab.min_clearance))
    assert fab.chord_error <= 0.1 * fab.min_clearance


@pytest.mark.parametrize("process", PROCESSES)
def test_every_process_resolves_for_the_fourbar(process):
    spec = {"process": process, "link": {"width": 12, "thickness": 4}}
    if process == "sdm":
        spec["joint"] = {"kind": "insert"}
    mech, pos = fourbar(spec)
    fab = resolve(mech)
    asm = plan_parts(mech, pos, plan_layers(mech, pos, fab), fab)
    assert asm.chord_error <= fab.process.chord_fraction * fab.min_clearance + 1e-15
    assert asm.height <= fab.process.max_height


def test_overrides_merge_in_order():
    spec = {"link": {"template": "bar", "width": 11, "thickness": 3.5, "params": {}},
            "joint": {"kind": "pin", "pin_d": 4.0, "radial_clearance": 0.25, "axial_clearance": None}}
    mech, _ = fourbar(spec, ground={"params": {"extra_width": 4.0}},
                      crank={"params": {"thickness": 5.0}})
    fab = resolve(mech, joint_overrides={"B": {"radial_clearance": 0.35, "cap_d": 9.0}})
    assert fab.links["crank"].params.thickness == 5.0 and fab.links["crank"].params.width == 11
    assert fab.links["ground"].instance.boss_d == 15.0
    assert fab.joints["A"].params.pin_d == 4.0
    assert fab.joints["A"].params.radial_clearance == 0.25
    assert fab.joints["A"].params.axial_clearance == fab.process.axial_clearance  # None -> default
    assert fab.joints["B"].params.radial_clearance == 0.35
    assert fab.joints["B"].feature.cap_d == 9.0
    assert fab.joints["B"].origin["radial_clearance"] == "joints.B.radial_clearance"


def test_user_template_directory(tmp_path):
    (tmp_path / "fatbar.py").write_text(
        "from dataclasses import dataclass\n"
        "import numpy as np\n"
        "from pipeline.parts import HullOfDiscs\n"
        "KIND = 'link'\n"
        "@dataclass(frozen=True)\n"
        "class Params:\n"
        "    width: float = 14.0\n"
        "    thickness: float = 4.0\n"
        "class Fat:\n"
        "    def __init__(self, shape, p):\n"
        "        c = np.array(list(shape.values()))\n"
        "        self.outline = HullOfDiscs(c, np.full(len(c), p.width / 2))\n"
        "        self.boss_r = {j: p.width / 2 for j in shape}\n"
        "        self.holes = ()\n"
        "def make(shape, params):\n"
        "    return Fat(shape, params)\n"
    )
    mech, pos = fourbar(None, coupler={"template": "fatbar"})
    fab = resolve(mech, [tmp_path])
    assert fab.links["coupler"].path == (tmp_path / "fatbar.py").resolve()
    asm = plan_parts(mech, pos, plan_layers(mech, pos, fab), fab)
    assert asm.part("coupler").prisms[0].profile.radii[0] == 7.0


# --------------------------------------------------------------------------------------------------
# bad input: each refused with the parameter's path and the limit, one line
# --------------------------------------------------------------------------------------------------
def _refused(mech, *, path=None, match=(), layers=None, **kw):
    with pytest.raises(FabricationError) as ei:
        fab = resolve(mech, **kw)
        if layers is not None:
            validate(mech, fab, layers)
    err = ei.value
    text = str(err)
    assert "\n" not in text and text.startswith(str(mech.source))
    if path is not None:
        assert err.path == path, text
    for m in match:
        assert m in text, text
    return err


def test_bad_pin_too_large_for_link_width():
    mech, _ = fourbar({"link": {"width": 8}, "joint": {"pin_d": 6.0}})
    _refused(mech, path="fabrication.joint.pin_d", match=("min_wall is 1.2", "0.7 mm wall", "pin_d <= 5"))


def test_bad_bushing_too_large_for_link_width():
    mech, _ = fourbar({"process": "sdm", "link": {"width": 8},
                       "joint": {"kind": "insert", "bushing_od": 7.0}})
    _refused(mech, path="fabrication.joint.bushing_od", match=("min_wall", "bushing_od <="))


@pytest.mark.parametrize("key, value, limit", [
    ("radial_clearance", 0.1, "minimum 0.2"),
    ("axial_clearance", 0.1, "minimum 0.2"),
])
def test_bad_clearance_below_process_minimum(key, value, limit):
    mech, _ = fourbar({"joint": {key: value}})
    _refused(mech, path=f"fabrication.joint.{key}", match=(key, limit, "fdm"))


def test_bad_clearance_override_names_the_joint():
    mech, _ = fourbar(None)
    _refused(mech, joint_overrides={"C": {"radial_clearance": 0.05}},
             path="joints.C.radial_clearance", match=("joint C", "0.2"))


def test_bad_cap_does_not_cover_bore():
    mech, _ = fourbar({"joint": {"pin_d": 5.0, "radial_clearance": 0.3, "cap_d": 5.6}})
    _refused(mech, path="fabrication.joint.cap_d", match=("does not cover", "5.6"))


def test_bad_joints_too_close():
    mech, _ = fourbar(None)
    mech.links["crank"].shape = {"A": (0.0, 0.0), "B": (6.0, 0.0)}
    _refused(mech, path="links.crank", match=("6 mm apart", "min_wall"))


def test_bad_unknown_template():
    mech, _ = fourbar(None, crank={"template": "banana"})
    _refused(mech, path="links.crank.template", match=("unknown template 'banana'", "bar", "plate"))


def test_bad_unknown_template_parameter():
    mech, _ = fourbar(None, crank={"params": {"wdith": 10}})
    _refused(mech, path="links.crank.params.wdith", match=("'wdith' is not a parameter", "width"))
    mech, _ = fourbar({"joint": {"kind": "pin", "shaft_d": 3.0}})
    _refused(mech, path="fabrication.joint.shaft_d", match=("not a parameter of template 'pin'",))


def test_bad_template_parameter_value():
    mech, _ = fourbar({"link": {"width": -3}})
    _refused(mech, path="fabrication.link.width", match=("width: must be a number > 0",))


@pytest.mark.parametrize("name", ["../pipeline/parts", "/etc/passwd", "../../x.py"])
def test_bad_template_path_escapes(name):
    mech, _ = fourbar(None, crank={"template": name})
    _refused(mech, path="links.crank.template", match=("leaves the templates directories",))


def test_bad_joint_template_for_link():
    mech, _ = fourbar(None, crank={"template": "pin"})
    _refused(mech, match=("is a joint template, expected a link template",))


def test_bad_unknown_process():
    mech, _ = fourbar({"process": "cnc"})
    _refused(mech, path="fabrication.process", match=("'cnc' is not a valid option", "fdm", "sdm"))


def test_bad_stack_taller_than_the_process():
    mech, _ = fourbar({"process": "sla", "link": {"thickness": 100}})
    _refused(mech, path="fabrication.link.thickness", match=("max_height 185",))
    mech, _ = fourbar({"layers": {"ground": 0, "crank": 1, "coupler": 60, "rocker": 1},
                       "link": {"thickness": 4}})
    _refused(mech, path="fabrication.layers", match=("stack height", "max_height 220"))


def test_bad_fixed_layers_conflict():
    mech, pos = fourbar({"layers": {"ground": 0, "crank": 0, "coupler": 1, "rocker": 1}})
    fab = resolve(mech)
    with pytest.raises(FabricationError, match="cannot both be on layer 0") as ei:
        plan_layers(mech, pos, fab)
    assert ei.value.path.startswith("fabrication.layers")


def test_bad_layers_values():
    mech, _ = fourbar({"layers": {"ground": 0, "handle": 1}})
    _refused(mech, path="fabrication.layers.handle", match=("not a link",))
    mech, _ = fourbar({"layers": {"ground": -1}})
    _refused(mech, path="fabrication.layers.ground", match=("integer >= 0",))


def test_bad_link_does_not_fit_the_bed():
    mech, _ = fourbar(None)
    mech.bed = (40.0, 40.0)
    _refused(mech, path="bed", match=("does not fit the bed", "in any pose"))


def test_bad_thin_link_and_cap():
    mech, _ = fourbar({"link": {"thickness": 0.8}})
    _refused(mech, path="fabrication.link.thickness", match=("min_wall",))
    mech, _ = fourbar({"joint": {"cap_thickness": 0.3}})
    _refused(mech, path="fabrication.joint.cap_thickness", match=("cap_thickness 0.3",))


def test_bad_chord_error_above_rule():
    mech, _ = fourbar({"chord_error": 0.1})
    _refused(mech, path="fabrication.chord_error", match=("0.1 x the smallest clearance",))


def test_bad_bushing_longer_than_link():
    mech, _ = fourbar({"process": "sdm", "link": {"width": 12, "thickness": 4},
                       "joint": {"kind": "insert", "bushing_len": 5.0}})
    _refused(mech, path="fabrication.joint.bushing_len", match=("exceeds the thickness",))


def test_validation_runs_without_the_cad_kernel():
    # resolve/validate/plan are numpy only: the CAD kernel is not imported by them
    mech, pos = fourbar(None)
    fab = resolve(mech)
    plan_parts(mech, pos, plan_layers(mech, pos, fab), fab)
    import subprocess

    code = ("import sys; sys.path.insert(0, 'tests'); from test_parts import fourbar;"
            "from pipeline import fabrication, layers, parts;"
            "m, p = fourbar(); f = fabrication.resolve(m);"
            "parts.plan_parts(m, p, layers.plan_layers(m, p, f), f);"
            "import pipeline.export, pipeline.cad;"
            "assert 'build123d' not in sys.modules and 'OCP' not in sys.modules, 'CAD imported'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=fabrication.DEFAULT_TEMPLATES_DIR.parent)


def test_spec_overrides_from_a_real_spec(tmp_path):
    from pipeline.spec import load_spec

    src = (fabrication.DEFAULT_TEMPLATES_DIR.parent / "models" / "fourbar.yaml").read_text()
    src = src.replace("  B: {}", "  B: {joint: {radial_clearance: 0.35}}")
    src = src.replace("crank:   {joints: [A, B], length: 20}",
                      "crank:   {joints: [A, B], length: 20, params: {thickness: 5}}")
    f = tmp_path / "fourbar.yaml"
    f.write_text(src)
    mech = load_spec(f)
    fab = resolve(mech)
    assert fab.joints["B"].params.radial_clearance == 0.35
    assert fab.joints["B"].origin["radial_clearance"] == "joints.B.joint.radial_clearance"
    assert fab.joints["A"].params.radial_clearance == 0.3
    assert fab.links["crank"].params.thickness == 5.0
    bad = src.replace("radial_clearance: 0.35}", "radial_clearance: 0.1}")
    f.write_text(bad)
    err = _refused(load_spec(f), path="joints.B.joint.radial_clearance", match=("minimum 0.2",))
    assert str(err).startswith(str(f))
