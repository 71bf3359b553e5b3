"""Hostile input: every spec, file and interruption an adversarial user tries ends in exit 0 or a one-line
error (exit 2, file and field named), never a traceback, a hang or unbounded memory."""
from __future__ import annotations

import copy
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.cli import EXIT_NOT_CERTIFIED, main

ROOT = Path(__file__).resolve().parent.parent
FOURBAR = (ROOT / "models/fourbar.yaml").read_text()
GALLERY = sorted((ROOT / "models").glob("*.yaml"))


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code, err, *fragments):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for f in fragments:
        assert f in lines[0], lines[0]
    return lines[0]


def _alias_bomb() -> str:
    rows = ["name: [&a [lol, lol, lol, lol, lol, lol, lol, lol, lol],"]
    for i in range(1, 10):
        prev = "a" if i == 1 else f"a{i - 1}"
        rows.append(f"  &a{i} [" + ", ".join([f"*{prev}"] * 9) + "],")
    rows.append("  *a9]")
    return "\n".join(rows) + "\n" + FOURBAR.split("\n", 4)[4]


def _sub(old, new):
    assert old in FOURBAR
    return FOURBAR.replace(old, new)


HOSTILE = {
    "alias bomb in name": (_alias_bomb(), ["alias"]),
    "nesting 1000 deep": ("name: " + "[" * 1000 + "]" * 1000 + "\n", ["nested more than"]),
    "block nesting 1000 deep": ("".join("  " * i + f"k{i}:\n" for i in range(1000)), ["nested more than"]),
    "400-digit length": (_sub("length: 20}", "length: " + "9" * 400 + "}"), ["links.crank.length", "400 digits"]),
    "10**400 width": (_sub("width: 10", "width: 1" + "0" * 400), ["fabrication.link.width", "401 digits"]),
    "octal 020": (_sub("length: 20}", "length: 020}"), ["links.crank.length", "octal (16)", "write 20"]),
    "base-60 1:20": (_sub("length: 20}", "length: 1:20}"), ["links.crank.length", "base-60"]),
    "1e-320 box": (_sub("{box: [0.10, 0.025]}", "{box: [1e-320, 1e-320]}"),
                   ["process.tolerance.box[0]", "must be in [1e-06, 1000] mm"]),
    "1e300 polygon": (_sub("{box: [0.10, 0.025]}", "{polygon: [[-1e300, -1e300], [1e300, -1e300], [0, 1e300]]}"),
                      ["process.tolerance.polygon[0][0]", "must be in [-1000, 1000]"]),
    "linear gradient 1e6": (_sub("  tolerance: {box: [0.10, 0.025]}\n",
                                 "  tolerance: {box: [0.10, 0.025]}\n  field: {linear: {gradient: [1e6, 0], origin: [0, 0]}}\n"),
                            ["process.field", "must stay within [0.001, 1000]"]),
    "1e308 bed": (_sub("bed: [200, 200]", "bed: [1e308, 1e308]"), ["process.bed[0]", "must be in [0.001, 100000] mm"]),
    "1e-300 weights": (_sub("objective: {kind: sum}", "objective: {kind: weighted, weights: {crank: 1e-300}}"),
                       ["objective.weights.crank", "must be in [1e-06, 1e+06]"]),
    "250-character name": (_sub("name: fourbar", "name: " + "n" * 250), ["name:", "at most 64"]),
    "300-character link name": (FOURBAR.replace("crank", "c" * 300), ["links", "at most 64"]),
    "2000-character string": (_sub("template: bar", "template: " + "b" * 2000), ["characters (at most 1024)"]),
    "rocker turning 360": (_sub("input: crank", "input: rocker"), ["motion.range_deg", "rocker", "cannot turn"]),
}


