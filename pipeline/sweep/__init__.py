"""Design sweeps: a base spec, axes over its fields, every variant's certified pose in one table.

``pipeline sweep SWEEP.yaml`` (:func:`run_sweep`): variants from a grid, seeded random or Latin-hypercube
samples, or a CSV file (:mod:`.spec`, :mod:`.variants`), each validated like a spec and optimized
(:mod:`.evaluate`) sequentially, on a local process pool or on Dask (:mod:`.run`), into
``results.parquet`` / ``results.csv`` written incrementally and atomically (:mod:`.results`), and a
self-contained ``sweep.html`` (:mod:`.report`).
"""
from __future__ import annotations

from .run import Dask, Pool, Sequential, SweepSummary, make_backend, run_sweep
from .spec import Sweep, load_sweep

__all__ = ["run_sweep", "load_sweep", "Sweep", "SweepSummary", "Sequential", "Pool", "Dask", "make_backend"]
