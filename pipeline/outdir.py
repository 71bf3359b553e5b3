"""Output directories: where a build may write, what it may replace, and a replace that never loses one.

* Only a directory that is **ours** may be replaced: it holds a ``manifest.json`` with our schema name
  and version, and every file in it is listed there with a matching sha256 (no other file, no
  symlink). An empty directory is also replaceable. Anything else is refused, before any work.
* One lock per output (``flock`` on ``.<name>.lock`` beside it) guards the checks and the swap, so two
  builds to one output both end well (the later one replaces the earlier one).
* The finished build is swapped in with ``renameat2(RENAME_EXCHANGE)`` (Linux): at every instant either
  the old or the new output is in place under its name. Where the file system or the C library lacks
  it, two renames are used instead and the build says so on stderr (a kill between them would leave
  the output under a temporary name).
* Temporary build directories are ``.<name>.build-XXXXXXXX`` with a marker file holding the builder's
  host and PID; one left by a killed build (dead PID), or a complete old output left between the swap
  and its removal, is removed by the next build to that output. Nothing else is ever deleted.
* A symlinked ``--out`` keeps its symlink (the build replaces its target); ``..`` is resolved before any
  directory is made, and directories the build made are removed again when it fails.
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import fcntl
import json
import os
import shutil
import signal
import socket
import sys
import tempfile
import threading
from pathlib import Path

from .errors import PipelineError
from .export.files import sha256
from .export.manifest import SCHEMA, SCHEMA_VERSION

__all__ = ["OutputError", "Output", "ownership", "exchange", "MARKER", "MIN_FREE_BYTES"]

#: The marker file inside a temporary build directory (``{"host":..., "pid":..., "start":...}``).
MARKER = ".pipeline-build"
#: A build refuses to start with less free space than this at the output location.
MIN_FREE_BYTES = 16 << 20
_TMP_INFIX = ".build-"
_MANIFEST_MAX = 16 << 20
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


class OutputError(PipelineError):
    """An output location the build must not (or cannot) write; ``obj`` is the path."""


# ----------------------------------------------------------------------------------------------
# Ownership
# ----------------------------------------------------------------------------------------------

def ownership(d: Path) -> str | None:
    """``None`` if ``d`` is ours to replace (absent, empty, or a pipeline output whose manifest matches
    every file), else why not (a short phrase)."""
    if not os.path.lexists(d):
        return None
    if d.is_symlink() or not d.is_dir():
        return "is not a directory"
    try:
        entries = os.listdir(d)
    except OSError as e:
        return f"cannot be read ({e.strerror})"
    if not entries:
        return None
    man_path = d / "manifest.json"
    if not man_path.is_file() or man_path.is_symlink():
        return "is not a pipeline output (no manifest.json)"
    try:
        if man_path.stat().st_size > _MANIFEST_MAX:
            return "is not a pipeline output (manifest.json too large)"
        man = json.loads(man_path.read_bytes().decode("utf-8"))
    except (OSError, ValueError) as e:
        return f"is not a pipeline output (manifest.json unreadable: {type(e).__name__})"
    if not isinstance(man, dict) or man.get("schema") != SCHEMA:
        return f"is not a pipeline output (manifest.json lacks schema '{SCHEMA}')"
    ver = man.get("schema_version")
    if not isinstance(ver, int) or isinstance(ver, bool) or not 1 <= ver <= SCHEMA_VERSION:
        return f"has a manifest.json of an unknown schema_version ({str(ver)[:20]})"
    files = man.get("files")
    if not isinstance(files, dict):
        return "has a manifest.json without a file list"
    found: set[str] = set()
    for root, dirs, names in os.walk(d):
        for n in dirs + names:
            p = Path(root) / n
            if p.is_symlink():
                return f"holds a symlink the build did not write ({p.relative_to(d).as_posix()})"
        for n in names:
            rel = (Path(root) / n).relative_to(d).as_posix()
            if rel not in ("manifest.json", MARKER):
                found.add(rel)
        if not dirs and not names and Path(root) != d:
            return f"holds a folder the build did not write ({Path(root).relative_to(d).as_posix()})"
    unhashed = man.get("unhashed") if isinstance(man.get("unhashed"), dict) else {}
    extra = sorted(found - set(files) - set(unhashed))  # unhashed: named, not hashed (timings.json)
    if extra:
        more = f" and {len(extra) - 1} more" if len(extra) > 1 else ""
        return f"holds files the build did not write ({extra[0][:80]}{more})"
    for rel, ent in files.items():
        if rel not in found:
            return f"misses {str(rel)[:80]}, listed in its manifest.json"
        want = ent.get("sha256") if isinstance(ent, dict) else None
        if want != sha256(d / rel):
            return f"has {rel[:80]} changed since the build (sha256 differs from manifest.json)"
    return None


def _refuse(d: Path, shown: str, why: str) -> OutputError:
    return OutputError(f"--out: {shown} {why}; refusing to replace it (move it away or choose another "
                       "--out)", str(d))


# ----------------------------------------------------------------------------------------------
# The swap
# ----------------------------------------------------------------------------------------------

def _renameat2():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        f = libc.renameat2
    except (OSError, AttributeError):
        return None
    f.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    f.restype = ctypes.c_int
    return f


_RENAMEAT2 = _renameat2() if sys.platform.startswith("linux") else None


def exchange(a: Path, b: Path) -> bool:
    """Atomically swap the directories ``a`` and ``b``; ``False`` where the system cannot."""
    if _RENAMEAT2 is None:
        return False
    if _RENAMEAT2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    e = ctypes.get_errno()
    if e in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(e, os.strerror(e), str(b))


@contextlib.contextmanager
def _signals_held():
    """SIGINT/SIGTERM/SIGHUP wait until the swap is done, then are raised again (main thread only: a
    signal mask would not do, another thread would take the signal)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    old = {s: signal.signal(s, lambda signum, frame: pending.append(signum))
           for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        for s in dict.fromkeys(pending):
            signal.raise_signal(s)


# ----------------------------------------------------------------------------------------------
# Lock
# ----------------------------------------------------------------------------------------------

@contextlib.contextmanager
def _lock(dst: Path, shown: str, notify):
    """Exclusive lock on ``.<name>.lock`` beside ``dst``; waits (saying so once) while another build of
    the same output holds it. The lock file is removed on release; a waiter that then holds a removed
    file tries again."""
    path = dst.with_name(f".{dst.name}.lock")
    told = False
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if not told:
                notify(f"waiting for another build of {shown} to finish")
                told = True
            fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)
        os.close(fd)


