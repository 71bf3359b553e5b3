"""Output safety: only our own outputs are replaced, the swap never leaves the output missing, two builds
to one output both end well, and a bad ``--out`` is refused (one line) before any work."""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from pipeline import outdir
from pipeline.export.files import sha256
from pipeline.export.manifest import SCHEMA, SCHEMA_VERSION
from pipeline.outdir import MARKER, Output, OutputError, ownership

ROOT = Path(__file__).resolve().parent.parent


def tree(d: Path) -> dict:
    return {p.relative_to(d).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


def write_output(d: Path, tag: str) -> None:
    """A finished output as the build writes it: files, then manifest.json listing them with sha256."""
    (d / "parts").mkdir(parents=True, exist_ok=True)
    (d / "fourbar.step").write_text(f"step {tag}\n")
    (d / "parts" / "crank.stl").write_text(f"stl {tag}\n")
    files = {p.relative_to(d).as_posix(): {"sha256": sha256(p)} for p in d.rglob("*")
             if p.is_file() and p.name not in ("manifest.json", MARKER)}
    (d / "manifest.json").write_text(json.dumps({"schema": SCHEMA, "schema_version": SCHEMA_VERSION,
                                                 "files": files}))


def ours(d: Path, tag: str = "old") -> Path:
    d.mkdir(parents=True)
    write_output(d, tag)
    return d


def build_into(out: Path, tag: str) -> Path:
    slot = Output(out)
    tmp = slot.open()
    write_output(tmp, tag)
    return slot.commit()


# ---------------------------------------------------------------------------------------------
# What may be replaced
# ---------------------------------------------------------------------------------------------

def _web_app(d):
    d.mkdir()
    (d / "manifest.json").write_text('{"name": "my app", "icons": []}')
    (d / "index.html").write_text("<html></html>")
    (d / "src").mkdir()
    (d / "src" / "app.js").write_text("1")


def _ours_plus_keep(d):
    ours(d)
    (d / "keep.txt").write_text("mine")


def _ours_edited(d):
    ours(d)
    (d / "fourbar.step").write_text("edited by hand")


def _ours_missing_file(d):
    ours(d)
    (d / "fourbar.step").unlink()


def _ours_empty_folder(d):
    ours(d)
    (d / "notes").mkdir()


def _future_schema(d):
    ours(d)
    m = json.loads((d / "manifest.json").read_text())
    m["schema_version"] = SCHEMA_VERSION + 1
    (d / "manifest.json").write_text(json.dumps(m))


def _no_manifest(d):
    d.mkdir()
    (d / "thesis.tex").write_text("years of work")


def _a_file(d):
    d.write_text("a file")


FOREIGN = {"web app with manifest.json": (_web_app, "lacks schema"),
           "our output plus a user's file": (_ours_plus_keep, "keep.txt"),
           "our output edited": (_ours_edited, "fourbar.step changed"),
           "our output missing a file": (_ours_missing_file, "misses fourbar.step"),
           "our output plus an empty folder": (_ours_empty_folder, "folder the build did not write"),
           "a newer schema": (_future_schema, "schema_version"),
           "no manifest": (_no_manifest, "no manifest.json"),
           "a file": (_a_file, "not a directory")}


@pytest.mark.parametrize("make", FOREIGN.values(), ids=list(FOREIGN))
def test_foreign_output_is_refused_and_kept(tmp_path, make):
    fn, why = make
    out = tmp_path / "fourbar"
    fn(out)
    before = tree(out) if out.is_dir() else out.read_text()
    with pytest.raises(OutputError, match=why) as e:
        Output(out).open()
    assert "\n" not in str(e.value) and "refusing to replace" in str(e.value)
    assert (tree(out) if out.is_dir() else out.read_text()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fourbar"]  # nothing made, no lock left


@pytest.mark.parametrize("make", FOREIGN.values(), ids=list(FOREIGN))
def test_foreign_rejected_folder_is_refused_and_kept(tmp_path, make):
    fn, why = make
    rejected = tmp_path / "fourbar.rejected"
    fn(rejected)
    with pytest.raises(OutputError, match="fourbar.rejected .where a failed build is kept"):
        Output(tmp_path / "fourbar").open()
    assert rejected.exists()


def test_our_output_is_replaced_and_a_users_dot_old_survives(tmp_path):
    out = ours(tmp_path / "fourbar")
    dot_old = tmp_path / ".fourbar.old"
    dot_old.mkdir()
    (dot_old / "keep.txt").write_text("mine")
    assert ownership(out) is None
    build_into(out, "new")
    assert (out / "fourbar.step").read_text() == "step new\n" and ownership(out) is None
    assert (dot_old / "keep.txt").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".fourbar.old", "fourbar"]


def test_rejected_build_replaces_only_our_rejected(tmp_path):
    out = ours(tmp_path / "fourbar")
    ours(tmp_path / "fourbar.rejected", "older")
    slot = Output(out)
    write_output(slot.open(), "failed")
    slot.commit(rejected=True)
    assert (out / "fourbar.step").read_text() == "step old\n"
    assert (tmp_path / "fourbar.rejected" / "fourbar.step").read_text() == "step failed\n"


def test_output_edited_during_the_build_is_not_replaced(tmp_path):
    out = ours(tmp_path / "fourbar")
    slot = Output(out)
    write_output(slot.open(), "new")
    (out / "keep.txt").write_text("written while the build ran")
    with pytest.raises(OutputError, match="keep.txt"):
        slot.commit()
    slot.discard()
    assert (out / "keep.txt").is_file() and sorted(p.name for p in tmp_path.iterdir()) == ["fourbar"]


# ---------------------------------------------------------------------------------------------
# The swap under faults
# ---------------------------------------------------------------------------------------------

def _run(body: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-c", _PRELUDE + textwrap.dedent(body)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


_PRELUDE = f"""
import os, signal, sys
sys.path.insert(0, {str(ROOT / 'tests')!r})
from pathlib import Path
from pipeline import outdir
from test_outdir import write_output
"""


@pytest.mark.parametrize("when", ["before", "after"])
def test_kill_at_the_swap_leaves_an_output_in_place(tmp_path, when):
    """SIGKILL just before or just after the exchange: the output is there, whole (old or new)."""
    out = ours(tmp_path / "fourbar")
    p = _run(f"""
        real = outdir.exchange
        def exchange(a, b):
            if {when!r} == "before":
                os.kill(os.getpid(), signal.SIGKILL)
            real(a, b)
            os.kill(os.getpid(), signal.SIGKILL)
        outdir.exchange = exchange
        slot = outdir.Output(Path("fourbar"))
        write_output(slot.open(), "new")
        slot.commit()
    """, tmp_path)
    assert p.returncode == -signal.SIGKILL, p.stderr
    assert ownership(out) is None
    assert (out / "fourbar.step").read_text() == ("step old\n" if when == "before" else "step new\n")
    leftovers = [n for n in os.listdir(tmp_path) if n.startswith(".fourbar.build-")]
    assert len(leftovers) == 1  # the killed build's temporary folder (or the old output after the swap)
    build_into(out, "next")  # the next build to that output removes it
    assert sorted(os.listdir(tmp_path)) == ["fourbar"]


def test_two_renames_fallback_says_so(tmp_path, monkeypatch):
    out = ours(tmp_path / "fourbar")
    monkeypatch.setattr(outdir, "exchange", lambda a, b: False)
    notes = []
    slot = Output(out, notify=notes.append)
    write_output(slot.open(), "new")
    slot.commit()
    assert (out / "fourbar.step").read_text() == "step new\n"
    assert any("two renames" in n for n in notes)
    assert sorted(os.listdir(tmp_path)) == ["fourbar"]


def test_sigint_during_the_swap_waits_for_it(tmp_path):
    """Ctrl-C at the swap is delivered after it: the new output is in place, nothing left over."""
    out = ours(tmp_path / "fourbar")
    p = _run("""
        real = outdir.exchange
        def exchange(a, b):
            os.kill(os.getpid(), signal.SIGINT)
            return real(a, b)
        outdir.exchange = exchange
        slot = outdir.Output(Path("fourbar"))
        write_output(slot.open(), "new")
        try:
            slot.commit()
        except KeyboardInterrupt:
            print("interrupted after the swap")
    """, tmp_path)
    assert "interrupted after the swap" in p.stdout, p.stderr
    assert (out / "fourbar.step").read_text() == "step new\n"
    assert sorted(os.listdir(tmp_path)) == ["fourbar"]


def test_stale_temporary_folders_only_ours_are_cleaned(tmp_path):
    out = ours(tmp_path / "fourbar")
    p = _run("""
        slot = outdir.Output(Path("fourbar"))
        write_output(slot.open(), "half")
        os.kill(os.getpid(), signal.SIGKILL)
    """, tmp_path)
    assert p.returncode == -signal.SIGKILL
    killed = [n for n in os.listdir(tmp_path) if n.startswith(".fourbar.build-")]
    assert len(killed) == 1
    alive = tmp_path / ".fourbar.build-alive"  # a running build's (this test's own PID)
    alive.mkdir()
    (alive / MARKER).write_text(json.dumps(outdir._marker()))
    users = tmp_path / ".fourbar.build-mine"  # looks like ours by name, but is not
    users.mkdir()
    (users / "keep.txt").write_text("mine")
    build_into(out, "new")
    assert sorted(os.listdir(tmp_path)) == [".fourbar.build-alive", ".fourbar.build-mine", "fourbar"]


def test_two_concurrent_builds_to_one_output_both_end_well(tmp_path):
    ours(tmp_path / "fourbar")
    code = _PRELUDE + textwrap.dedent("""
        import time
        slot = outdir.Output(Path("fourbar"), notify=print)
        write_output(slot.open(), sys.argv[1])
        time.sleep(0.5)
        slot.commit()
        print("done")
    """)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen([sys.executable, "-c", code, tag], cwd=tmp_path, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for tag in ("one", "two")]
    outs = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    assert all("done" in o for o, _ in outs)
    out = tmp_path / "fourbar"
    assert ownership(out) is None
    assert (out / "fourbar.step").read_text() in ("step one\n", "step two\n")
    assert sorted(os.listdir(tmp_path)) == ["fourbar"]


# ---------------------------------------------------------------------------------------------
# Bad --out, refused before any work
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("arg, why", [(".", "folder's self"), ("", "folder's self"), ("..", "folder's self"),
                                      ("afile/sub", "is a file, not a folder"), ("afile", "not a directory"),
                                      ("x" * 250, "too long"), ("sub/..", "folder's self")])
def test_bad_out_refused_in_one_line(tmp_path, monkeypatch, arg, why):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    with pytest.raises(OutputError, match=why) as e:
        Output(Path(arg) if arg else arg).open()
    assert "\n" not in str(e.value)
    assert sorted(os.listdir(tmp_path)) == ["afile"]


def test_out_that_contains_the_working_folder_is_refused(tmp_path, monkeypatch):
    (tmp_path / "w").mkdir()
    monkeypatch.chdir(tmp_path / "w")
    with pytest.raises(OutputError, match="working folder or one of its parents"):
        Output(tmp_path).open()


def test_dotdot_leaves_no_stray_folders_and_failure_removes_made_parents(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert build_into(Path("a/b/../../dd"), "new") == tmp_path / "dd"
    assert sorted(os.listdir(tmp_path)) == ["dd"]
    slot = Output(Path("new/deep/out"))
    slot.open()
    slot.discard()
    assert sorted(os.listdir(tmp_path)) == ["dd"]


def test_symlinked_out_keeps_its_symlink(tmp_path):
    target = ours(tmp_path / "real")
    link = tmp_path / "link"
    link.symlink_to(target)
    build_into(link, "new")
    assert link.is_symlink() and (target / "fourbar.step").read_text() == "step new\n"


class _Statvfs:
    def __init__(self, flag=0, bavail=10**9):
        self.f_flag, self.f_bavail, self.f_frsize = flag, bavail, 4096


@pytest.mark.parametrize("st, why", [(_Statvfs(flag=os.ST_RDONLY), "read-only file system"),
                                     (_Statvfs(bavail=10), "MB free")])
def test_read_only_or_full_disk_refused_before_work(tmp_path, monkeypatch, st, why):
    monkeypatch.setattr(os, "statvfs", lambda p: st)
    with pytest.raises(OutputError, match=why):
        Output(tmp_path / "sub" / "fourbar").open()
    assert os.listdir(tmp_path) == []


def test_unwritable_folder_refused_in_one_line(tmp_path, monkeypatch):
    def denied(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(outdir.tempfile, "mkdtemp", denied)
    with pytest.raises(OutputError, match="cannot write in .*Permission denied"):
        Output(tmp_path / "fourbar").open()
    assert os.listdir(tmp_path) == []