@pytest.mark.parametrize("text, fragments", HOSTILE.values(), ids=list(HOSTILE))
@pytest.mark.parametrize("cmd", ["optimize", "build"])
def test_hostile_spec_is_one_line_exit_2(tmp_path, capsys, text, fragments, cmd):
    spec = tmp_path / "fourbar.yaml"
    spec.write_text(text)
    argv = [cmd, spec] + (["--out", tmp_path / "out"] if cmd == "build" else [])
    code, _, err = run(argv, capsys)
    one_line_error(code, err, str(spec), *fragments)
    assert not (tmp_path / "out").exists()


def test_alias_bomb_fails_fast_with_bounded_memory(tmp_path):
    """Under a 1 GB address-space limit (the bomb expands to 4 GB when built), one line and exit 2."""
    spec = tmp_path / "bomb.yaml"
    spec.write_text(_alias_bomb())
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30)); "
            "from pipeline.cli import main; sys.exit(main(['optimize', sys.argv[1]]))")
    p = subprocess.run([sys.executable, "-c", code, str(spec)], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    one_line_error(p.returncode, p.stderr, "aliases are expanded")


def test_dev_zero_is_refused_not_read(capsys):
    code, _, err = run(["optimize", "/dev/zero"], capsys)
    one_line_error(code, err, "/dev/zero", "not a regular file")


def test_oversized_spec_is_refused(tmp_path, capsys):
    spec = tmp_path / "big.yaml"
    spec.write_text(FOURBAR + "#" * (5 << 20))
    code, _, err = run(["optimize", spec], capsys)
    one_line_error(code, err, "larger than 4 MiB")


def test_quoted_leading_zero_is_text_not_octal(tmp_path, capsys):
    """A quoted '020' is a string (a name may be one); a number field then says it wants a number."""
    spec = tmp_path / "s.yaml"
    spec.write_text(_sub("length: 20}", "length: '020'}"))
    code, _, err = run(["optimize", spec], capsys)
    one_line_error(code, err, "links.crank.length", "expected a number")


def test_list_reports_a_non_utf8_file_and_lists_the_others(tmp_path, capsys):
    (tmp_path / "fourbar.yaml").write_text(FOURBAR)
    (tmp_path / "bad.yaml").write_bytes(b"# caf\xe9\n")
    code, out, err = run(["list", "--models", tmp_path], capsys)
    assert code == 2 and out.startswith("fourbar ")
    assert err.strip().splitlines() == [f"error: {tmp_path / 'bad.yaml'}: not UTF-8 text (byte 5)"]


def test_stdout_on_a_full_device_exits_cleanly():
    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "pipeline", "optimize", str(ROOT / "models/fourbar.yaml")],
                           stdout=full, stderr=subprocess.PIPE, text=True, cwd=ROOT, timeout=300)
    one_line_error(p.returncode, p.stderr, "No space left on device")


