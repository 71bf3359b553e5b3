"""One variant, evaluated where it runs (this process, a pool worker or a Dask worker).

A :class:`Task` carries spec data (plain dicts and lists), never OCCT or numpy objects: it pickles small
and the same way to every backend. The result is a flat dict of columns; a variant that is not a valid
spec, or that no pose satisfies, is a row with its one-line ``error``, not an exception.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from ..errors import PipelineError

__all__ = ["Task", "evaluate", "optimize_variant", "METRICS"]

METRICS = ("objective", "lower_bound", "certified", "gap", "boxes", "error", "seconds")
"""The columns every row has after its axis columns (``constraint.*``, ``variability.*`` and the
evaluators' columns follow)."""


@dataclass(frozen=True)
class Task:
    index: int
    data: dict                  # the variant's spec data
    source: str                 # the base spec's path (names the mechanism, anchors relative paths)
    label: str                  # what its error messages start with: "<sweep file>: variant <i>"
    gap: float
    time_limit: float = 120.0
    evaluators: tuple[str, ...] = ()


def optimize_variant(mech, gap: float, time_limit: float = 120.0):
    """The certified pose of one variant: the same call as ``pipeline optimize SPEC --gap G --time-limit S``
    (the links the spec puts in one layer are passed in as data, as that command does)."""
    from ..accuracy import objective_clearances
    from ..layers import same_layer_pairs
    from ..optimizer import optimize

    # workers=1: the sweep runs the variants in parallel already (one process per core); the
    # optimizer's own box pool would multiply the processes
    return optimize(mech, gap=gap, same_layer=same_layer_pairs(mech), time_limit=time_limit, workers=1,
                    clearance=objective_clearances(mech))


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


def evaluate(task: Task) -> dict[str, Any]:
    """The result columns of one variant (without its axis columns, which the driver adds)."""
    from ..spec import load_spec_data
    from .spec import resolve_evaluator

    t0 = time.perf_counter()
    row: dict[str, Any] = {**dict.fromkeys(METRICS), "error": ""}
    try:
        mech = load_spec_data(task.data, task.source, file=task.label)
        res = optimize_variant(mech, task.gap, task.time_limit)
        js = res.to_json()
        o = js["objective"]
        row.update(objective=float(o["value"]), lower_bound=float(o["lower_bound"]),
                   certified=bool(o["certified"]), gap=float(o["gap"]), boxes=int(js["search"]["boxes"]))
        for name, c in js["constraints"].items():
            row[f"constraint.{name}"] = float(c["value"])
        for name, link in js["links"].items():
            row[f"variability.{name}"] = float(link["variability"])
        for ref in task.evaluators:
            extra = resolve_evaluator(ref)(mech, res)
            clash = [k for k in extra if k in row]
            if clash:
                raise PipelineError(f"{task.label}: evaluator {ref}: column '{clash[0]}' is already a result column")
            row.update(extra)
    except PipelineError as err:
        row["error"] = _one_line(err)
    row["seconds"] = time.perf_counter() - t0
    return row