# ----------------------------------------------------------------------------------------------
# Stale temporary directories
# ----------------------------------------------------------------------------------------------

def _proc_start(pid: int) -> str | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]


def _marker() -> dict:
    return {"host": socket.gethostname(), "pid": os.getpid(), "start": _proc_start(os.getpid())}


def _dead(d: Path) -> bool:
    """A temporary build directory whose builder (by its marker) is no longer running on this host."""
    try:
        m = json.loads((d / MARKER).read_text())
        pid = int(m["pid"])
    except (OSError, ValueError, KeyError, TypeError):
        return False
    if m.get("host") != socket.gethostname():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    start = _proc_start(pid)
    return start is not None and m.get("start") is not None and start != m.get("start")


def _clean_stale(dst: Path) -> None:
    prefix = f".{dst.name}{_TMP_INFIX}"
    try:
        names = os.listdir(dst.parent)
    except OSError:
        return
    for n in names:
        p = dst.parent / n
        if not n.startswith(prefix) or p.is_symlink() or not p.is_dir():
            continue
        # a killed build (its marker, dead PID), or an old output left between the swap and its removal
        if _dead(p) or (not (p / MARKER).exists() and any(p.iterdir()) and ownership(p) is None):
            shutil.rmtree(p, ignore_errors=True)


# ----------------------------------------------------------------------------------------------
# An output being built
# ----------------------------------------------------------------------------------------------

