"""``make bench``: timings from one run, each beside a baseline measured in the same run.

Baselines: a dense 0.01 degree scan for single links; for mechanisms, a dense grid over the pose variables
refined until its best feasible value reaches the certified optimum (within the gap), or a time budget
runs out (then the grid's shortfall is printed). Nothing here is asserted: it prints figures.
"""
from __future__ import annotations

import itertools
import math
import os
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


def _sweep_throughput(tmp: Path, n_variants: int, workers: int) -> None:
    import yaml

    from .sweep import Dask, Pool, Sequential, run_sweep

    print(f"\n== sweeps: {n_variants}-variant four-bar (LHS over crank and coupler), {workers} workers ==")
    sw = tmp / "fourbar_lhs.yaml"
    sw.write_text(yaml.safe_dump({"base": str(ROOT / "models" / "fourbar.yaml"), "samples": {
        "n": n_variants, "seed": 1, "method": "lhs",
        "ranges": {"links.crank.length": [16.0, 24.0], "links.coupler.length": [50.0, 60.0]}}}))
    backends = [("sequential", Sequential), ("pool", lambda: Pool(workers)),
                ("dask LocalCluster", lambda: Dask(cluster="local", workers=workers))]
    rates, tables = {}, {}
    for label, make in backends:
        t = time.perf_counter()
        b = make()
        try:
            s = run_sweep(sw, tmp / label.split()[0], backend=b, report=False)
        finally:
            b.close()
        el = time.perf_counter() - t
        rates[label] = n_variants / el
        busy = sum(x for x in s.table.column("seconds").to_pylist() if x is not None)
        tables[label] = s.table.drop_columns(["seconds"])
        print(f"{label:>18}: {n_variants} variants in {el:7.1f} s = {rates[label]:6.2f} variants/s "
              f"(ratio to sequential {rates[label] / rates['sequential']:.2f}x; {s.errors} errors; "
              f"variants' own seconds / wall {busy / el:.2f}; load average {os.getloadavg()[0]:.1f})")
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
    while proc.poll() is None:
        try:
            rss = [p.memory_info().rss for p in (proc, *proc.children(recursive=True))]
        except psutil.Error:
            continue
        peak_driver, peak_total = max(peak_driver, rss[0]), max(peak_total, sum(rss))
        time.sleep(0.2)
    el = time.perf_counter() - t
    rows = pq.read_metadata(tmp / f"big{n}" / "results.parquet").num_rows if proc.returncode == 0 else 0
    print(f"{'single link':>18}: {n} variants, {rows} rows in {el:.1f} s ({n / el:.1f} variants/s); peak RSS driver "
          f"{peak_driver / 2**20:.0f} MiB, driver + workers {peak_total / 2**20:.0f} MiB; exit status {proc.returncode}")
    return peak_driver, peak_total


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m pipeline.bench")
    ap.add_argument("--only", choices=["sweep"], default=None, help="run only this section")
    ap.add_argument("--sweep-variants", type=int, default=200, help="variants of the four-bar sweep (200; 0 leaves it out)")
    ap.add_argument("--sweep-big", type=int, default=100_000, help="variants of the memory sweep (100000, after a tenth as baseline; 0 leaves it out)")
    args = ap.parse_args(argv)
    if args.only == "sweep":
        sweep_benchmarks(args.sweep_variants, args.sweep_big)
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
             ("stephenson", "stephenson"), ("fivebar", "fivebar")]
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
    fabrication_benchmarks()
    sweep_benchmarks(args.sweep_variants, args.sweep_big)
    return 0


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
    layers = motion_aware_layers(mech, res.positions, fab, linkage=res.problem.lk, branches=list(res.branches))
    return mech, res, plan_parts(mech, res.positions, layers, fab)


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
          f"ratio {t_build / t_imp:.1f}x (target: build < 10 s)")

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


if __name__ == "__main__":
    sys.exit(main())
