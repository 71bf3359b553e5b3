"""A sweep's variants, generated one at a time (memory stays flat however many there are).

Variant ``i`` is the ``i``-th point of the product of the sweep's axes in file order, the first axis
slowest. Samples are reproducible from their seed: ``random`` draws uniformly in each range, ``lhs``
(Latin hypercube) puts exactly one sample in each of ``n`` equal strata of every range.
"""
from __future__ import annotations

import copy
import csv
from dataclasses import dataclass
from typing import Any, Iterator

import numpy as np

from .spec import Axis, Sweep, column_value, csv_cell, parse_path, set_path

__all__ = ["Variant", "variants", "axis_points", "sample_points"]


@dataclass(frozen=True)
class Variant:
    index: int
    overrides: tuple[tuple[str, Any], ...]   # (dotted path, value), in axis order

    def columns(self, types: dict[str, str]) -> dict[str, Any]:
        """The variant's axis columns as they appear in the results."""
        return {p: column_value(v, types[p]) for p, v in self.overrides}

    def data(self, base: dict) -> dict:
        """The variant's spec data: a copy of ``base`` with every override set."""
        out = copy.deepcopy(base)
        for p, v in self.overrides:
            set_path(out, parse_path(p), copy.deepcopy(v))
        return out


def sample_points(axis: Axis) -> np.ndarray:
    """The ``n`` x ``len(paths)`` sample matrix of a ``samples`` axis, from its seed."""
    rng = np.random.default_rng(axis.seed)
    d = len(axis.paths)
    if axis.method == "lhs":
        strata = np.stack([rng.permutation(axis.n) for _ in range(d)], axis=1)
        u = (strata + rng.random((axis.n, d))) / axis.n
    else:
        u = rng.random((axis.n, d))
    lo = np.array([r[0] for r in axis.ranges])
    hi = np.array([r[1] for r in axis.ranges])
    return lo + u * (hi - lo)


def axis_points(axis: Axis) -> Iterator[tuple[tuple[str, Any], ...]]:
    """The points of one axis, in order, each as ((path, value), ...)."""
    if axis.kind == "grid":
        for v in axis.values:
            yield ((axis.paths[0], v),)
    elif axis.kind == "samples":
        for row in sample_points(axis):
            yield tuple((p, float(x)) for p, x in zip(axis.paths, row))
    else:
        with open(axis.csv_path, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            next(reader)
            for row in reader:
                if row:
                    yield tuple((p, csv_cell(c)) for p, c in zip(axis.paths, row))
    return


def _product(axes: tuple[Axis, ...]) -> Iterator[tuple]:
    if not axes:
        yield ()
        return
    for head in axis_points(axes[0]):
        for rest in _product(axes[1:]):
            yield head + rest


def variants(sweep: Sweep, skip=None) -> Iterator[Variant]:
    """Every variant of ``sweep`` in order; ``skip(i)`` true leaves variant ``i`` out (resume)."""
    for i, ov in enumerate(_product(sweep.axes)):
        if skip is None or not skip(i):
            yield Variant(i, ov)