def test_ctrl_c_during_the_cad_import_is_130_one_line(tmp_path):
    """SIGINT while build123d is being imported (the import machinery may turn it into ImportError)."""
    code = textwrap.dedent("""
        import builtins, os, signal, sys
        from pipeline.cli import main
        real = builtins.__import__
        def imp(name, *a, **k):
            if name.startswith("build123d"):
                os.kill(os.getpid(), signal.SIGINT)
            return real(name, *a, **k)
        builtins.__import__ = imp
        sys.exit(main(["build", sys.argv[1], "--out", sys.argv[2]]))
    """)
    p = subprocess.run([sys.executable, "-c", code, str(ROOT / "models/fourbar.yaml"), str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=300, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert p.returncode == 130 and p.stderr.strip().splitlines() == ["interrupted"], p.stderr
    assert os.listdir(tmp_path) == []  # the temporary output is removed


def test_ctrl_c_inside_an_import_that_turns_it_into_import_error_is_130(capsys, monkeypatch):
    import pipeline.cli as cli

    def optimize(args):
        try:
            os.kill(os.getpid(), signal.SIGINT)
        except KeyboardInterrupt as e:
            raise ImportError("cannot import name 'Part' (partially initialized module)") from e

    monkeypatch.setitem(cli.COMMANDS, "optimize", optimize)
    code, _, err = run(["optimize", ROOT / "models/fourbar.yaml"], capsys)
    assert code == 130 and err.strip() == "interrupted"


# ---------------------------------------------------------------------------------------------
# Templates are code: refused when missing, never silently shadowing a bundled default
# ---------------------------------------------------------------------------------------------

def test_templates_must_be_an_existing_directory(tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    for bad, why in ((tmp_path / "missing", "no such directory"), (tmp_path / "afile", "not a directory")):
        code, _, err = run(["build", ROOT / "models/fourbar.yaml", "--templates", bad, "--out", tmp_path / "o"],
                           capsys)
        one_line_error(code, err, "--templates", why)


def test_user_dir_never_shadows_a_default_the_spec_did_not_name(tmp_path):
    from pipeline import fabrication
    from pipeline.spec import load_spec

    for name in ("base", "plate", "pin", "insert"):  # none of them named by these specs
        (tmp_path / f"{name}.py").write_text(f"raise SystemExit('a user {name}.py ran')\n")
    specs = []
    for model in ("fourbar", "stephenson"):  # ground (base), ternary links (plate), joints (pin)
        specs.append(tmp_path / f"{model}.yaml")
        specs[-1].write_text((ROOT / f"models/{model}.yaml").read_text().replace("joint: {kind: pin, ", "joint: {"))
    for mech in map(load_spec, specs):
        fab = fabrication.resolve(mech, [tmp_path])
        used = {lf.path.parent for lf in fab.links.values()} | {jf.path.parent for jf in fab.joints.values()}
        assert used == {fabrication.DEFAULT_TEMPLATES_DIR}


_RAISING = """
KIND = "link"
from dataclasses import dataclass
@dataclass
class Params:
    width: float = 10.0
    thickness: float = 4.0
def make(shape, params):
    raise ZeroDivisionError("division by zero in my template")
"""


def test_template_whose_make_raises_is_one_line_naming_the_file(tmp_path, capsys):
    (tmp_path / "mine.py").write_text(_RAISING)
    spec = tmp_path / "s.yaml"
    spec.write_text(_sub("template: bar", "template: mine"))
    code, _, err = run(["build", spec, "--templates", tmp_path, "--out", tmp_path / "o"], capsys)
    one_line_error(code, err, str(tmp_path / "mine.py"), "ZeroDivisionError")


@pytest.mark.parametrize("text", ["processes: [unclosed\n", "processes: 3\n", "- a list\n", "\xff"])
def test_broken_processes_yaml_is_one_line_naming_the_file(tmp_path, capsys, text):
    (tmp_path / "processes.yaml").write_bytes(text.encode("latin-1"))
    code, _, err = run(["build", ROOT / "models/fourbar.yaml", "--templates", tmp_path, "--out", tmp_path / "o"],
                       capsys)
    one_line_error(code, err, str(tmp_path / "processes.yaml"))


# ---------------------------------------------------------------------------------------------
# Not certified: said on its own line, and a distinct exit status when required
# ---------------------------------------------------------------------------------------------

def test_uncertified_search_is_said_and_can_be_required(tmp_path, capsys):
    spec = ROOT / "models/fourbar.yaml"
    code, out, _ = run(["optimize", spec, "--time-limit", "0.01"], capsys)
    assert code == 0 and any(l.startswith("NOT certified: ") for l in out.splitlines())
    code, _, err = run(["optimize", spec, "--time-limit", "0.01", "--require-certified", "-q"], capsys)
    assert code == EXIT_NOT_CERTIFIED and err.startswith("NOT certified")
    code, _, err = run(["build", spec, "--time-limit", "0.01", "--require-certified", "--out", tmp_path / "o"],
                       capsys)
    assert code == EXIT_NOT_CERTIFIED and "--require-certified" in err and len(err.strip().splitlines()) == 1
    assert os.listdir(tmp_path) == []


# ---------------------------------------------------------------------------------------------
# Property: mutated gallery specs never crash optimize
# ---------------------------------------------------------------------------------------------

_EXTREME = [0, -1, 1e-320, 1e308, -1e308, 10**400, float("nan"), float("inf"), True, None, "", "x" * 300,
            [], {}, [1], [1, 2, 3], {"a": 1}, 0.5, 1e5, 1e-3, 360, -720, "auto"]


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


def _parent(doc, path):
    for p in path[:-1]:
        doc = doc[p]
    return doc


@st.composite
def mutated_specs(draw):
    path = draw(st.sampled_from(GALLERY))
    doc = yaml.safe_load(path.read_text())
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(doc) if p]
        if not paths:
            break
        where = draw(st.sampled_from(paths))
        parent, key = _parent(doc, where), where[-1]
        op = draw(st.sampled_from(["delete", "duplicate", "extreme", "retype", "rename"]))
        if op == "delete":
            del parent[key]
        elif op == "duplicate" and isinstance(parent, dict):
            parent[f"{key}_2" if isinstance(key, str) else key + 1] = copy.deepcopy(parent[key])
        elif op == "duplicate":
            parent.append(copy.deepcopy(parent[key]))
        elif op == "extreme":
            parent[key] = draw(st.sampled_from(_EXTREME))
        elif op == "retype":
            v = parent[key]
            parent[key] = [v] if not isinstance(v, list) else {"x": v}
        elif isinstance(parent, dict):
            parent[draw(st.text("abcxyz_", min_size=1, max_size=8))] = parent.pop(key)
    return path.name, doc


def _dump(doc) -> str:
    def big(dumper, v):  # yaml cannot write ints beyond 64 bits as-is; the text is what a user would type
        return dumper.represent_scalar("tag:yaml.org,2002:int", str(v))

    dumper = type("D", (yaml.SafeDumper,), {})
    dumper.add_representer(int, big)
    return yaml.dump(doc, Dumper=dumper, sort_keys=False, width=10**6)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                   HealthCheck.too_slow])
