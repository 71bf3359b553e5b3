"""The build is atomic: bad input or a failed check leaves the previous output as it was."""
from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.build import build
from pipeline.errors import CheckError, FabricationError

ROOT = Path(__file__).resolve().parent.parent


def tree_digest(d: Path) -> dict:
    return {p.relative_to(d).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def previous(tmp_path_factory):
    base = tmp_path_factory.mktemp("atomic")
    out = base / "fourbar"
    build(ROOT / "models/fourbar.yaml", out=out, quiet=True)
    return base, out, tree_digest(out)


def _spec(tmp, text):
    p = tmp / "fourbar.yaml"
    p.write_text(text)
    return p


def test_bad_fabrication_parameter_leaves_previous_output(previous, tmp_path):
    base, out, before = previous
    spec = _spec(tmp_path, (ROOT / "models/fourbar.yaml").read_text().replace("radial_clearance: 0.3", "radial_clearance: 0.05"))
    with pytest.raises(FabricationError, match="radial_clearance"):
        build(spec, out=out, quiet=True)
    assert tree_digest(out) == before
    assert sorted(p.name for p in base.iterdir()) == ["fourbar"]  # no temporary or partial directory


def test_cli_bad_input_exit_2_one_line(previous, tmp_path):
    base, out, before = previous
    spec = _spec(tmp_path, (ROOT / "models/fourbar.yaml").read_text().replace("pin_d: 5.0", "pin_d: 9.8"))
    p = subprocess.run([sys.executable, "-m", "pipeline", "build", str(spec), "--out", str(out)],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    assert "pin_d" in p.stderr
    assert tree_digest(out) == before


def test_fixed_layers_that_collide_in_the_motion_are_refused(previous, tmp_path):
    base, out, before = previous
    spec = _spec(tmp_path, (ROOT / "models/fourbar.yaml").read_text().replace(
        "layers: auto", "layers: {ground: 0, crank: 1, coupler: 0, rocker: 1}"))
    with pytest.raises(FabricationError, match="fabrication.layers.ground: links ground and coupler conflict"):
        build(spec, out=out, quiet=True)
    assert tree_digest(out) == before


def test_failed_check_is_kept_aside_and_exits_1(previous, tmp_path, monkeypatch):
    """A build whose checks fail never replaces the previous output (seeded through the verdict)."""
    import pipeline.checks as checks

    base, out, before = previous
    real = checks.check_assembly

    def failing(*a, **kw):
        res = real(*a, **kw)
        res["verdict"] = "fail"
        res["offending_pairs"] = ["coupler-rocker (swept)"]
        return res

    monkeypatch.setattr(checks, "check_assembly", failing)
    with pytest.raises(CheckError, match="coupler-rocker"):
        build(ROOT / "models/fourbar.yaml", out=out, quiet=True)
    assert tree_digest(out) == before
    assert (base / "fourbar.rejected" / "checks.json").is_file()
    s = build(ROOT / "models/fourbar.yaml", out=base / "allowed", quiet=True, allow_interference=True)
    assert s.exit_code == 1 and (base / "allowed" / "report.html").is_file()
