"""Two builds of one spec are byte-identical, whatever PYTHONHASHSEED; run times live in timings.json.

Every file of an output directory except the unhashed ones (``timings.json``, ``slice.json``: the slicer
varies) is compared, the report pages and the
pictures included. The JSON encoder (:mod:`pipeline.jsonio`) and the STEP canonicalisation
(:func:`pipeline.cad.step.canonical_presentation`) are tested on their own too.
"""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline import jsonio
from pipeline.export.manifest import UNHASHED

ROOT = Path(__file__).resolve().parent.parent


def _build(spec: Path, out: Path, seed: str) -> None:
    env = dict(os.environ, PYTHONHASHSEED=seed,
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-m", "pipeline", "build", str(spec), "--out", str(out), "--quiet"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr


def _digests(d: Path) -> dict[str, str]:
    return {p.relative_to(d).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def two_builds(tmp_path_factory):
    base = tmp_path_factory.mktemp("repro")
    a, b = base / "a", base / "b"
    _build(ROOT / "models/fourbar.yaml", a, "1")
    _build(ROOT / "models/fourbar.yaml", b, "2")
    return a, b


def test_two_builds_with_different_hash_seeds_are_byte_identical(two_builds):
    a, b = two_builds
    da, db = _digests(a), _digests(b)
    assert set(da) == set(db)
    assert {"fourbar.step", "pose.json", "checks.json", "manifest.json", "report.html", "timings.json"} <= set(da)
    differ = sorted(k for k in da if da[k] != db[k])
    assert set(differ) <= set(UNHASHED), differ


def test_run_times_are_only_in_timings_json(two_builds):
    a, _ = two_builds
    t = json.loads((a / "timings.json").read_text())
    assert t["pose.json"]["search.seconds"] > 0
    assert {"static.seconds", "swept.seconds", "mesh.seconds"} <= set(t["checks.json"])
    assert {"optimize", "cad", "export", "checks", "report"} <= set(t["steps"])
    for name in ("pose.json", "checks.json", "plan.json", "build_plan.json", "manifest.json"):
        assert "seconds" not in (a / name).read_text(), name


def test_manifest_names_timings_json_and_leaves_it_unhashed(two_builds):
    a, _ = two_builds
    man = json.loads((a / "manifest.json").read_text())
    assert "timings.json" in man["unhashed"] and "timings.json" not in man["files"]
    assert set(man["unhashed"]) <= {"timings.json", "slice.json"}  # run times, and the slicer's own run
    on_disk = {k for k in _digests(a) if k != "manifest.json" and k not in man["unhashed"]}
    assert set(man["files"]) == on_disk
    for rel, ent in man["files"].items():
        assert ent["sha256"] == hashlib.sha256((a / rel).read_bytes()).hexdigest(), rel


def test_json_outputs_carry_no_float_noise(two_builds):
    a, _ = two_builds

    def floats(o):
        if isinstance(o, float):
            yield o
        elif isinstance(o, dict):
            for v in o.values():
                yield from floats(v)
        elif isinstance(o, list):
            for v in o:
                yield from floats(v)

    for name in ("pose.json", "checks.json", "plan.json", "build_plan.json"):
        text = (a / name).read_text()
        for x in floats(json.loads(text)):
            assert len(repr(abs(x)).replace(".", "").lstrip("0").split("e")[0]) <= jsonio.SIGNIFICANT, (name, x)
    # the examples: limits that are spec values read as spec values, not 29.999999999999996
    pose = json.loads((a / "pose.json").read_text())
    for c in pose["constraints"].values():
        assert len(repr(float(c["limit"])).rstrip("0")) <= 10, c


def test_clean_rounds_arithmetic_noise_and_keeps_exact_values():
    assert jsonio.clean(29.999999999999996) == 30.0
    assert jsonio.clean(11.399999999999999) == 11.4
    assert jsonio.clean(0.005000000000000001) == 0.005
    assert jsonio.clean(0.1 + 0.2) == 0.3
    assert jsonio.clean(0.12345678901234567) == 0.123456789012346  # 15 significant digits kept
    assert abs(jsonio.clean(29.94655046554672) - 29.94655046554672) <= jsonio.RELATIVE * 30
    # a difference is rounded on its operands' grid: cancellation noise goes, the value stays
    assert 50 - 49.9775 == 0.022500000000000853 and jsonio.difference(50, 49.9775) == 0.0225
    assert jsonio.difference(1e-3, 1e-3 - 1e-12) == 1e-12 and jsonio.difference(2.0, 2.0) == 0.0
    assert jsonio.clean(1e-300) == 1e-300 and jsonio.clean(0.0) == 0.0
    assert jsonio.clean({"a": np.float64(0.1) + np.float64(0.2), "n": np.int64(3), "v": np.array([1.5, 2.0]),
                         "b": True, "s": "x", "i": 7}) == {"a": 0.3, "n": 3, "v": [1.5, 2.0], "b": True, "s": "x", "i": 7}
    assert jsonio.dumps([float("inf")], indent=None) == "[Infinity]"
    with pytest.raises(TypeError):
        jsonio.clean(object())


def test_pop_timings_moves_every_seconds_entry(tmp_path):
    res = {"static": {"seconds": 0.1, "ok": True}, "swept": {"pairs": [{"seconds": 2.0}], "seconds": 0.3}}
    got = jsonio.pop_timings(res)
    assert got == {"static.seconds": 0.1, "swept.pairs.0.seconds": 2.0, "swept.seconds": 0.3}
    assert res == {"static": {"ok": True}, "swept": {"pairs": [{}]}}
    jsonio.add_timings(tmp_path, "checks.json", got)
    jsonio.add_timings(tmp_path, "steps", {"cad": 1.0})
    t = json.loads((tmp_path / "timings.json").read_text())
    assert t["checks.json"] == got and t["steps"] == {"cad": 1.0}


def test_step_presentation_order_is_canonical():
    """Two STEP texts that differ only in the order (and so the numbers) of their presentation
    blocks come out identical, and the fixed part is untouched."""
    from pipeline.cad.step import canonical_presentation

    head = ("ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n#1 = MANIFOLD_SOLID_BREP('a',#9);\n"
            "#2 = MANIFOLD_SOLID_BREP('b',#9);\n#3 = CONTEXT('x');\n#4 = CONTEXT('y');\n")

    def block(n, ctx, item, rgb):
        return (f"#{n} = MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION('',(#{n + 1}),#{ctx});\n"
                f"#{n + 1} = STYLED_ITEM('color',(#{n + 2}),#{item});\n#{n + 2} = COLOUR_RGB('',{rgb});\n")

    tail = "ENDSEC;\nEND-ISO-10303-21;\n"
    one = head + block(5, 3, 1, "1.,0.,0.") + block(8, 4, 2, "0.,1.,0.") + tail
    two = head + block(5, 4, 2, "0.,1.,0.") + block(8, 3, 1, "1.,0.,0.") + tail
    assert one != two
    assert canonical_presentation(one) == canonical_presentation(two)
    assert canonical_presentation(two).startswith(head)
    assert "#5 = MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION('',(#6),#3);" in canonical_presentation(two)


def test_step_writes_are_byte_identical_across_processes(tmp_path):
    """OCCT's own order changes from process to process (shape pointers); ours does not, also when
    two parts share a colour (OCCT then writes the colour once, in whichever block comes first)."""
    code = ("import sys\nfrom build123d import Box, Color, Pos, Solid\nfrom pipeline.cad.step import write_step\n"
            "s = []\nfor i, c in enumerate([(0.2, 0.4, 0.8), (0.9, 0.4, 0.1), (0.2, 0.6, 0.3), (0.9, 0.4, 0.1)]):\n"
            "    b = Solid((Pos(20 * i, 0, 0) * Box(10, 10, 10 + i)).wrapped)\n"
            "    b.label, b.color = f'p{i}', Color(*c)\n    s.append(b)\n"
            "write_step(s, 'asm', sys.argv[1])\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    digests = set()
    for k in range(3):
        out = tmp_path / f"{k}.step"
        p = subprocess.run([sys.executable, "-c", code, str(out)], env=dict(env, PYTHONHASHSEED=str(k)),
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr
        digests.add(hashlib.sha256(out.read_bytes()).hexdigest())
    assert len(digests) == 1
    from pipeline.cad.measure import import_step_parts

    parts = import_step_parts(tmp_path / "0.step")
    assert set(parts) == {"p0", "p1", "p2", "p3"}  # p1 and p3 share a colour (one COLOUR_RGB entity)
    assert tuple(round(v, 3) for v in tuple(parts["p1"].color)[:3]) == (0.9, 0.4, 0.1)