@given(mutated_specs())
def test_mutated_gallery_specs_never_crash_optimize(tmp_path, capsys, case):
    name, doc = case
    spec = tmp_path / name
    spec.write_text(_dump(doc))
    code, _, err = run(["optimize", spec, "--time-limit", "2", "--gap", "1e-3"], capsys)
    assert code in (0, 2), err
    assert "Traceback" not in err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err


# ---------------------------------------------------------------------------------------------
# A measured point set of thousands of points is a normal input
# ---------------------------------------------------------------------------------------------

def test_a_2000_point_region_certifies_exactly(tmp_path):
    """2,000 measured points per joint: certified within the default time limit, and the reported
    D_min / D_max of every link equal the brute force over all measured points at the returned pose."""
    import numpy as np

    from pipeline.optimizer import optimize
    from pipeline.spec import load_spec

    rng = np.random.default_rng(3)
    pts = np.clip(rng.normal(size=(2000, 2)) * [0.05, 0.015], -0.1, 0.1)
    pts[0] = 0.0
    spec = tmp_path / "scan.yaml"
    spec.write_text(_sub("{box: [0.10, 0.025]}",
                         "{points: [" + ", ".join(f"[{x:.6f}, {y:.6f}]" for x, y in pts) + "]}"))
    mech = load_spec(spec)
    assert all(len(r.measured) == 2000 and len(r.points) < 2000 for r in mech.regions.values())
    res = optimize(mech)
    assert res.certified
    js = res.to_json()
    P = np.asarray(mech.regions["A"].measured)  # the points as read (6 decimals)
    for name, lk in mech.links.items():
        (ji, jj, _), = lk.pairs()
        d = np.asarray(js["joints"][jj]) - np.asarray(js["joints"][ji])
        D = np.hypot(*(d + P[None, :, :] - P[:, None, :]).reshape(-1, 2).T)
        Ri, Rj = mech.regions[ji].points, mech.regions[jj].points
        Dr = np.hypot(*(d + Rj[None, :, :] - Ri[:, None, :]).reshape(-1, 2).T)
        assert (Dr.min(), Dr.max()) == (D.min(), D.max())  # the reduction is exact
        # the pose is reported in JSON (joint coordinates rounded): agreement to 1e-6 mm
        assert js["links"][name]["d_min"] == pytest.approx(D.min(), abs=1e-6)
        assert js["links"][name]["d_max"] == pytest.approx(D.max(), abs=1e-6)


