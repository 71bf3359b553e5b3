"""The command line: JSON contract, exit codes, one-line errors, --help everywhere."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def run(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=cwd, capture_output=True, text=True, timeout=600)


def test_optimize_json_is_one_object_with_the_contract():
    p = run("optimize", "models/fourbar.yaml", "--json")
    assert p.returncode == 0, p.stderr
    js = json.loads(p.stdout)  # exactly one JSON document on stdout
    assert set(js) >= {"mechanism", "joints", "links", "objective", "constraints", "pose"}
    assert js["mechanism"] == "fourbar"
    for name, link in js["links"].items():
        assert set(link) >= {"joints", "nominal", "d_min", "d_max", "variability"}
        assert link["d_min"] <= link["nominal"] <= link["d_max"]
    o = js["objective"]
    assert o["kind"] == "sum" and o["lower_bound"] <= o["value"]
    assert (o["value"] - o["lower_bound"]) <= 1e-6 * o["value"]
    assert sum(l["variability"] for l in js["links"].values()) == pytest.approx(o["value"], rel=1e-12)
    for c in js["constraints"].values():
        assert set(c) >= {"value", "limit", "satisfied"}
    assert "branches" in js["pose"] and "psi_deg" in js["pose"]
    X, Y = 200, 200
    for x, y in js["joints"].values():
        assert 5 <= x <= X - 5 and 5 <= y <= Y - 5


def test_ternary_links_report_pairs():
    p = run("optimize", "models/watt.yaml", "--json")
    assert p.returncode == 0, p.stderr
    js = json.loads(p.stdout)
    rocker = js["links"]["rocker"]
    assert len(rocker["pairs"]) == 3
    assert rocker["variability"] == pytest.approx(sum(q["variability"] for q in rocker["pairs"]))


def test_bad_spec_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text((ROOT / "models/fourbar.yaml").read_text().replace("joints: [B, C]", "joints: [B, X]"))
    p = run("optimize", str(bad))
    assert p.returncode == 2
    assert p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr
    assert "links.coupler.joints[1]" in lines[0] and "unknown joint 'X'" in lines[0] and str(bad) in lines[0]


def test_mechanism_that_cannot_close_exit_2(tmp_path):
    bad = tmp_path / "open.yaml"
    bad.write_text((ROOT / "models/fourbar.yaml").read_text().replace("rocker:  {joints: [D, C], length: 40}",
                                                                     "rocker:  {joints: [D, C], length: 140}"))
    p = run("optimize", str(bad))
    assert p.returncode == 2
    assert "cannot close" in p.stderr and "rocker" in p.stderr and "Traceback" not in p.stderr


def test_unmeetable_constraint_exit_2(tmp_path):
    bad = tmp_path / "tight.yaml"
    bad.write_text((ROOT / "models/fourbar.yaml").read_text().replace("min_link_angle_deg: 20", "min_link_angle_deg: 170"))
    p = run("optimize", str(bad))
    assert p.returncode == 2
    assert "min_link_angle" in p.stderr and "best sampled" in p.stderr


@pytest.mark.parametrize("cmd", [[], ["optimize"], ["build"], ["check"], ["report"], ["list"], ["schema"]])
def test_help_everywhere(cmd):
    p = run(*cmd, "--help")
    assert p.returncode == 0
    assert "usage:" in p.stdout and "exit status" in p.stdout


def test_list_and_schema():
    p = run("list")
    assert p.returncode == 0
    names = [line.split()[0] for line in p.stdout.splitlines()]
    assert {"fourbar", "link"} <= set(names)
    assert all(len(line.split(None, 1)) == 2 for line in p.stdout.splitlines())  # one line with a comment each
    p = run("schema")
    schema = json.loads(p.stdout)
    assert schema["type"] == "object" and "links" in schema["properties"]


def test_gap_must_be_sane():
    p = run("optimize", "models/link.yaml", "--gap", "0")
    assert p.returncode == 2 and "--gap" in p.stderr
