"""The command line: JSON contract, exit codes, one-line errors, --help everywhere."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline import jsonio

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
    # the JSON carries 15 significant digits (pipeline.jsonio): the sum agrees to that
    assert sum(l["variability"] for l in js["links"].values()) == pytest.approx(o["value"], rel=4 * jsonio.RELATIVE)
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


def _listed(stdout: str) -> dict[str, str]:
    """``pipeline list`` output -> {model: description} (an indented line would continue one)."""
    out: dict[str, str] = {}
    for line in stdout.splitlines():
        if line.startswith(" "):
            out[last] += " " + line.strip()
        else:
            last, _, text = line.partition(" ")
            out[last] = text.strip()
    return out


def test_list_and_schema():
    p = run("list")
    assert p.returncode == 0
    got = _listed(p.stdout)
    assert set(got) == {f.stem for f in (ROOT / "models").glob("*.yaml")}
    assert all(got.values())  # a description each
    p = run("schema")
    schema = json.loads(p.stdout)
    assert schema["type"] == "object" and "links" in schema["properties"]


def test_list_shows_whole_first_sentences():
    """Issue 15: descriptions were cut at the comment's first line ("a fully rotating 15 mm crank swings a")."""
    got = _listed(run("list").stdout)
    assert got["crank_rocker"] == ("A compact crank-rocker four-bar printed in resin (SLA): a fully rotating 15 mm "
                                   "crank swings a 35 mm rocker; joint placement regions are ellipses tilted with "
                                   "the resin machine's error.")
    for name, text in got.items():
        assert text.endswith("."), (name, text)
    assert got["fivebar"].endswith("end-effector joint C.")  # the first sentence only, not the second


def test_readme_commands_work_as_written():
    """Issue 15: every ``pipeline ...`` command in the README's command block runs (via the venv's
    entry point, which the README says how to reach), and the README says how to reach it."""
    readme = (ROOT / "README.md").read_text()
    assert ".venv/bin/pipeline" in readme and "source .venv/bin/activate" in readme
    block = readme.split("## Commands", 1)[1].split("```", 2)[1]
    cmds = [l.split("#")[0].split() for l in block.splitlines() if l.startswith("pipeline ")]
    assert {c[1] for c in cmds} >= {"optimize", "build", "check", "report", "list", "schema"}
    for c in cmds:  # each documented sub-command exists and takes the documented options
        p = run(c[1], "--help")
        assert p.returncode == 0, c
        for opt in (w.strip("[]") for w in c[2:] if w.strip("[]").startswith("--")):
            assert opt in p.stdout, (c, opt)
    p = run("list")
    assert p.returncode == 0 and "fourbar" in p.stdout


def test_make_list_target_exists():
    p = subprocess.run(["make", "-n", "list"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and "-m pipeline list" in p.stdout


def test_gap_must_be_sane():
    p = run("optimize", "models/link.yaml", "--gap", "0")
    assert p.returncode == 2 and "--gap" in p.stderr
