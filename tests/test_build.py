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


def _cli(argv, capsys):
    from pipeline.cli import main

    code = main(argv)
    err = capsys.readouterr().err
    return code, err


def test_cli_refuses_a_foreign_folder_with_a_manifest(tmp_path, capsys):
    """A web app's folder holding a manifest.json is not ours: exit 2, one line, every file kept."""
    app = tmp_path / "fourbar"
    (app / "src").mkdir(parents=True)
    (app / "manifest.json").write_text('{"name": "my app"}')
    (app / "index.html").write_text("<html></html>")
    (app / "src" / "app.js").write_text("1")
    before = tree_digest(app)
    code, err = _cli(["build", str(ROOT / "models/fourbar.yaml"), "--out", str(app), "-q"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "refusing to replace" in err
    assert tree_digest(app) == before and sorted(p.name for p in tmp_path.iterdir()) == ["fourbar"]


def test_users_rejected_folder_is_refused_not_deleted(previous, capsys):
    base, out, before = previous
    rejected = base / "fourbar.rejected"
    if rejected.exists():  # a failed build of ours, kept by another test
        import shutil

        shutil.rmtree(rejected)
    rejected.mkdir()
    (rejected / "keep.txt").write_text("mine")
    try:
        code, err = _cli(["build", str(ROOT / "models/fourbar.yaml"), "--out", str(out), "-q"], capsys)
        assert code == 2 and "fourbar.rejected" in err and len(err.strip().splitlines()) == 1
        assert (rejected / "keep.txt").read_text() == "mine" and tree_digest(out) == before
    finally:
        (rejected / "keep.txt").unlink()
        rejected.rmdir()


def test_full_disk_during_export_is_one_line_and_keeps_the_previous_output(previous, capsys, monkeypatch):
    import errno

    import pipeline.export as export

    base, out, before = previous

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(out) + ".part")

    monkeypatch.setattr(export, "write_all", full)
    code, err = _cli(["build", str(ROOT / "models/fourbar.yaml"), "--out", str(out), "-q"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "No space left" in err
    assert tree_digest(out) == before
    assert not [p for p in base.iterdir() if p.name.startswith(".fourbar")]  # no temporary folder left


def test_two_concurrent_builds_to_one_output_both_succeed_and_dot_old_survives(tmp_path):
    out = tmp_path / "fourbar"
    dot_old = tmp_path / ".fourbar.old"  # the old code's swap name: a user's folder here is never touched
    dot_old.mkdir()
    (dot_old / "keep.txt").write_text("mine")
    cmd = [sys.executable, "-m", "pipeline", "build", str(ROOT / "models/fourbar.yaml"), "--out", str(out)]
    procs = [subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    res = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], res
    assert all("Traceback" not in e for _, e in res)
    from pipeline.outdir import ownership

    assert ownership(out) is None  # a whole output of ours: every file matches its manifest
    assert (dot_old / "keep.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".fourbar.old", "fourbar"]
