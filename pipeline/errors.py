"""One exception hierarchy for the whole pipeline.

Every error carries the offending object (``obj``) so callers and tests can inspect it; the CLI turns
any :class:`PipelineError` into a one-line message (exit status 2, or 1 for :class:`CheckError`).
"""
from __future__ import annotations

import errno

from typing import Any

__all__ = [
    "WRITE_ERRNOS",
    "PipelineError",
    "SpecError",
    "RegionError",
    "KinematicsError",
    "InfeasibleError",
    "FabricationError",
    "CheckError",
    "NotCertifiedError",
]


class PipelineError(Exception):
    """Base of every error the pipeline raises on purpose."""

    exit_code = 2

    def __init__(self, message: str, obj: Any = None):
        super().__init__(message)
        self.message = message
        self.obj = obj


class SpecError(PipelineError):
    """Bad input in a spec file: names the file and the field path."""

    def __init__(self, file: Any, path: str, message: str, obj: Any = None):
        self.file = str(file)
        self.path = path
        text = f"{self.file}: {path}: {message}" if path else f"{self.file}: {message}"
        super().__init__(text, obj)
        self.detail = message


class FabricationError(SpecError):
    """Impossible fabrication parameters, refused before any CAD runs."""


class RegionError(PipelineError):
    """A tolerance region or field that is not well formed (message starts with its sub-path)."""


class KinematicsError(PipelineError):
    """A mechanism that cannot be assembled or solved; ``links`` names the links involved."""

    def __init__(self, message: str, links: Any = ()):
        super().__init__(message, links)
        self.links = tuple(links)


class InfeasibleError(PipelineError):
    """No pose satisfies the constraints; ``obj`` holds the constraint and how close the best came."""


class CheckError(PipelineError):
    """A clearance or interference check failed (exit status 1)."""

    exit_code = 1


class NotCertifiedError(PipelineError):
    """The search stopped before certifying the optimum and a certified one was required (exit 3)."""

    exit_code = 3


#: Failures of the environment rather than of the input (disk full, read-only, no permission, quota,
#: name too long): the CLI and the build turn them into one line, exit 2.
WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT, errno.EIO,
                          errno.EFBIG, errno.ENAMETOOLONG})
