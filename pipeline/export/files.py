"""File writing shared by the exporters: every file goes through a temporary name in the target
directory and ``os.replace``, and a :class:`FileSet` removes what it wrote when a later step fails."""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

__all__ = ["FileSet", "sha256"]


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class FileSet:
    """Files written into ``root`` by one export run (paths relative to root)."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.written: list[Path] = []
        self.made_dirs: list[Path] = []

    def path(self, rel: str) -> Path:
        p = self.root / rel
        d = p.parent
        missing = []
        while not d.exists():
            missing.append(d)
            d = d.parent
        for m in reversed(missing):
            m.mkdir()
            self.made_dirs.append(m)
        return p

    def tmp(self, rel: str) -> Path:
        p = self.path(rel)
        return p.with_name(f".{p.name}.part")

    def commit(self, rel: str, tmp: Path) -> Path:
        final = self.root / rel
        os.replace(tmp, final)
        self.written.append(final)
        return final

    def write_bytes(self, rel: str, data: bytes) -> Path:
        tmp = self.tmp(rel)
        tmp.write_bytes(data)
        return self.commit(rel, tmp)

    def rollback(self) -> None:
        for p in self.written:
            p.unlink(missing_ok=True)
        for p in self.root.rglob(".*.part"):
            p.unlink(missing_ok=True)
        for d in reversed(self.made_dirs):
            try:
                d.rmdir()
            except OSError:
                pass
        self.written.clear()
