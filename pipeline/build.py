"""``pipeline build``: spec -> certified pose -> layers -> plan -> CAD -> files -> checks -> report.

Atomic: everything is written into a temporary directory beside the output, which replaces the output
only when complete and checked. A failed build leaves the previous output as it was; a build whose
checks fail (without ``--allow-interference``) is kept aside as ``<out>.rejected/`` for inspection.
"""
from __future__ import annotations

import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from .errors import CheckError, PipelineError

__all__ = ["build", "BuildSummary", "StepTimer"]


@dataclass
class BuildSummary:
    out: Path
    exit_code: int
    text: str
    timings: dict = field(default_factory=dict)
    checks: dict = field(default_factory=dict)
    pose: dict = field(default_factory=dict)


class StepTimer:
    """Progress on stderr for steps that take a while; quiet when stderr is not a terminal."""

    def __init__(self, quiet: bool, verbose: bool):
        self.tty = sys.stderr.isatty() and not quiet
        self.verbose = verbose and not quiet
        self.timings: dict[str, float] = {}

    def progress(self, name):
        """A callback for long steps: one updating line on a terminal, nothing otherwise."""
        last = [0.0]

        def cb(best, bound, boxes):
            now = time.perf_counter()
            if self.tty and now - last[0] > 0.2:
                last[0] = now
                gap = (best - bound) / best if best and best != float("inf") else float("inf")
                print(f"  {name} ... gap {gap:.1e}, {boxes} boxes", end="\r", file=sys.stderr, flush=True)

        return cb

    def run(self, name, fn, *a, **kw):
        if self.tty:
            print(f"  {name} ...", end="\r", file=sys.stderr, flush=True)
        t = time.perf_counter()
        out = fn(*a, **kw)
        self.timings[name] = time.perf_counter() - t
        if self.tty or self.verbose:
            print(f"  {name:<10} {self.timings[name]:7.2f} s" + " " * 30, file=sys.stderr, flush=True)
        return out


def build(spec_path, out=None, gap: float = 1e-6, templates=(), allow_interference: bool = False,
          quiet: bool = False, verbose: bool = False) -> BuildSummary:
    """Build ``spec_path`` into ``out`` (default ``out/<name>/``). Raises PipelineError on bad input."""
    from . import fabrication
    from .checks import check_assembly, motion_aware_layers, write_checks
    from .optimizer import optimize
    from .parts import plan_parts
    from .spec import load_spec
    from .supports import add_supports

    steps = StepTimer(quiet, verbose)
    spec_path = Path(spec_path)
    mech = steps.run("spec", load_spec, spec_path)
    fab = steps.run("fabrication", fabrication.resolve, mech, templates)
    out = Path(out) if out is not None else Path("out") / mech.name
    _check_out(out)
    # every outline must lie inside the bed: joints at least the largest outline radius from the edges
    outline_r = max(float(max(lf.instance.outline.radii)) for lf in fab.links.values())
    res = steps.run("optimize", optimize, mech, gap, margin=outline_r, progress=steps.progress("optimize"))
    pose = res.to_json()
    pose["spec"] = str(spec_path)
    pose["spec_hash"] = mech.spec_hash
    pose["bed_margin_mm"] = max(float(mech.constraints.bed_margin), outline_r)
    pose["templates"] = [str(Path(t).resolve()) for t in templates]
    positions = res.positions
    linkage = res.problem.lk
    branches = list(res.branches)
    layers = steps.run("layers", motion_aware_layers, mech, positions, fab, linkage=linkage, branches=branches)
    fabrication.validate(mech, fab, layers)
    pose["layers"] = layers
    asm = steps.run("plan", plan_parts, mech, positions, layers, fab)
    asm = steps.run("supports", add_supports, asm, fab.process)

    from .cad import build_solids, tessellate
    from .export import write_all

    solids = steps.run("cad", build_solids, asm)
    meshes = steps.run("mesh", lambda: {p.name: tessellate(solids[p.name], asm.chord_error, name=p.name)
                                        for p in asm.parts})
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    tmp.chmod(0o755)  # mkdtemp makes it private; an output directory is not
    try:
        shutil.copyfile(spec_path, tmp / "spec.yaml")
        manifest = steps.run("export", write_all, asm, solids, tmp, mech.name,
                             extra_json={"pose.json": pose}, meshes=meshes)
        from .cad.mesh import to_manifold

        mani = {k: to_manifold(v[0], v[1], k) for k, v in meshes.items()}
        result = steps.run("checks", check_assembly, mech, linkage, asm, meshes=mani)
        write_checks(tmp, result)
        _handoff_and_report(tmp, steps, mech, pose, asm, fab)
        manifest = _final_manifest(asm, tmp, mech.name)
        ok = result["verdict"] == "pass"
        if ok or allow_interference:
            _replace(tmp, out)
            final = out
        else:
            rejected = out.with_name(out.name + ".rejected")
            _replace(tmp, rejected)
            final = rejected
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    text = _summary(mech, pose, result, final, manifest, asm)
    if not (ok or allow_interference):
        raise CheckError(f"{spec_path}: clearance checks failed for {', '.join(result['offending_pairs']) or 'some pairs'}; "
                         f"previous output left as it was, this build kept in {final}", result)
    return BuildSummary(final, 0 if ok else 1, text, steps.timings, result, pose)