def _name_max(d: Path) -> int:
    try:
        return os.pathconf(d, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


class Output:
    """One build's output: ``open()`` checks the location and makes the temporary directory (before
    any expensive work), ``commit()`` swaps it into place, ``discard()`` removes what the build made.

    ``shown`` is the path as the user gave it (messages); ``dst`` is where the files go (``..`` and a
    symlinked last component resolved)."""

    def __init__(self, out: Path, notify=None):
        self.shown = str(out)
        self.notify = notify or (lambda msg: print(msg, file=sys.stderr, flush=True))
        raw = os.fspath(out)
        if raw in ("", ".", "..") or raw.endswith("/.") or raw.endswith("/.."):
            raise OutputError(f"--out: '{raw}' names an existing folder's self, not an output directory; "
                              "give a new name such as out/NAME", raw)
        self.dst = Path(os.path.realpath(raw))
        self.rejected = self.dst.with_name(self.dst.name + ".rejected")
        self.tmp: Path | None = None
        self._made: list[Path] = []

    def _fail(self, why: str) -> OutputError:
        return OutputError(f"--out: {self.shown}: {why}", self.shown)

    def open(self) -> Path:
        """Check the location, make missing parents and the temporary directory; return the latter."""
        dst = self.dst
        cwd = Path(os.path.realpath(os.getcwd()))
        if dst == cwd or dst in cwd.parents or dst.parent == dst:
            raise self._fail("is the working folder or one of its parents")
        limit = _name_max(self._existing_ancestor())
        longest = max(len(os.fsencode(n)) for n in (f".{dst.name}{_TMP_INFIX}XXXXXXXX",
                                                       f"{dst.name}.rejected", f".{dst.name}.lock"))
        if longest > limit:
            raise self._fail(f"the name '{dst.name[:40]}...' is too long ({len(os.fsencode(dst.name))} "
                             f"bytes; at most {limit - (longest - len(os.fsencode(dst.name)))} here)")
        for d, what in ((dst, ""), (self.rejected, " (where a failed build is kept)")):
            why = ownership(d)
            if why is not None:
                shown = self.shown if d == dst else self.shown.rstrip("/") + ".rejected"
                raise _refuse(d, shown + what, why)
        top = self._existing_ancestor()
        try:
            st = os.statvfs(top)
        except OSError as e:
            raise self._fail(f"cannot use {top} ({e.strerror})") from e
        if st.f_flag & os.ST_RDONLY:
            raise self._fail(f"{top} is on a read-only file system")
        free = st.f_bavail * st.f_frsize
        if free < MIN_FREE_BYTES:
            raise self._fail(f"only {free / 1e6:.1f} MB free at {top} (a build needs at least "
                             f"{MIN_FREE_BYTES / 1e6:.0f} MB)")
        self._make_parents()
        with _lock(dst, self.shown, self.notify):
            _clean_stale(dst)
            try:
                self.tmp = Path(tempfile.mkdtemp(prefix=f".{dst.name}{_TMP_INFIX}", dir=dst.parent))
                (self.tmp / MARKER).write_text(json.dumps(_marker()))
                self.tmp.chmod(0o755)  # mkdtemp makes it private; an output directory is not
            except OSError as e:
                self.discard()
                raise self._fail(f"cannot write in {dst.parent} ({e.strerror})") from e
        return self.tmp

    def _existing_ancestor(self) -> Path:
        d = self.dst.parent
        while not d.exists():
            if os.path.lexists(d):  # a dangling symlink
                raise self._fail(f"{d} is a broken symlink")
            d = d.parent
        if not d.is_dir():
            raise self._fail(f"{d} is a file, not a folder")
        return d

    def _make_parents(self) -> None:
        top = self._existing_ancestor()
        missing = []
        d = self.dst.parent
        while d != top:
            missing.append(d)
            d = d.parent
        for m in reversed(missing):
            try:
                m.mkdir()
            except FileExistsError:
                continue
            except OSError as e:
                self.discard()
                raise self._fail(f"cannot make {m} ({e.strerror})") from e
            self._made.append(m)

    def commit(self, rejected: bool = False) -> Path:
        """Put the finished temporary directory in place of the output (or of ``<out>.rejected``)."""
        assert self.tmp is not None
        dst = self.rejected if rejected else self.dst
        with _lock(self.dst, self.shown, self.notify):
            why = ownership(dst)
            if why is not None:
                raise _refuse(dst, self.shown + (".rejected" if rejected else ""), why)
            with _signals_held():
                (self.tmp / MARKER).unlink()
                if os.path.lexists(dst) and exchange(self.tmp, dst):
                    old = self.tmp
                elif os.path.lexists(dst):
                    self.notify(f"note: {dst.parent} cannot swap folders atomically; replacing {self.shown} "
                                "with two renames")
                    old = Path(tempfile.mkdtemp(prefix=f".{dst.name}{_TMP_INFIX}", dir=dst.parent))
                    os.rename(dst, old)  # onto the empty directory just made
                    os.rename(self.tmp, dst)
                else:
                    old = None
                    os.rename(self.tmp, dst)
                self.tmp = None
                if old is not None:
                    shutil.rmtree(old, ignore_errors=True)
        self._made.clear()
        return dst

    def discard(self) -> None:
        """Remove the temporary directory and the parents this build made (never anything else)."""
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None
        for m in reversed(self._made):
            with contextlib.suppress(OSError):
                m.rmdir()
        self._made.clear()
