"""The sweep file: a base spec and axes over its fields, validated strictly.

```yaml
name: fourbar_crank            # optional, defaults to the file stem
base: ../fourbar.yaml          # the base spec, relative to this file
grid:                          # a full grid, the first axis slowest
  links.crank.length: [18, 20, 22]
  process.tolerance.box: [[0.10, 0.025], [0.05, 0.05]]
samples: {n: 500, seed: 1, method: lhs, ranges: {links.coupler.length: [50, 60]}}   # or method: random
csv: variants.csv              # one column per path, one row per variant
gap: 1.0e-6                    # the optimizer's relative gap for every variant
time_limit: 120                # seconds per variant (as pipeline optimize --time-limit); then certified: false
evaluators: [mypkg.accuracy:evaluate]   # optional per-variant columns: fn(mech, result) -> {column: value}
pareto: [objective, support_volume]     # columns of the report's Pareto front (all minimized; {col: max})
best: {k: 3, by: objective}    # the report's best variants (and `--build K` builds them)
```

``grid``, ``samples`` and ``csv`` combine as a product, in the order they appear in the file (the first
slowest). Every path must reach into the base spec's data (``links.crank.length``, ``process.bed[0]``);
its last key may be new. Errors are one line naming the sweep file and the field.
"""
from __future__ import annotations

import csv
import difflib
import hashlib
import importlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ..errors import SpecError
from ..spec_schema import _NAME_RE, NAME_MAX_CHARS, _short

__all__ = ["Sweep", "Axis", "load_sweep", "parse_path", "resolve_evaluator", "KEYS"]

KEYS = ("name", "base", "grid", "samples", "csv", "gap", "time_limit", "evaluators", "pareto", "best")
SAMPLE_KEYS = ("n", "seed", "method", "ranges")
METHODS = ("random", "lhs")
_SEG_RE = re.compile(r"([^.\[\]]+)((?:\[\d+\])*)")


@dataclass(frozen=True)
class Axis:
    """One block of the product: ``grid`` (one path), ``samples`` or ``csv`` (one or more paths)."""

    kind: str                   # "grid" | "samples" | "csv"
    paths: tuple[str, ...]
    size: int
    values: tuple = ()          # grid: the values
    n: int = 0                  # samples
    seed: int = 0
    method: str = "lhs"
    ranges: tuple = ()          # samples: ((lo, hi), ...) per path
    csv_path: Path | None = None
    column_types: tuple = ()    # per path: "int" | "float" | "bool" | "string"


@dataclass(frozen=True)
class Sweep:
    file: str                   # as given, for messages
    source: Path
    name: str
    base: Path
    base_data: dict
    axes: tuple[Axis, ...]
    gap: float = 1e-6
    time_limit: float = 120.0
    evaluators: tuple[str, ...] = ()
    pareto: tuple[tuple[str, str], ...] = ()   # (column, "min" | "max")
    best_k: int = 3
    best_by: str = "objective"
    digest: str = ""            # sha256 over the sweep file, the base spec and any CSV file

    @property
    def paths(self) -> tuple[str, ...]:
        return tuple(p for a in self.axes for p in a.paths)

    @property
    def size(self) -> int:
        return math.prod(a.size for a in self.axes)

    def column_types(self) -> dict[str, str]:
        return {p: t for a in self.axes for p, t in zip(a.paths, a.column_types)}


# --------------------------------------------------------------------------------------- paths
def parse_path(path: str) -> tuple:
    """``"links.crank.length"`` -> ``("links", "crank", "length")``; ``"process.bed[0]"`` -> ``(..., "bed", 0)``."""
    if not isinstance(path, str) or not path:
        raise ValueError("a path is a dotted string such as links.crank.length")
    out: list = []
    for part in path.split("."):
        m = _SEG_RE.fullmatch(part)
        if not m:
            raise ValueError(f"'{path}' is not a dotted path (such as links.crank.length or process.bed[0])")
        out.append(m.group(1))
        out.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return tuple(out)


def _fmt(keys: tuple) -> str:
    s = ""
    for k in keys:
        s += f"[{k}]" if isinstance(k, int) else (f".{k}" if s else str(k))
    return s


