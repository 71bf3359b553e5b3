"""``make bench``: timings from one run, each beside a baseline measured in the same run.

Baselines: a dense 0.01 degree scan for single links; for mechanisms, a dense grid over the pose variables
refined until its best feasible value reaches the certified optimum (within the gap), or a time budget
runs out (then the grid's shortfall is printed). Nothing here is asserted: it prints figures.

Random families (issue 11): for each of :data:`FAMILIES`, a fixed seeded set (``--n``, default 30) of specs
(:func:`random_spec`): the share certified, the median and maximum optimizer time, and a dense grid over
the pose variables in the same run (its time, and counts of grid points beating the lower bound or of
optima worse than the grid: both must be 0), and the median and maximum box counts of the searches (a
figure that the machine's load does not change; the times do). ``--families fourbar,watt`` runs part of it, ``--only-random``
skips the rest.
"""
from __future__ import annotations

import itertools
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .optimizer import Problem, optimize

ROOT = Path(__file__).resolve().parent.parent


def _time(fn, repeat=3):
    best = math.inf
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def _spec(tmp: Path, name: str, text: str):
    from .spec import load_spec

    p = tmp / f"{name}.yaml"
    p.write_text(text)
    return load_spec(p)


LINK = """name: {name}
units: mm
process:
  bed: [200, 200]
  tolerance: {tol}
{field}
joints:
  A: {{}}
  B: {{tolerance: {tol_b}}}
links:
  bar: {{joints: [A, B], length: 50}}
"""

SINGLE = {
    "box": ("{box: [0.10, 0.025]}", "{box: [0.05, 0.02]}"),
    "ellipse": ("{ellipse: {a: 0.10, b: 0.03, angle_deg: 10}}", "{ellipse: {a: 0.05, b: 0.02, angle_deg: -20}}"),
    "nonconvex": ("{polygon: [[0.1, 0], [0.02, 0.02], [0, 0.08], [-0.02, 0.02], [-0.1, 0], [-0.02, -0.02], [0, -0.06], [0.02, -0.02]]}",
                  "{polygon: [[0.05, 0.0], [0.0, 0.01], [-0.05, 0.02], [-0.02, -0.02]]}"),
}
FIELDS = {"uniform": "", "linear": "  field: {linear: {gradient: [0.002, 0.001], origin: [0, 0]}}"}


def dense_single(P: Problem, step_deg=0.01):
    """Baseline: dense scan over the orientation (and a 1 mm placement grid under a field)."""
    psi = np.radians(np.arange(0.0, 360.0, step_deg))
    if P.uniform:
        q = psi[:, None]
        return float(np.min(P.evaluate_points(q, ())))
    X, Y = P.bed
    best = math.inf
    xs = np.arange(P.margin, X - P.margin + 1e-9, 10.0)
    for x in xs:
        for y in np.arange(P.margin, Y - P.margin + 1e-9, 10.0):
            q = np.column_stack([psi, np.full_like(psi, x), np.full_like(psi, y)])
            best = min(best, float(np.min(P.evaluate_points(q, ()))))
    return best