def _handoff_and_report(d: Path, steps: StepTimer, mech, pose, asm, fab) -> None:
    """build_plan.json from the build's own plan and fabrication (templates included), then the report."""
    from .handoff import build_plan, write_build_plan
    from .report import write_report

    steps.run("handoff", lambda: write_build_plan(d, build_plan(mech, pose, asm, fab=fab)))
    steps.run("report", write_report, d)


def _final_manifest(asm, d: Path, name: str) -> dict:
    """Rewrite manifest.json so it lists (with sha256) every file of the finished output."""
    from .export import manifest as mf
    from .export.files import FileSet

    fs = FileSet(d)
    fs.written = sorted(p for p in d.rglob("*") if p.is_file() and p.name != "manifest.json")
    man = mf.build_manifest(asm, fs, name)
    mf.write(man, fs)
    return man


def _check_out(out: Path) -> None:
    """Refuse an output location that is not ours to replace: a file, or a directory holding something
    other than a previous build (no manifest.json), is never moved or deleted."""
    if out.exists() and not out.is_dir():
        raise PipelineError(f"--out: {out} is a file, not an output directory", str(out))
    if out.is_dir() and any(out.iterdir()) and not (out / "manifest.json").is_file():
        raise PipelineError(f"--out: {out} exists and is not a pipeline output (no manifest.json); "
                            "refusing to replace it", str(out))


def _replace(src: Path, dst: Path) -> None:
    """Move the finished directory into place (rename; the old output is removed only afterwards)."""
    old = None
    if dst.exists():
        old = dst.with_name(f".{dst.name}.old")
        if old.exists():
            shutil.rmtree(old)
        dst.rename(old)
    src.rename(dst)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _summary(mech, pose, checks, out: Path, manifest, asm=None) -> str:
    o = pose["objective"]
    st = (checks.get("static") or {}).get("worst") or {}
    sw = (checks.get("swept") or {}).get("worst") or {}

    def g(d):
        v = d.get("min_gap")
        return f"{v:.4f} mm ({d.get('a')}-{d.get('b')})" if v is not None else "n/a"

    lines = [
        f"built {mech.name} -> {out}/",
        f"  objective {o['value']:.6f} mm, certified lower bound {o['lower_bound']:.6f} mm (gap {o['gap']:.1e})",
        f"  clearance in the pose: min gap {g(st)}; across the motion: {g(sw)}; verdict {checks['verdict']}",
        f"  files: {', '.join(sorted(f for f in (manifest.get('files') or {}) if '/' not in f))}",
    ]
    from .supports import support_summary

    line = support_summary(asm) if asm is not None else None
    if line:
        lines.insert(3, f"  {line}")
    if (out / "report.html").exists():
        lines.append(f"  report: {out / 'report.html'}")
    return "\n".join(lines)