def check_path(data: Any, keys: tuple) -> str | None:
    """Why ``keys`` cannot be set in ``data`` (None when it can: every parent exists, the last key may be new)."""
    node = data
    for depth, k in enumerate(keys):
        last = depth == len(keys) - 1
        where = _fmt(keys[:depth]) or "the spec"
        if isinstance(k, int):
            if not isinstance(node, list):
                return f"{where} is not a list"
            if k >= len(node):
                return f"{where} has {len(node)} items (index {k} is out of range)"
            node = node[k]
            continue
        if not isinstance(node, dict):
            return f"{where} is not a mapping"
        if k not in node:
            if last:
                return None
            close = difflib.get_close_matches(k, [str(x) for x in node], n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else f" (it has: {', '.join(map(str, node))})"
            return f"{where} has no '{k}'{hint}"
        node = node[k]
        if node is None and not last:  # `A: {}` written as `A:` reads as None: a mapping to fill
            return None
    return None


def set_path(data: dict, keys: tuple, value: Any) -> None:
    """Set ``keys`` in ``data`` in place (parents checked by :func:`check_path`; under a None parent, as
    ``A:`` for ``A: {}``, the mappings are made)."""
    node = data
    for k in keys[:-1]:
        nxt = node.get(k) if isinstance(node, dict) else node[k]
        if nxt is None:
            nxt = node[k] = {}
        node = nxt
    node[keys[-1]] = value


# ------------------------------------------------------------------------------------- values
def column_type(values) -> str:
    """The result column type for an axis's values: int, float, bool, or string (others as JSON text)."""
    kinds = set()
    for v in values:
        if isinstance(v, bool):
            kinds.add("bool")
        elif isinstance(v, int):
            kinds.add("int")
        elif isinstance(v, float):
            kinds.add("float")
        else:
            kinds.add("string")
    if kinds <= {"int"}:
        return "int" if kinds else "string"
    if kinds <= {"int", "float"}:
        return "float"
    if kinds == {"bool"}:
        return "bool"
    return "string"


def column_value(v: Any, typ: str) -> Any:
    """How an axis value appears in the results: numbers as numbers, a string as is, others as JSON text."""
    if typ == "float":
        return float(v)
    if typ in ("int", "bool"):
        return v
    return v if isinstance(v, str) else json.dumps(v, separators=(", ", ": "))


def csv_cell(text: str) -> Any:
    """A CSV cell's value: JSON when it parses (numbers, lists, mappings, true/false), else the text."""
    try:
        return json.loads(text)
    except ValueError:
        return text


# ------------------------------------------------------------------------------------ loading
class _Check:
    def __init__(self, file: str):
        self.file = file

    def fail(self, path: str, message: str, cause: BaseException | None = None):
        err = SpecError(self.file, path, message)
        if cause is not None:
            raise err from cause
        raise err

    def keys(self, where: str, obj: Any, allowed: tuple) -> dict:
        if not isinstance(obj, dict):
            self.fail(where, f"expected a mapping (got {_short(obj)})")
        for k in obj:
            if k not in allowed:
                close = difflib.get_close_matches(str(k), allowed, n=1)
                hint = f"did you mean '{close[0]}'?" if close else f"must be one of {', '.join(allowed)}"
                self.fail(where, f"unknown key '{k}' ({hint})")
        return obj

    def number(self, where: str, v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            self.fail(where, f"expected a finite number (got {_short(v)})")
        return float(v)

    def integer(self, where: str, v: Any, lo: int) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            self.fail(where, f"expected an integer >= {lo} (got {_short(v)})")
        return v

    def path(self, where: str, path: Any, base: dict) -> tuple:
        try:
            keys = parse_path(path)
        except ValueError as e:
            self.fail(where, str(e), cause=e)
        why = check_path(base, keys)
        if why is not None:
            self.fail(where, f"not a field of the base spec: {why}")
        if not _exists(base, keys):  # a new last key: the spec must know it (a typo fails here, not per variant)
            self.new_key(where, base, keys)
        return keys

    def new_key(self, where: str, base: dict, keys: tuple) -> None:
        import copy

        from ..spec import load_spec_data

        trial = copy.deepcopy(base)
        set_path(trial, keys, None)
        try:
            load_spec_data(trial, "trial")
        except SpecError as e:
            if e.detail.startswith("unknown key"):  # the base is valid: the key is the one added
                self.fail(where, f"not a field of a spec: {e.path}: {e.detail}")


def _exists(data: Any, keys: tuple) -> bool:
    node = data
    for k in keys:
        if isinstance(k, int):
            if not isinstance(node, list) or k >= len(node):
                return False
        elif not isinstance(node, dict) or k not in node:
            return False
        node = node[k]
    return True


def _file(check: _Check, where: str, v: Any, folder: Path) -> Path:
    if not isinstance(v, str) or not v:
        check.fail(where, f"expected a file path (got {_short(v)})")
    p = Path(v)
    return p if p.is_absolute() else folder / p


def _grid(check: _Check, grid: Any, base: dict) -> list[Axis]:
    if not isinstance(grid, dict) or not grid:
        check.fail("grid", f"expected a mapping of dotted paths to lists of values (got {_short(grid)})")
    axes = []
    for path, values in grid.items():
        where = f"grid.{path}"
        check.path(where, path, base)
        if not isinstance(values, list) or not values:
            check.fail(where, f"expected a non-empty list of values (got {_short(values)})")
        axes.append(Axis("grid", (path,), len(values), values=tuple(values), column_types=(column_type(values),)))
    return axes


def _samples(check: _Check, s: Any, base: dict) -> Axis:
    check.keys("samples", s, SAMPLE_KEYS)
    for k in ("n", "ranges"):
        if k not in s:
            check.fail(f"samples.{k}", "required but missing")
    n = check.integer("samples.n", s["n"], 1)
    seed = check.integer("samples.seed", s.get("seed", 0), 0)
    method = s.get("method", "lhs")
    if method not in METHODS:
        check.fail("samples.method", f"'{method}' is not a valid option, must be one of {', '.join(METHODS)}")
    ranges = s["ranges"]
    if not isinstance(ranges, dict) or not ranges:
        check.fail("samples.ranges", f"expected a mapping of dotted paths to [low, high] (got {_short(ranges)})")
    paths, bounds = [], []
    for path, rng in ranges.items():
        where = f"samples.ranges.{path}"
        check.path(where, path, base)
        if not isinstance(rng, list) or len(rng) != 2:
            check.fail(where, f"expected [low, high] (got {_short(rng)})")
        lo, hi = check.number(f"{where}[0]", rng[0]), check.number(f"{where}[1]", rng[1])
        if not lo < hi:
            check.fail(where, f"low must be < high (got [{lo:g}, {hi:g}])")
        paths.append(path)
        bounds.append((lo, hi))
    return Axis("samples", tuple(paths), n, n=n, seed=seed, method=method, ranges=tuple(bounds),
                column_types=("float",) * len(paths))


def _csv(check: _Check, where: str, path: Path, base: dict, digest) -> Axis:
    """Check the CSV file in one streaming pass: header paths, row lengths, empty cells, column types."""
    try:
        f = open(path, newline="", encoding="utf-8")
    except OSError as e:
        check.fail(where, f"cannot read {path}: {e.strerror or e}", cause=e)
    with f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except StopIteration:
            check.fail(where, f"{path} is empty (expected a header of dotted paths)")
        except (csv.Error, UnicodeDecodeError) as e:
            check.fail(where, f"{path}: {e}", cause=e)
        header = [h.strip() for h in header]
        for i, h in enumerate(header):
            check.path(f"{where}: {path} column {i + 1}", h, base)
            if h in header[:i]:
                check.fail(where, f"{path}: column '{h}' given twice")
        kinds: list[set] = [set() for _ in header]
        rows = 0
        try:
            for row in reader:
                if not row:
                    continue
                line = reader.line_num
                if len(row) != len(header):
                    check.fail(where, f"{path} line {line}: {len(row)} cells, the header has {len(header)}")
                for i, cell in enumerate(row):
                    if not cell.strip():
                        check.fail(where, f"{path} line {line}, column '{header[i]}': empty cell")
                    kinds[i].add(column_type([csv_cell(cell)]))
                rows += 1
        except (csv.Error, UnicodeDecodeError) as e:
            check.fail(where, f"{path}: {e}", cause=e)
    if not rows:
        check.fail(where, f"{path} has a header but no variants")
    digest.update(path.read_bytes())
    types = tuple("int" if k <= {"int"} else "float" if k <= {"int", "float"} else "bool" if k == {"bool"}
                  else "string" for k in kinds)
    return Axis("csv", tuple(header), rows, csv_path=path, column_types=types)


def resolve_evaluator(ref: str) -> Callable:
    """``"package.module:function"`` -> the function (raises ValueError saying why not)."""
    if not isinstance(ref, str) or ref.count(":") != 1:
        raise ValueError(f"expected 'package.module:function' (got {_short(ref)})")
    mod, fn = ref.split(":")
    try:
        obj = getattr(importlib.import_module(mod), fn)
    except ImportError as e:
        raise ValueError(f"cannot import {mod}: {e}") from e
    except AttributeError as e:
        raise ValueError(f"{mod} has no '{fn}'") from e
    if not callable(obj):
        raise ValueError(f"{ref} is not callable")
    return obj


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate the sweep file at ``path`` (and its base spec); raises one-line SpecErrors."""
    from ..spec import _parse, _read_bounded, load_spec

    source = Path(path)
    file = str(path)
    check = _Check(file)
    data = _read_bounded(source, file)  # the spec's bounds: a regular file, at most MAX_SPEC_BYTES
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SpecError(file, "", f"not UTF-8 text (byte {e.start})") from e
    raw = _parse(file, text)
    if raw is None:
        check.fail("", "empty sweep file (expected a mapping with base and grid, samples or csv)")
    check.keys("", raw, KEYS)
    digest = hashlib.sha256(data)
    name = raw.get("name", source.stem)
    if not isinstance(name, str) or not _NAME_RE.match(name) or len(name) > NAME_MAX_CHARS:
        check.fail("name", f"{_short(name)} is not a safe name of at most {NAME_MAX_CHARS} characters "
                   "(letters, digits, '_' and '-' only)" + ("" if "name" in raw else "; give name:"))
    if "base" not in raw:
        check.fail("base", "required but missing (the base spec, relative to this file)")
    base = _file(check, "base", raw["base"], source.parent)
    try:
        mech = load_spec(base)
    except SpecError as e:
        raise SpecError(file, "base", str(e), obj=e) from e
    digest.update(base.read_bytes())
    base_data = mech.raw
    axes: list[Axis] = []
    for key in raw:
        if key == "grid":
            axes.extend(_grid(check, raw["grid"], base_data))
        elif key == "samples":
            axes.append(_samples(check, raw["samples"], base_data))
        elif key == "csv":
            axes.append(_csv(check, "csv", _file(check, "csv", raw["csv"], source.parent), base_data, digest))
    if not axes:
        check.fail("", "give grid, samples or csv (the variants)")
    seen: dict[tuple, str] = {}
    for a in axes:
        for p in a.paths:
            keys = parse_path(p)
            for other, op in seen.items():
                n = min(len(other), len(keys))
                if other[:n] == keys[:n]:
                    check.fail(a.kind if a.kind != "grid" else f"grid.{p}",
                               f"'{p}' overlaps '{op}' (each field is set by one axis)")
            seen[keys] = p
    gap = raw.get("gap", 1e-6)
    if isinstance(gap, bool) or not isinstance(gap, (int, float)) or not 0 < gap < 1:
        check.fail("gap", f"must be in (0, 1) (got {_short(gap)})")
    time_limit = raw.get("time_limit", 120.0)
    if isinstance(time_limit, bool) or not isinstance(time_limit, (int, float)) or not 0 < time_limit <= 86400:
        check.fail("time_limit", f"must be in (0, 86400] seconds (got {_short(time_limit)})")
    evaluators = raw.get("evaluators", [])
    if not isinstance(evaluators, list):
        check.fail("evaluators", f"expected a list of 'package.module:function' (got {_short(evaluators)})")
    for i, ref in enumerate(evaluators):
        try:
            resolve_evaluator(ref)
        except ValueError as e:
            check.fail(f"evaluators[{i}]", str(e), cause=e)
    pareto = _pareto(check, raw.get("pareto", []))
    best = check.keys("best", raw.get("best", {}), ("k", "by"))
    k = check.integer("best.k", best.get("k", 3), 0)
    by = best.get("by", "objective")
    if not isinstance(by, str) or not by:
        check.fail("best.by", f"expected a column name (got {_short(by)})")
    return Sweep(file=file, source=source, name=name, base=base, base_data=base_data, axes=tuple(axes),
                 gap=float(gap), time_limit=float(time_limit), evaluators=tuple(evaluators), pareto=pareto, best_k=k, best_by=by,
                 digest=digest.hexdigest())


def _pareto(check: _Check, p: Any) -> tuple[tuple[str, str], ...]:
    if isinstance(p, list):
        p = {c: "min" for c in p}
    if not isinstance(p, dict):
        check.fail("pareto", f"expected a list of columns or {{column: min | max}} (got {_short(p)})")
    out = []
    for c, sense in p.items():
        if not isinstance(c, str) or not c:
            check.fail("pareto", f"expected column names (got {_short(c)})")
        if sense not in ("min", "max"):
            check.fail(f"pareto.{c}", f"'{sense}' is not a valid option, must be one of min, max")
        out.append((c, sense))
    if len(out) == 1:
        check.fail("pareto", "a Pareto front needs at least two columns")
    return tuple(out)
