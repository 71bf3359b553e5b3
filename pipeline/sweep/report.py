"""``sweep.html``: one self-contained page (plots embedded) to pick the best variant of a sweep.

Sections: a summary; the objective against each axis; the Pareto front of the columns the sweep names
(any numeric result columns, each minimized or maximized); the best variants by a column, linked to
their builds; the errors, grouped by message. Also :func:`build_best`, the full builds of the best K.
"""
from __future__ import annotations

import json
import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .results import META, read_results
from .spec import Sweep

__all__ = ["write_sweep_report", "pareto_front", "best_rows", "build_best", "numeric_column", "SECTIONS"]

SECTIONS = ("summary", "axes", "pareto", "best", "errors")
MAX_AXES_PLOTTED = 8


def pareto_front(values: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated rows of ``values`` (n x d, every column minimized; NaN rows excluded)."""
    values = np.asarray(values, float)
    ok = np.flatnonzero(np.all(np.isfinite(values), axis=1))
    order = ok[np.lexsort(values[ok].T[::-1])]  # by the first column, ties by the next ones
    front: list[int] = []
    fv = np.empty((0, values.shape[1]))
    for i in order:
        v = values[i]
        if len(fv) and np.any(np.all(fv <= v, axis=1)):  # dominated (or equal) by one already on the front
            continue
        front.append(int(i))
        fv = np.vstack([fv, v])
    return np.array(front, dtype=int)


def numeric_column(table, name: str) -> np.ndarray | None:
    """A numeric column as float (None -> NaN), or None when absent or not numeric."""
    import pyarrow as pa

    if name not in table.column_names:
        return None
    col = table.column(name)
    if not (pa.types.is_integer(col.type) or pa.types.is_floating(col.type) or pa.types.is_boolean(col.type)):
        return None
    return col.cast(pa.float64()).fill_null(float("nan")).to_numpy()


def best_rows(table, by: str, k: int) -> list[int]:
    """Row indices of the ``k`` rows without error with the smallest ``by`` (variant order breaks ties)."""
    vals = numeric_column(table, by)
    if vals is None:
        return []
    err = table.column("error").to_pylist() if "error" in table.column_names else [""] * len(vals)
    ok = np.flatnonzero(np.isfinite(vals) & np.array([not e for e in err], bool))
    return [int(i) for i in ok[np.argsort(vals[ok], kind="stable")][:k]]


def _strip_label(msg: str) -> str:
    """An error without its '<sweep file>: variant <i>: ' prefix, to group equal causes."""
    return re.sub(r"^.*?: variant \d+: ", "", msg)


def build_best(sweep: Sweep, table, out: Path, k: int, by: str, *, quiet: bool = True) -> dict[int, dict]:
    """Fully build the best ``k`` variants by ``by`` into ``out/builds/v<i>/`` (their specs in ``out/variants/``)."""
    import yaml

    from ..build import build
    from ..errors import PipelineError
    from .variants import variants

    rows = best_rows(table, by, k)
    wanted = {int(table.column("variant")[i].as_py()) for i in rows}
    results: dict[int, dict] = {}
    if not wanted:
        return results
    (out / "variants").mkdir(parents=True, exist_ok=True)
    for v in variants(sweep):
        if v.index not in wanted:
            continue
        data = v.data(sweep.base_data)
        data["name"] = f"{sweep.name}-v{v.index}"
        spec = out / "variants" / f"v{v.index}.yaml"
        spec.write_text(f"# variant {v.index} of {sweep.file}: " + ", ".join(f"{p} = {json.dumps(x)}" for p, x in v.overrides)
                        + "\n" + yaml.safe_dump(data, sort_keys=False))
        try:
            s = build(spec, out=out / "builds" / f"v{v.index}", gap=sweep.gap, quiet=quiet)
            results[v.index] = {"exit_code": s.exit_code, "out": str(s.out)}
        except PipelineError as e:
            results[v.index] = {"exit_code": e.exit_code, "error": " ".join(str(e).split())}
        wanted.discard(v.index)
        if not wanted:
            break
    return results


def _fmt(x: Any) -> str:
    if x is None:
        return ""
    if isinstance(x, float):
        return f"{x:.6g}"
    return str(x)


def _axes_figure(table, paths: list[str], path: Path) -> bool:
    import pyarrow as pa

    from ..plots import _plt, _save

    y = numeric_column(table, "objective")
    if y is None or not np.isfinite(y).any() or not paths:
        return False
    plt = _plt()
    shown = paths[:MAX_AXES_PLOTTED]
    cols = min(3, len(shown))
    rows = (len(shown) + cols - 1) // cols
    fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    for ax, p in zip(axs.flat, shown):
        x = numeric_column(table, p)
        if x is not None and not pa.types.is_boolean(table.column(p).type):
            ax.scatter(x, y, s=8, alpha=0.6)
        else:
            labels = [str(v) for v in table.column(p).to_pylist()]
            cats = list(dict.fromkeys(labels))
            pos = np.array([cats.index(s) for s in labels], float)
            jitter = (np.random.default_rng(0).random(len(pos)) - 0.5) * 0.3
            ax.scatter(pos + jitter, y, s=8, alpha=0.6)
            ax.set_xticks(range(len(cats)))
            ax.set_xticklabels([c if len(c) <= 18 else c[:17] + "…" for c in cats], rotation=20, fontsize=7)
        ax.set_xlabel(p, fontsize=8)
        ax.set_ylabel("objective (mm)", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in list(axs.flat)[len(shown):]:
        ax.set_visible(False)
    fig.tight_layout()
    _save(fig, path)
    return True


def _pareto_figure(vals: np.ndarray, front: np.ndarray, names: list[str], path: Path) -> None:
    from ..plots import _plt, _save

    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ax.scatter(vals[:, 0], vals[:, 1], s=8, alpha=0.4, color="0.6", label="variants")
    f = front[np.argsort(vals[front, 0])]
    ax.plot(vals[f, 0], vals[f, 1], "o-", color="C3", ms=4, label="Pareto front" + (
        f" (over all {len(names)} columns)" if len(names) > 2 else ""))
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)


def write_sweep_report(out: str | Path, *, sweep: Sweep | None = None, table=None, by: str | None = None) -> Path:
    """Write ``out/sweep.html`` from the sweep's results (and ``sweep.json``); returns its path."""
    from ..document import Cell, Document, Image, Section, Table, to_html
    from ..report import _atomic_write

    out = Path(out)
    table = read_results(out) if table is None else table
    meta = json.loads((out / META).read_text()) if (out / META).exists() else {}
    paths = list(meta.get("paths", sweep.paths if sweep else ()))
    pareto = [tuple(p) for p in meta.get("pareto", sweep.pareto if sweep else ())]
    k = int(meta.get("best", {}).get("k", 3))
    by = by or meta.get("best", {}).get("by", "objective")
    name = meta.get("name", out.name)
    n = table.num_rows
    errors = table.column("error").to_pylist() if "error" in table.column_names else [""] * n
    n_err = sum(1 for e in errors if e)
    cert = table.column("certified").to_pylist() if "certified" in table.column_names else []
    obj = numeric_column(table, "objective")
    numbers: dict[str, Any] = {"variants": n, "errors": n_err, "certified": sum(1 for c in cert if c)}

    with tempfile.TemporaryDirectory() as d:
        img = Path(d)
        S = Section("summary", "Summary")
        S.blocks.append(f"{n} variants of {meta.get('base', '?')} over {', '.join(paths)}; {n - n_err} ran, "
                        f"{n_err} with errors, {numbers['certified']} certified (gap {meta.get('gap', '?')}). "
                        f"Run on {meta.get('backend', '?')} ({meta.get('workers', '?')} workers), last run "
                        f"{float(meta.get('seconds', 0)):.1f} s. Objective and bound as `pipeline optimize` "
                        "(no outline margin; a full build adds one, so its pose can differ slightly).")
        if obj is not None and np.isfinite(obj).any():
            i = int(np.nanargmin(obj))
            numbers["best_objective"] = float(obj[i])
            numbers["best_variant"] = int(table.column("variant")[i].as_py())
            S.blocks.append(f"Smallest objective {obj[i]:.6f} mm (variant {numbers['best_variant']}); "
                            f"largest {np.nanmax(obj):.6f} mm.")

        A = Section("axes", "Objective against each axis")
        if _axes_figure(table, paths, img / "axes.png"):
            A.blocks.append(Image("axes.png", "objective against each axis",
                                  "Each dot a variant that ran" + (f"; first {MAX_AXES_PLOTTED} axes" if len(paths) > MAX_AXES_PLOTTED else "")))
        else:
            A.blocks.append("No variant has an objective to plot.")

        P = Section("pareto", "Pareto front")
        if not pareto:
            P.blocks.append("The sweep names no Pareto columns (pareto: [column, column, ...] in the sweep file).")
        else:
            cols = [(c, s, numeric_column(table, c)) for c, s in pareto]
            missing = [c for c, _, v in cols if v is None]
            if missing:
                P.blocks.append(f"Not numeric result columns (so no front): {', '.join(missing)}. "
                                f"Columns: {', '.join(table.column_names)}.")
            else:
                vals = np.stack([v if s == "min" else -v for _, s, v in cols], axis=1)
                vals[np.array([bool(e) for e in errors], bool)] = np.nan
                front = pareto_front(vals)
                raw = np.stack([v for _, _, v in cols], axis=1)
                numbers["pareto"] = {"columns": [c for c, _, _ in cols], "size": len(front)}
                if len(front):
                    _pareto_figure(raw, front, [f"{c} ({s})" for c, s, _ in cols], img / "pareto.png")
                    P.blocks.append(Image("pareto.png", "Pareto front", f"{len(front)} non-dominated variants"))
                    order = front[np.argsort(raw[front, 0])]
                    P.blocks.append(Table(["variant", *paths, *[c for c, _, _ in cols]],
                                          [[Cell(_fmt(table.column(c)[int(i)].as_py())) for c in ["variant", *paths]]
                                           + [Cell(_fmt(float(raw[i, j])), key=f"pareto.{cols[j][0]}", value=float(raw[i, j]))
                                              for j in range(len(cols))] for i in order[:50]],
                                          caption="The front (first 50)"))
                else:
                    P.blocks.append("No variant has every Pareto column.")

        B = Section("best", f"Best variants by {by}")
        rows = best_rows(table, by, max(k, 10))
        if rows:
            head = ["variant", *paths, "objective", "lower_bound", "certified", "gap", *([by] if by not in ("objective",) else []), "build"]
            trs = []
            for i in rows:
                v = int(table.column("variant")[i].as_py())
                rep = out / "builds" / f"v{v}" / "report.html"
                cells = [Cell(_fmt(table.column(c)[i].as_py())) for c in ["variant", *paths]]
                cells += [Cell(_fmt(table.column(c)[i].as_py()), key=f"best.{c}", value=table.column(c)[i].as_py())
                          for c in ("objective", "lower_bound", "certified", "gap") if c in table.column_names]
                if by != "objective":
                    cells.append(Cell(_fmt(table.column(by)[i].as_py())))
                cells.append(Cell("report", href=f"builds/v{v}/report.html") if rep.exists() else Cell(""))
                trs.append(cells)
            B.blocks.append(Table(head, trs, caption=f"The {len(rows)} smallest by {by} among variants that ran; "
                                  "`pipeline sweep ... --build K` builds the best K into builds/"))
        else:
            B.blocks.append(f"No variant that ran has a numeric '{by}'.")

        E = Section("errors", "Errors")
        if n_err:
            groups: dict[str, list[int]] = {}
            var = table.column("variant").to_pylist()
            for v, e in zip(var, errors):
                if e:
                    groups.setdefault(_strip_label(e), []).append(v)
            E.blocks.append(Table(["variants", "count", "error"],
                                  [[Cell(", ".join(map(str, vs[:8])) + (" ..." if len(vs) > 8 else "")),
                                    Cell(str(len(vs))), Cell(msg)]
                                   for msg, vs in sorted(groups.items(), key=lambda kv: -len(kv[1]))[:20]],
                                  caption="Grouped by message (the most frequent first)"))
        else:
            E.blocks.append("Every variant ran.")
        doc = Document(f"Sweep {name}", [S, A, P, B, E], numbers)
        page = to_html(doc, img)
    path = out / "sweep.html"
    _atomic_write(path, page)
    return path