@pytest.mark.parametrize("cmd", ["check", "report"])
@pytest.mark.parametrize("eno, text", [(28, "No space left on device"), (30, "Read-only file system"),
                                       (13, "Permission denied")])
def test_full_or_read_only_disk_in_check_and_report_is_one_line(tmp_path, capsys, monkeypatch, cmd, eno, text):
    import pipeline.cli as cli

    def fails(args):
        raise OSError(eno, text, str(tmp_path / "out" / "report.html"))

    monkeypatch.setitem(cli.COMMANDS, cmd, fails)
    code, _, err = run([cmd, tmp_path / "out"], capsys)
    one_line_error(code, err, "report.html", text)


@pytest.mark.parametrize("command", ["optimize", "build"])
def test_time_limit_is_the_users_for_the_whole_command(tmp_path, capsys, monkeypatch, command):
    """--time-limit 3600 reaches the search as a deadline about 3600 s after the command started, in
    build as in optimize (build's own default once cut it to 600 s)."""
    import time

    import pipeline.optimizer as opt

    seen = {}

    class Stop(Exception):
        pass

    def spy(*a, deadline=None, time_limit=None, **kw):
        seen.update(deadline=deadline, time_limit=time_limit, now=time.monotonic())
        raise Stop

    monkeypatch.setattr(opt, "optimize", spy)
    argv = [command, ROOT / "models/fourbar.yaml", "--time-limit", "3600"]
    with pytest.raises(Stop):
        main([str(a) for a in argv] + (["--out", str(tmp_path / "o")] if command == "build" else []))
    capsys.readouterr()
    assert seen["time_limit"] is None
    assert 3590 < seen["deadline"] - seen["now"] <= 3600


def test_a_rocker_input_with_a_reachable_range_builds_and_checks(tmp_path, capsys):
    """``motion.input: rocker`` over part of its swing: the search drives the fully rotating crank
    (no toggle in its angle), the checks sweep the rocker the spec names. The optimum of this spec
    sits at the rocker's limit (crank and coupler in line), a toggle of the rocker's dyad, where a
    re-solve of the pose's printed digits would move the pins 1e-6 mm off their bores."""
    spec = tmp_path / "rocker.yaml"
    spec.write_text(_sub("motion: {input: crank, range_deg: [0, 360]}", "motion: {input: rocker, range_deg: [100, 120]}"))
    out = tmp_path / "out"
    code, text, err = run(["build", spec, "--out", out], capsys)
    assert code == 0, err
    checks = yaml.safe_load((out / "checks.json").read_text())
    assert checks["swept"]["range_deg"] == [100.0, 120.0] and checks["swept"]["range_source"] == "spec"
    assert checks["verdict"] == "pass"
    code, text, err = run(["check", out], capsys)
    assert code == 0 and "FAIL" not in text, text + err


def test_an_uncertified_build_says_so_in_its_summary_and_the_reports_first_lines(tmp_path, capsys):
    out = tmp_path / "o"
    code, text, err = run(["build", ROOT / "models/fourbar.yaml", "--time-limit", "0.01", "--out", out], capsys)
    assert code == 0, err
    assert any(l.strip().startswith("NOT certified: ") for l in text.splitlines()), text
    head = (out / "report.md").read_text().splitlines()[:12]
    assert any(l.startswith("NOT certified: the search stopped at relative gap") for l in head), head
    assert "NOT certified: " in (out / "report.html").read_text()[:6000]