def grid_to_reach(P: Problem, target: float, gap: float, budget: float = 20.0):
    """Baseline: a dense grid of cell centres over all pose variables (on the same circuits as the
    optimizer), doubling the resolution until its best feasible value reaches ``target`` within ``gap``."""
    from .optimizer import circuit_domains

    doms = circuit_domains(P)
    t0 = time.perf_counter()
    n = 16
    best = math.inf
    while True:
        for br, dom in zip(P.branch_sets, doms):
            if dom is None:
                continue
            axes = [dom[0][k] + (np.arange(n) + 0.5) * (dom[1][k] - dom[0][k]) / n for k in range(P.D)]
            grids = np.meshgrid(*axes, indexing="ij")
            q = np.stack([g.ravel() for g in grids], -1)
            for chunk in np.array_split(q, max(1, len(q) // 200000)):
                best = min(best, float(np.min(P.evaluate_points(chunk, br))))
        el = time.perf_counter() - t0
        if best <= target * (1 + gap) + 1e-15:
            return el, best, n, True
        if el > budget:
            return el, best, n, False
        n *= 2


def _region_try(rng):
    k = rng.integers(0, 6)
    s = rng.uniform(0.02, 0.12)
    if k == 0: return {"box": [round(s,4), round(s*rng.uniform(0.2,1),4)]}
    if k == 1: return {"box": {"hx": round(s,4), "hy": round(s*rng.uniform(0.2,1),4), "angle_deg": round(float(rng.uniform(-90,90)),2)}}
    if k == 2: return {"ellipse": {"a": round(s,4), "b": round(s*rng.uniform(0.2,1),4), "angle_deg": round(float(rng.uniform(-90,90)),2)}}
    if k == 3: return {"circle": round(s,4)}
    if k == 4:  # star-ish polygon (maybe nonconvex)
        n = int(rng.integers(4, 8)); a = np.sort(rng.uniform(0, 2*np.pi, n)); r = s*rng.uniform(0.3,1,n)
        return {"polygon": [[round(float(r[i]*np.cos(a[i])),5), round(float(r[i]*np.sin(a[i])),5)] for i in range(n)]}
    n = int(rng.integers(3, 9))
    return {"points": [[round(float(v),5) for v in rng.uniform(-s, s, 2)] for _ in range(n)]}

def _region(rng):
    """A random valid tolerance region of every kind: box (axis-aligned, turned), ellipse, circle, polygon
    (often non-convex), point set; drawn again until the region is valid (a polygon or a point set must hold
    the nominal point)."""
    from .errors import PipelineError
    from .regions import make_region

    while True:
        r = _region_try(rng)
        try:
            make_region(r)
            return r
        except PipelineError:
            continue


def _field(rng, kind):
    if kind == "linear":
        return {"linear": {"gradient": [round(float(rng.uniform(-0.003,0.003)),5), round(float(rng.uniform(-0.003,0.003)),5)], "origin": [100, 100]}}
    if kind == "radial":
        return {"radial": {"center": [round(float(rng.uniform(0,200)),2), round(float(rng.uniform(0,200)),2)], "rate": round(float(rng.uniform(0.0005,0.004)),5)}}
    if kind == "grid":
        return {"grid": {"x": [0, 100, 200], "y": [0, 100, 200],
                          "sx": [[round(float(v),3) for v in rng.uniform(0.8,1.5,3)] for _ in range(3)],
                          "sy": [[round(float(v),3) for v in rng.uniform(0.8,1.5,3)] for _ in range(3)]}}
    return None

def _fourbar(rng, fieldkind=None, objective=None):
    """A random four-bar: Grashof or not (even odds), random regions, constraints and objective."""
    grashof = rng.random() < 0.5
    while True:
        L = rng.uniform(15, 60, 4)
        s = np.sort(L)
        if s[3] >= s[0]+s[1]+s[2]-5: continue
        if (s[0]+s[3] <= s[1]+s[2]) == grashof: break
    g, c, k, r = [round(float(v),3) for v in L]
    tol = _region(rng)
    joints = {j: ({"tolerance": _region(rng)} if rng.random()<0.4 else {}) for j in "ABCD"}
    proc = {"bed": [200, 200], "tolerance": tol}
    if fieldkind and fieldkind != "uniform":
        proc["field"] = _field(rng, fieldkind)
    obj = objective or ["sum","max","weighted"][rng.integers(0,3)]
    o = {"kind": obj}
    if obj == "weighted":
        o["weights"] = {n: round(float(rng.uniform(0.2,3)),3) for n in ["ground","crank","coupler","rocker"]}
    return {"name": "r", "units": "mm", "process": proc, "joints": joints,
            "links": {"ground": {"joints": ["A","D"], "length": g}, "crank": {"joints": ["A","B"], "length": c},
                      "coupler": {"joints": ["B","C"], "length": k}, "rocker": {"joints": ["D","C"], "length": r}},
            "constraints": {"min_link_angle_deg": round(float(rng.uniform(0,30)),2), "bed_margin": 5, "min_joint_spacing": 8},
            "objective": o}

def _sixbar(rng, kind, objective=None):
    """The Watt or Stephenson model with every length perturbed, random regions, angle limit, objective."""
    import yaml

    raw = yaml.safe_load((ROOT / "models" / f"{kind}.yaml").read_text())
    raw.pop("fabrication"); raw.pop("motion")
    for name, link in raw["links"].items():
        if "length" in link: link["length"] = round(float(link["length"]*rng.uniform(0.93,1.07)),3)
        else: link["shape"] = {j: [round(float(v*rng.uniform(0.95,1.05)),3) for v in xy] for j, xy in link["shape"].items()}
    raw["constraints"]["min_link_angle_deg"] = round(float(rng.uniform(5,20)),2)
    raw["process"]["tolerance"] = _region(rng)
    obj = objective or ["sum","max","weighted"][rng.integers(0,3)]
    raw["objective"] = {"kind": obj}
    if obj == "weighted":
        raw["objective"]["weights"] = {n: round(float(rng.uniform(0.2,3)),3) for n in raw["links"]}
    return raw


def _slider_crank(rng, objective=None):
    """A random offset slider-crank (issue 13): crank, coupler, rail offset and stroke (the full travel or
    part of it), box, turned-box or polygon regions (the rail's offset model needs polygonal ones), and
    sometimes a second joint D on the ground (a rail link of two joints)."""
    while True:
        r = float(rng.uniform(10, 30))
        e = float(rng.uniform(-10, 10))
        l = float(rng.uniform(r + abs(e) + 5, 80))
        try:
            tol = _region(rng)
            if next(iter(tol)) in ("box", "polygon"):
                break
        except ValueError:
            continue
    th = np.linspace(0, 2 * np.pi, 2001)
    x = r * np.cos(th) + np.sqrt(l * l - (r * np.sin(th) - e) ** 2)
    x0 = float(x.min()) - 10.0
    full = rng.random() < 0.6
    lo, hi = (float(x.min()) - 2, float(x.max()) + 2) if full else (float(np.quantile(x, 0.2)), float(np.quantile(x, 0.9)))
    length = float(x.max()) + 10.0 - x0
    stroke = [round(lo - x0, 3), round(hi - x0, 3)]
    ground = {"joints": ["A"]}
    axis = [[round(x0, 3), round(e, 3)], [round(x0 + length, 3), round(e, 3)]]
    joints = {"A": {}, "B": {}}
    if rng.random() < 0.3:  # a second ground joint, 25 mm from A, across the rail
        ground = {"joints": ["A", "D"], "shape": {"A": [0, 0], "D": [0, -25.0 if e > 0 else 25.0]}}
        joints["D"] = {}
    joints["C"] = {"type": "prismatic", "rail": "ground", "block": "slider", "axis": axis, "stroke": stroke}
    obj = objective or ["sum", "max", "weighted"][rng.integers(0, 3)]
    o = {"kind": obj}
    if obj == "weighted":
        o["weights"] = {n: round(float(rng.uniform(0.2, 3)), 3) for n in ["ground", "crank", "coupler"]}
    return {"name": "r", "units": "mm", "process": {"bed": [200, 200], "tolerance": tol}, "joints": joints,
            "links": {"ground": ground, "crank": {"joints": ["A", "B"], "length": round(r, 3)},
                      "coupler": {"joints": ["B", "C"], "length": round(l, 3)}, "slider": {"joints": ["C"]}},
            "constraints": {"min_link_angle_deg": round(float(rng.uniform(0, 30)), 2), "bed_margin": 5,
                            "min_joint_spacing": 8},
            "objective": o}


FAMILIES = ("fourbar", "fourbar_field", "watt", "stephenson", "slider_crank")
"""Random spec families of ``make bench`` (and of tests/test_random_specs.py)."""


def random_spec(family: str, seed: int) -> dict:
    """A seeded random spec (a dict, as YAML would give) of one of :data:`FAMILIES`. ``fourbar_field`` cycles
    through the linear, radial and grid fields."""
    rng = np.random.default_rng(seed)
    if family == "fourbar":
        return _fourbar(rng)
    if family == "fourbar_field":
        return _fourbar(rng, ("linear", "radial", "grid")[seed % 3])
    if family in ("watt", "stephenson"):
        return _sixbar(rng, family)
    if family == "slider_crank":
        return _slider_crank(rng)
    raise ValueError(f"unknown family {family!r} (valid: {', '.join(FAMILIES)})")


def grid_best(P, n: int):
    """Best feasible objective of a dense grid of n cell centres per pose variable (every branch set, on the
    optimizer's circuits), in the spec's units."""
    from .optimizer import circuit_domains

    best = math.inf
    for br, dom in zip(P.branch_sets, circuit_domains(P)):
        if dom is None:
            continue
        axes = [dom[0][k] + (np.arange(n) + 0.5) * (dom[1][k] - dom[0][k]) / n for k in range(P.D)]
        q = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], -1)
        for chunk in np.array_split(q, max(1, len(q) // 100000)):
            best = min(best, float(np.min(P.evaluate_points(chunk, br))))
    return best


def random_families(families=FAMILIES, n: int = 30, time_limit: float = 60.0, grid_points: int = 40000,
                    max_boxes: int | None = None):
    """For each family, n seeded random specs: share certified, median and max time, and a dense grid
    (about ``grid_points`` poses per branch set) in the same run: its time, and whether any grid point
    beats the certified lower bound or the optimum is worse than the grid's best (both must never happen)."""
    import yaml

    from .errors import InfeasibleError, PipelineError
    from .spec import load_spec

    box_limit = "" if max_boxes is None else f", box limit {max_boxes}"
    print(f"\n== random specs: {n} per family, time limit {time_limit:g} s{box_limit}, against a dense grid ==")
    with tempfile.TemporaryDirectory() as d:
        for fam in families:
            times, cert, infeas, worse, below, t_grid, gaps, boxes = [], 0, 0, 0, 0, [], [], []
            open_ = []  # (seed, gap) of the searches that stopped before the gap
            for seed in range(n):
                spec = random_spec(fam, seed)
                path = Path(d) / f"{fam}_{seed}.yaml"
                path.write_text(yaml.safe_dump(spec, sort_keys=False))
                try:
                    mech = load_spec(path)
                except PipelineError as err:  # a generator bug, reported rather than hidden
                    print(f"{fam:>14}: seed {seed}: spec refused: {err}")
                    continue
                t = time.perf_counter()
                try:
                    res = optimize(mech, time_limit=time_limit,
                                   **({} if max_boxes is None else {"max_boxes": max_boxes}))
                except InfeasibleError as err:
                    times.append(time.perf_counter() - t)
                    infeas += 1
                    cert += bool(getattr(err, "proved", False))
                    continue
                times.append(time.perf_counter() - t)
                cert += bool(res.certified)
                if not res.certified:
                    open_.append(f"{seed} ({res.gap:.1e})")
                gaps.append(res.gap)
                boxes.append(res.boxes)
                P = res.problem
                per = max(8, int(round(grid_points ** (1.0 / P.D))))
                t = time.perf_counter()
                g = grid_best(P, per)
                t_grid.append(time.perf_counter() - t)
                worse += res.value > g * (1 + max(res.gap, 1e-6))
                below += g < res.lower_bound
            tm = np.array(times)
            print(f"{fam:>14}: certified {cert}/{n} ({100.0 * cert / n:.0f} %, {infeas} proved/unproved infeasible), "
                  f"time median {np.median(tm):.2f} s max {tm.max():.2f} s; boxes median "
                  f"{int(np.median(boxes)) if boxes else 0} max {max(boxes) if boxes else 0}; worst gap {max(gaps) if gaps else 0:.1e}; "
                  f"grid {np.median(t_grid) if t_grid else 0:.2f} s median (ratio grid/optimizer "
                  f"{(np.median(t_grid) / np.median(tm)) if t_grid else 0:.2f}x); optimum worse than grid: {worse}, "
                  f"grid below the lower bound: {below}"
                  + (f"; not certified (seed, gap): {', '.join(open_)}" if open_ else ""), flush=True)


def sweep_benchmarks(n_variants: int = 200, n_big: int = 100_000, workers: int = 2) -> None:
    """Variants/s of a four-bar sweep (sequential vs pool vs Dask LocalCluster, each including its start-up)
    and the peak memory of a large single-link sweep run by the CLI (driver and workers, sampled); a count
    of 0 leaves that part out."""
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if n_variants > 0:
            _sweep_throughput(tmp, n_variants, workers)
        if n_big > 0:
            _sweep_memory_growth(tmp, n_big, workers)


_THROUGHPUT_RUN = """
import json, sys, time
from pathlib import Path
from pipeline.sweep import Dask, Pool, Sequential, run_sweep
kind, sw, out, workers = sys.argv[1], sys.argv[2], Path(sys.argv[3]), int(sys.argv[4])
t = time.perf_counter()
b = {"sequential": Sequential, "pool": lambda: Pool(workers),
     "dask": lambda: Dask(cluster="local", workers=workers)}[kind]()
try:
    s = run_sweep(sw, out, backend=b, report=False)
finally:
    b.close()
el = time.perf_counter() - t
busy = sum(x for x in s.table.column("seconds").to_pylist() if x is not None)
print(json.dumps({"seconds": el, "busy": busy, "errors": s.errors}))
"""


def _sweep_throughput(tmp: Path, n_variants: int, workers: int) -> None:
    """Each backend in a fresh process (as ``pipeline sweep`` runs), timed from making the backend (its
    workers' start-up and the fork server's preload included) to the last row written and the backend
    closed; the rows of the three must be identical."""
    import json

    import pyarrow.parquet as pq
    import yaml

    print(f"\n== sweeps: {n_variants}-variant four-bar (LHS over crank and coupler), {workers} workers, "
          "each backend in a fresh process ==")
    sw = tmp / "fourbar_lhs.yaml"
    sw.write_text(yaml.safe_dump({"base": str(ROOT / "models" / "fourbar.yaml"), "samples": {
        "n": n_variants, "seed": 1, "method": "lhs",
        "ranges": {"links.crank.length": [16.0, 24.0], "links.coupler.length": [50.0, 60.0]}}}))
    rates, tables = {}, {}
    for label in ("sequential", "pool", "dask LocalCluster"):
        kind = label.split()[0]
        out = subprocess.run([sys.executable, "-c", _THROUGHPUT_RUN, kind, str(sw), str(tmp / kind), str(workers)],
                             capture_output=True, text=True, cwd=ROOT, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        el = r["seconds"]
        rates[label] = n_variants / el
        tables[label] = pq.read_table(tmp / kind / "results.parquet").drop_columns(["seconds"])
        print(f"{label:>18}: {n_variants} variants in {el:7.1f} s = {rates[label]:6.2f} variants/s "
              f"(ratio to sequential {rates[label] / rates['sequential']:.2f}x; {r['errors']} errors; "
              f"variants' own seconds / wall {r['busy'] / el:.2f}; load average {os.getloadavg()[0]:.1f})")
    same = all(t.equals(tables["sequential"]) for t in tables.values())
    print(f"{'':>18}  pool/sequential target >= 1.8x; dask/pool {rates['dask LocalCluster'] / rates['pool']:.2f} "
          f"(target >= 0.85); rows identical across backends: {same}")


def _sweep_memory_growth(tmp: Path, n_big: int, workers: int) -> None:
    print(f"\n== sweeps: peak memory of single-link sweeps (pipeline sweep, {workers} workers): "
          f"{n_big // 10} variants as the baseline, then {n_big} ==")
    peaks = {}
    for n in (n_big // 10, n_big):
        peaks[n] = _sweep_memory(tmp, n, workers)
    small, large = peaks[n_big // 10], peaks[n_big]
    print(f"{'':>18}  growth x{n_big / max(n_big // 10, 1):.0f} variants: driver {large[0] / small[0]:.2f}x, "
          f"driver + workers {large[1] / small[1]:.2f}x (flat is 1.0x; target under 1 GiB at 100000)")


def _sweep_memory(tmp: Path, n: int, workers: int) -> tuple[int, int]:
    """Run an n-variant single-link sweep through the CLI, sampling the RSS of the driver and its workers."""
    import psutil
    import pyarrow.parquet as pq
    import yaml

    big = tmp / f"link_{n}.yaml"
    big.write_text(yaml.safe_dump({"base": str(ROOT / "models" / "link.yaml"), "samples": {
        "n": n, "seed": 1, "method": "lhs", "ranges": {"links.bar.length": [30.0, 80.0]}}}))
    t = time.perf_counter()
    proc = psutil.Popen([sys.executable, "-m", "pipeline", "sweep", str(big), "--out", str(tmp / f"big{n}"),
                         "--workers", str(workers), "--quiet"], cwd=ROOT)
    peak_total = peak_driver = 0
    trace: list[tuple[float, int, int]] = []  # (seconds, driver, driver + workers)
    while proc.poll() is None:
        try:
            rss = [p.memory_info().rss for p in (proc, *proc.children(recursive=True))]
        except psutil.Error:
            continue
        peak_driver, peak_total = max(peak_driver, rss[0]), max(peak_total, sum(rss))
        trace.append((time.perf_counter() - t, rss[0], sum(rss)))
        time.sleep(0.2)
    el = time.perf_counter() - t
    rows = pq.read_metadata(tmp / f"big{n}" / "results.parquet").num_rows if proc.returncode == 0 else 0
    print(f"{'single link':>18}: {n} variants, {rows} rows in {el:.1f} s ({n / el:.1f} variants/s); peak RSS driver "
          f"{peak_driver / 2**20:.0f} MiB, driver + workers {peak_total / 2**20:.0f} MiB; exit status {proc.returncode}")
    # flat over the run, not only from run to run: the peaks of each tenth of its time
    tenths = [[r for r in trace if k * el / 10 <= r[0] < (k + 1) * el / 10] for k in range(10)]
    print(f"{'':>18}  peak RSS per tenth of the run, driver / driver + workers (MiB): " + ", ".join(
        f"{max(r[1] for r in s) / 2**20:.0f}/{max(r[2] for r in s) / 2**20:.0f}" if s else "-" for s in tenths))
    return peak_driver, peak_total


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m pipeline.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--families", default=",".join(FAMILIES),
                    help="comma-separated random spec families (empty: none); default all")
    ap.add_argument("--n", type=int, default=30, help="random specs per family (default 30)")
    ap.add_argument("--time-limit", type=float, default=60.0, help="optimizer time limit per spec (s)")
    ap.add_argument("--max-boxes", type=int, default=None,
                    help="box limit per random spec (a load-independent budget on a shared machine)")
    ap.add_argument("--only-random", action="store_true", help="only the random spec families")
    ap.add_argument("--only", choices=["sweep", "accuracy"], default=None, help="run only this section")
    ap.add_argument("--sweep-variants", type=int, default=200, help="variants of the four-bar sweep (200; 0 leaves it out)")
    ap.add_argument("--sweep-big", type=int, default=100_000,
                    help="variants of the memory sweep (100000, after a tenth as baseline; 0 leaves it out)")
    args = ap.parse_args(argv)
    if args.only == "sweep":
        sweep_benchmarks(args.sweep_variants, args.sweep_big)
        return 0
    if args.only == "accuracy":
        accuracy_benchmarks()
        return 0
    fams = [f for f in args.families.split(",") if f]
    if fams:
        random_families(fams, args.n, args.time_limit, max_boxes=args.max_boxes)
    if args.only_random:
        return 0
    rows = []
    print("== single link: certified optimum vs dense 0.01 deg scan ==")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for (rk, (ta, tb)), (fk, ftxt) in itertools.product(SINGLE.items(), FIELDS.items()):
            mech = _spec(tmp, f"{rk}_{fk}", LINK.format(name=f"{rk}_{fk}", tol=ta, tol_b=tb, field=ftxt))
            t_opt, res = _time(lambda: optimize(mech), repeat=3)
            P = res.problem
            t_grid, gbest = _time(lambda: dense_single(P), repeat=1)
            ok = "certified" if res.certified else "NOT certified"
            print(f"{rk:>10} {fk:>8}: optimum {res.value:.9f} (gap {res.gap:.1e}, {ok}) in {t_opt * 1e3:8.2f} ms;"
                  f" dense scan {gbest:.9f} in {t_grid * 1e3:9.1f} ms; ratio {t_grid / t_opt:8.1f}x")
            rows.append((rk, fk, t_opt, t_grid))
    print("\n== mechanisms: certified optimum vs dense grid reaching the same value ==")
    from .spec import load_spec

    cases = [("fourbar", "fourbar"), ("fourbar_field", "fourbar_field"), ("watt", "watt"),
             ("stephenson", "stephenson"), ("fivebar", "fivebar"), ("slider_crank", "../tests/data/slider_crank"),
             ("quick_return", "../tests/data/quick_return")]
    for label, model in cases:
        path = ROOT / "models" / f"{model}.yaml"
        if not path.exists():
            print(f"{label:>14}: models/{model}.yaml missing")
            continue
        mech = load_spec(path)
        t_opt, res = _time(lambda: optimize(mech), repeat=1)
        ok = "certified" if res.certified else "NOT certified"
        t_grid, gbest, n, reached = grid_to_reach(res.problem, res.value, 1e-6)
        tail = (f"grid {n}^{res.problem.D} reached it in {t_grid:.2f} s; ratio {t_grid / t_opt:.1f}x" if reached else
                f"grid up to {n}^{res.problem.D} did NOT reach it in {t_grid:.2f} s (best {gbest:.9f}); ratio > {t_grid / t_opt:.1f}x")
        print(f"{label:>14}: optimum {res.value:.9f} (gap {res.gap:.1e}, {ok}, {res.boxes} boxes) in {t_opt:.3f} s; {tail}")
    accuracy_benchmarks()
    fabrication_benchmarks()
    sweep_benchmarks(args.sweep_variants, args.sweep_big)
    return 0


def accuracy_benchmarks(samples: int = 100_000, angles: int = 360) -> None:
    """The four-bar's coupler midpoint: the proved worst case over a full rotation (target < 0.1 s) beside
    its exact lower bound, and Monte Carlo of ``samples`` built linkages over ``angles`` angles (target < 2 s)."""
    from . import accuracy
    from .spec import load_spec_data

    print("\n== output-point accuracy (issue 12): four-bar coupler midpoint, full rotation ==")
    import yaml

    raw = yaml.safe_load((ROOT / "models" / "fourbar.yaml").read_text())
    raw.setdefault("accuracy", {"point": {"link": "coupler", "at": [27.5, 0]}})
    mech = load_spec_data(raw, ROOT / "models" / "fourbar.yaml")
    res = optimize(mech)
    m = accuracy.model_for(mech, res.positions)
    t_wc, wc = _time(lambda: m.worst_case(), repeat=3)
    t_lb, (lb, _) = _time(lambda: m.lower_bound(wc), repeat=1)
    print(f"{'worst case':>14}: {wc.bound_mm:.4f} mm (first order {wc.first_order_mm:.4f} + remainder "
          f"{wc.remainder_mm:.4f}, {len(wc.theta_deg)} cells of {wc.cell_deg:g} deg) in {t_wc * 1e3:.0f} ms "
          f"(target < 100 ms); exact lower bound {lb:.4f} mm in {t_lb * 1e3:.0f} ms; bound/lower {wc.bound_mm / lb:.3f}")
    t_mc, mc = _time(lambda: m.monte_carlo(samples, seed=0, n_angles=angles), repeat=1)
    print(f"{'Monte Carlo':>14}: {samples} samples x {angles} angles in {t_mc:.2f} s (target < 2 s; "
          f"{samples * angles / t_mc / 1e6:.1f} M exact solves/s): p50 {mc.quantile(0.5):.4f}, p95 "
          f"{mc.quantile(0.95):.4f}, p99.7 {mc.quantile(0.997):.4f}, max {mc.per_sample.max():.4f} mm "
          f"(<= worst case: {mc.per_sample.max() <= wc.bound_mm})")
    acc = mech.model_copy(update={"objective": mech.objective.model_copy(update={"kind": "accuracy"})})
    t_opt, ra = _time(lambda: optimize(acc, clearance=accuracy.joint_clearances(acc)), repeat=1)
    wa = accuracy.model_for(acc, ra.positions).worst_case().bound_mm
    print(f"{'pose for it':>14}: objective accuracy {ra.value:.6f} mm ({'certified' if ra.certified else 'NOT certified'}, "
          f"gap {ra.gap:.1e}, {ra.boxes} boxes) in {t_opt:.1f} s; worst case there {wa:.4f} mm against "
          f"{wc.bound_mm:.4f} at the pose chosen for variability")


def _pose_and_plan(name):
    """Spec, fabrication, certified pose, motion-aware layers and plan of a model (as the build does)."""
    from . import fabrication
    from .checks import motion_aware_layers
    from .parts import plan_parts
    from .spec import load_spec

    mech = load_spec(ROOT / "models" / f"{name}.yaml")
    fab = fabrication.resolve(mech)
    r = max(float(max(lf.instance.outline.radii)) for lf in fab.links.values())
    res = optimize(mech, margin=r)
    from .supports import add_supports

    from .build import rail_positions

    pos = rail_positions(mech, res.positions, {"pose": {"psi_deg": math.degrees(float(res.q[0]))}})
    layers = motion_aware_layers(mech, pos, fab, linkage=res.problem.lk, branches=list(res.branches))
    return mech, res, add_supports(plan_parts(mech, pos, layers, fab), fab.process)


def fabrication_benchmarks():
    import subprocess

    print("\n== CAD stage (templates to all files), build123d already imported ==")
    t = time.perf_counter()
    import build123d  # noqa: F401  (the baseline: what importing the kernel costs in the same run)
    t_import = time.perf_counter() - t
    from .cad import build_solids, tessellate
    from .export import write_all

    plans = {}
    for name in ("fourbar", "watt"):
        mech, res, asm = _pose_and_plan(name)
        plans[name] = (mech, res, asm)

        def cad():
            with tempfile.TemporaryDirectory() as d:
                solids = build_solids(asm)
                meshes = {p.name: tessellate(solids[p.name], asm.chord_error, name=p.name) for p in asm.parts}
                write_all(asm, solids, d, name, extra_json={"pose.json": res.to_json()}, meshes=meshes)

        t_cad, _ = _time(cad, repeat=3)
        print(f"{name:>14}: CAD stage {t_cad:.3f} s ({len(asm.parts)} parts); importing build123d alone took "
              f"{t_import:.3f} s in this run; ratio import/CAD {t_import / t_cad:.1f}x (target: CAD < 2 s)")

    print("\n== whole build (make build MECH=fourbar, warm .venv, fresh process) ==")
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "pipeline", "build", str(ROOT / "models/fourbar.yaml"), "--out",
                        str(Path(d) / "fourbar"), "--quiet"], check=True, cwd=ROOT)
        t_build = time.perf_counter() - t
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import build123d"], check=True)
        t_imp = time.perf_counter() - t
    print(f"{'fourbar':>14}: whole build {t_build:.2f} s; a bare 'python -c \"import build123d\"' {t_imp:.2f} s; "
          f"ratio {t_build / t_imp:.1f}x (target: build < 10 s; the slice step, when a slicer is installed, "
          "is the slicer's time, below)")

    print("\n== clearance checks: exact 2D vs meshes, certified sweep vs a dense 0.01 deg sampling ==")
    from .cad.mesh import to_manifold
    from .checks import mesh_check, static_check, swept_check

    for name, (mech, res, asm) in plans.items():
        t_static, st = _time(lambda: static_check(asm), repeat=5)
        solids = build_solids(asm)
        man = {p.name: to_manifold(*tessellate(solids[p.name], asm.chord_error, name=p.name), p.name) for p in asm.parts}
        t_mesh, _ = _time(lambda: mesh_check(man, float(asm.chord_error), float(asm.clearance) * 0.5, asm.contacts), repeat=1)
        lk = res.problem.lk
        t_sw, sw = _time(lambda: swept_check(mech, lk, asm), repeat=3)
        t_dense, dn = _time(lambda: swept_check(mech, lk, asm, n0=36000), repeat=1)
        print(f"{name:>14}: static exact {t_static * 1e3:.1f} ms vs mesh check {t_mesh * 1e3:.0f} ms "
              f"(ratio {t_mesh / t_static:.0f}x); certified sweep {t_sw * 1e3:.1f} ms ({sw.n_samples} samples) vs "
              f"0.01 deg sampling {t_dense * 1e3:.0f} ms (ratio {t_dense / t_sw:.0f}x)")
    slide_check_benchmark()

    print("\n== support analysis (nothing over air): design + verification vs the static check of the bare plan ==")
    import dataclasses

    from .fabrication import resolve
    from .supports import add_supports, analyse, is_support

    for name, (mech, res, asm) in plans.items():
        process = resolve(mech).process
        bare = dataclasses.replace(asm, parts=[p for p in asm.parts if not is_support(p)])
        bare.supports = {}
        t_static, _ = _time(lambda: static_check(bare), repeat=3)
        t_an, _ = _time(lambda: analyse(bare, process), repeat=3)
        t_add, sup = _time(lambda: add_supports(bare, process), repeat=3)
        info = sup.supports
        print(f"{name:>14}: analysis {t_an * 1e3:.0f} ms, with supports designed and verified {t_add * 1e3:.0f} ms "
              f"(target < 200 ms) vs static check {t_static * 1e3:.0f} ms (ratio {t_add / t_static:.1f}x); "
              f"{len(info['remove_after_printing'])} supports, {info['support_volume']:.0f} mm^3, "
              f"{info['residual_area']:.0f} mm^2 bridged (reach {info['max_reach']:.2f} mm)")

    slicer_benchmark(*plans["fourbar"])


def slide_check_benchmark() -> float:
    """The slider-crank's certified sweep (target < 1 s): its block/rail pairs bounded by the block's
    hull stretched over each interval's station range; the static check and the stroke check beside it."""
    from .checks import static_check, swept_check
    from .checks.strokes import stroke_check

    mech, res, asm = _pose_and_plan("slider_crank")
    lk = res.problem.lk
    t_static, _ = _time(lambda: static_check(asm), repeat=3)
    t_sw, sw = _time(lambda: swept_check(mech, lk, asm), repeat=3)
    t_st, _ = _time(lambda: stroke_check(mech, lk, asm), repeat=3)
    print(f"{'slider_crank':>14}: certified sweep {t_sw * 1e3:.0f} ms ({sw.n_samples} samples, "
          f"{len(sw.pairs)} part pairs, target < 1 s); static {t_static * 1e3:.1f} ms; stroke check "
          f"{t_st * 1e3:.1f} ms; verdict {'pass' if sw.verdict else 'fail'}")
    return t_sw


def slicer_benchmark(mech, res, asm):
    """The slicer round trip of the four-bar: PrusaSlicer's own time beside our reading and checking."""
    from .cad import build_solids, tessellate
    from .export import write_all
    from .slicer import prusa
    from .slicer.gcode import read_gcode
    from .slicer.roundtrip import check_sliced
    from .slicer.settings import slice_settings

    print("\n== slicer round trip (PrusaSlicer on the 3MF as it is; G-code read back and checked) ==")
    if prusa.find_slicer() is None:
        print(f"{'fourbar':>14}: not run: {prusa.EXECUTABLE} not installed (Debian package {prusa.PACKAGE}; make slicer)")
        return
    with tempfile.TemporaryDirectory() as d:
        solids = build_solids(asm)
        meshes = {p.name: tessellate(solids[p.name], asm.chord_error, name=p.name) for p in asm.parts}
        write_all(asm, solids, d, mech.name, meshes=meshes, formats=["3mf"])
        t_slice, gcode = _time(lambda: prusa.slice_3mf(Path(d) / f"{mech.name}.3mf", Path(d) / "g"), repeat=1)
        t_read, g = _time(lambda: read_gcode(gcode), repeat=1)
        settings = slice_settings(asm)
        t_check, out = _time(lambda: check_sliced(asm, gcode, settings), repeat=1)
    print(f"{'fourbar':>14}: {out['slicer']} sliced in {t_slice:.2f} s ({out['layers']} layers, {len(g)} lines); "
          f"G-code read {t_read:.2f} s, checked (read included) {t_check:.2f} s; ratio slicer/check "
          f"{t_slice / t_check:.1f}x; verdict {out['verdict']}")


if __name__ == "__main__":
    sys.exit(main())
