"""A sweep's results on disk: written incrementally and atomically, resumable, compacted at the end.

While a sweep runs, finished rows are buffered and written every ``flush_rows`` rows or ``flush_s``
seconds as a Parquet part file ``DIR/.parts/part-NNNNNN.parquet`` (written beside, then renamed into
place: a part is whole or absent). One sweep at a time holds ``DIR/.parts/lock`` (``flock``). At the end
the parts, and the previous ``results.parquet`` when resuming, are merged (one row per variant, in
variant order) into ``results.parquet`` and ``results.csv``, each renamed into place, and the parts are
removed. A killed sweep therefore loses at most the rows of one unflushed buffer; ``--resume`` reads the
variants already recorded and runs only the others.
"""
from __future__ import annotations

import fcntl
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any, Iterable

from ..errors import PipelineError
from .evaluate import METRICS

__all__ = ["ResultStore", "read_results", "RESULTS", "CSV", "META"]

RESULTS, CSV, META, PARTS = "results.parquet", "results.csv", "sweep.json", ".parts"
_TYPES = {"variant": "int64", "objective": "float64", "lower_bound": "float64", "certified": "bool",
          "gap": "float64", "boxes": "int64", "error": "string", "seconds": "float64"}


def _pa():
    import pyarrow as pa

    return pa


def _arrow_type(name: str):
    pa = _pa()
    return {"int": pa.int64(), "int64": pa.int64(), "float": pa.float64(), "float64": pa.float64(),
            "bool": pa.bool_(), "string": pa.string()}[name]


def rows_table(rows: list[dict], types: dict[str, str]):
    """An Arrow table of ``rows``: known columns with their declared types, others inferred."""
    pa = _pa()
    names: list[str] = []
    for r in rows:
        for k in r:
            if k not in names:
                names.append(k)
    cols, fields = [], []
    for n in names:
        vals = [r.get(n) for r in rows]
        t = types.get(n) or _TYPES.get(n)
        arr = pa.array(vals, type=_arrow_type(t)) if t else pa.array(vals)
        cols.append(arr)
        fields.append(pa.field(n, arr.type))
    return pa.Table.from_arrays(cols, schema=pa.schema(fields))


def _ordered(table, axis_paths: Iterable[str]):
    """Columns in a stable order: variant, the axes, the metrics, then the others as they appeared."""
    first = ["variant", *axis_paths, *METRICS]
    names = [n for n in first if n in table.column_names]
    names += [n for n in table.column_names if n not in names]
    return table.select(names)


def _atomic(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_results(out: str | Path):
    """The finished ``results.parquet`` of a sweep directory as an Arrow table."""
    import pyarrow.parquet as pq

    return pq.read_table(Path(out) / RESULTS)


class ResultStore:
    """Rows of one sweep in ``out``; ``meta`` identifies the sweep (its ``digest`` must match to resume)."""

    def __init__(self, out: str | Path, meta: dict, *, resume: bool, types: dict[str, str],
                 flush_rows: int = 512, flush_s: float = 2.0):
        self.out = Path(out)
        self.parts = self.out / PARTS
        self.meta = dict(meta)
        self.types = dict(types)
        self.flush_rows, self.flush_s = flush_rows, flush_s
        self.buffer: list[dict] = []
        self.last_flush = time.monotonic()
        self.out.mkdir(parents=True, exist_ok=True)
        unfinished = self.parts.is_dir() and any(self.parts.glob("part-*.parquet"))
        old = self._read_meta(self.parts / META) if unfinished else self._read_meta(self.out / META)
        if unfinished and not resume:
            raise PipelineError(f"{self.out}: holds an unfinished sweep ({self._count_parts()} rows): "
                                f"run with --resume to continue it, or remove {self.parts}", obj=self.out)
        self.resumed = bool(resume and old is not None)
        if self.resumed and old.get("digest") != meta.get("digest"):
            raise PipelineError(f"{self.out}: --resume: the results there are of another sweep (the sweep file, "
                                "its base spec or its CSV changed); run without --resume to start again",
                                obj=self.out)
        self.parts.mkdir(exist_ok=True)
        self._lock = open(self.parts / "lock", "w")
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            self._lock.close()
            raise PipelineError(f"{self.out}: another sweep is writing there", obj=self.out) from e
        if not self.resumed:  # a fresh start: parts of an older run of another sweep go
            for p in self.parts.glob("part-*"):
                p.unlink()
        _atomic(self.parts / META, lambda p: p.write_text(json.dumps(self.meta, indent=1)))
        self.seq = 1 + max((int(p.stem.split("-")[1]) for p in self.parts.glob("part-*.parquet")), default=-1)

    @staticmethod
    def _read_meta(path: Path) -> dict | None:
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            return None

    def _count_parts(self) -> int:
        import pyarrow.parquet as pq

        return sum(pq.read_metadata(p).num_rows for p in self.parts.glob("part-*.parquet"))

    def done(self, total: int) -> bytearray:
        """``done[i]`` is 1 for each variant already recorded (resume); all 0 for a fresh sweep."""
        import pyarrow.parquet as pq

        done = bytearray(total)
        if not self.resumed:
            return done
        files = sorted(self.parts.glob("part-*.parquet"))
        if (self.out / RESULTS).exists():
            files.append(self.out / RESULTS)
        for f in files:
            for v in pq.read_table(f, columns=["variant"]).column("variant").to_pylist():
                if 0 <= v < total:
                    done[v] = 1
        return done

    def add(self, row: dict[str, Any]) -> None:
        self.buffer.append(row)
        if len(self.buffer) >= self.flush_rows or time.monotonic() - self.last_flush >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as one part file (whole or not at all)."""
        import pyarrow.parquet as pq

        self.last_flush = time.monotonic()
        if not self.buffer:
            return
        table = rows_table(self.buffer, self.types)
        _atomic(self.parts / f"part-{self.seq:06d}.parquet", lambda p: pq.write_table(table, p))
        self.seq += 1
        self.buffer = []

    def finish(self, axis_paths: Iterable[str], meta: dict) -> Any:
        """Merge everything into results.parquet and results.csv; returns the merged table."""
        import numpy as np
        import pyarrow.compute as pc
        import pyarrow.csv as pcsv
        import pyarrow.parquet as pq

        pa = _pa()
        self.flush()
        files = sorted(self.parts.glob("part-*.parquet"))
        if self.resumed and (self.out / RESULTS).exists():
            files.insert(0, self.out / RESULTS)  # earlier rows first: they win over any duplicate
        tables = [pq.read_table(f) for f in files]
        if tables:
            table = pa.concat_tables(tables, promote_options="permissive")
        else:
            table = rows_table([{"variant": 0}], {}).slice(0, 0)
        del tables
        # one row per variant, in variant order (a stable sort keeps the first of duplicates first)
        table = table.take(pc.sort_indices(table, sort_keys=[("variant", "ascending")]))
        v = table.column("variant").to_numpy()
        keep = np.ones(len(v), bool)
        keep[1:] = v[1:] != v[:-1]
        if not keep.all():
            table = table.filter(pa.array(keep))
        table = _ordered(table, axis_paths)
        _atomic(self.out / RESULTS, lambda p: pq.write_table(table, p))
        _atomic(self.out / CSV, lambda p: pcsv.write_csv(table, p))
        _atomic(self.out / META, lambda p: p.write_text(json.dumps({**self.meta, **meta}, indent=1)))
        self.close()
        shutil.rmtree(self.parts, ignore_errors=True)
        return table

    def close(self) -> None:
        if not self._lock.closed:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
