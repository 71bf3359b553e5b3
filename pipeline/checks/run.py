"""All checks of one build: ``checks.json`` from a plan, and re-running them on an output directory.

:func:`check_assembly` runs the static, circuit and swept checks (and the mesh check when meshes
are given) into one dict; :func:`run_checks` rebuilds the inputs from a built output directory
(``pipeline check DIR``); :func:`benchmark` times the checks for ``make bench``."""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .. import jsonio
from ..errors import CheckError, PipelineError
from .bodies import _Rules
from .circuits import CircuitResult, circuit_check
from .mesh import mesh_check
from .motion_layers import motion_aware_layers
from .static import static_check
from .swept import swept_check

__all__ = ["check_assembly", "checks_json", "write_checks", "RunResult", "run_checks", "benchmark"]


def check_assembly(mech: Any, linkage: Any, asm: Any, *, meshes: Mapping | None = None,
                   working_branch: Any = "spec", n0: int = 64) -> dict:
    """Static, circuit and swept checks (and mesh checks when ``meshes`` are given): one dict."""
    st = static_check(asm)
    wb = mech.branch if working_branch == "spec" else working_branch
    try:
        circ = (circuit_check(linkage, asm.joints, wb, mech.input_link)
                if linkage.n_inputs else CircuitResult(True, [], [], [], [], None, [[]],
                                                       "no motion (mobility 0)"))
        circ_js = circ.to_json()
    except CheckError as e:
        circ, circ_js = None, {"ok": False, "message": str(e)}
    try:
        sw = swept_check(mech, linkage, asm, n0=n0)
        sw_js = sw.to_json()
    except CheckError as e:
        sw, sw_js = None, {"verdict": "fail", "error": str(e)}
    out = {"units": "mm", "angles": "deg", "static": st.to_json(), "circuit": circ_js, "swept": sw_js}
    ok = st.verdict and circ is not None and circ.ok and sw is not None and sw.verdict
    if meshes is not None:
        rules = _Rules.of(asm)
        req = {"default": min(rules.clearance, rules.axial)}
        for key, cs in rules.designed.items():
            req[key] = min(min(float(c.radial), float(c.axial or c.radial))
                           for c in cs)
        ms = mesh_check(meshes, float(asm.chord_error), req, asm.contacts)
        out["mesh"] = ms.to_json()
        ok = ok and ms.verdict
    out["verdict"] = "pass" if ok else "fail"
    fails = [f"{p['a']}-{p['b']}" for p in out["static"]["failures"]]
    if sw is not None:
        fails += [f"{p['a']}-{p['b']} (swept)" for p in sw.failures]
    out["offending_pairs"] = sorted(set(fails))
    return out


def checks_json(result: Mapping) -> str:
    return jsonio.dumps(result, indent=1, default=str)


def write_checks(out_dir: str | Path, result: Mapping) -> Path:
    """``checks.json`` without run times (those go to ``timings.json``, see :mod:`pipeline.jsonio`)."""
    result = json.loads(checks_json(result))
    jsonio.add_timings(out_dir, "checks.json", jsonio.pop_timings(result))
    return jsonio.write_json(Path(out_dir) / "checks.json", result)


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise PipelineError(f"{path}: cannot read ({e})", str(path)) from e


def _load_meshes(out_dir: Path, names: Sequence[str]) -> dict | None:
    import trimesh

    meshes = {}
    for n in names:
        f = out_dir / "parts" / f"{n}.stl"
        if not f.exists():
            return None
        m = trimesh.load_mesh(f, process=False)
        meshes[n] = (np.asarray(m.vertices, float), np.asarray(m.faces))
    return meshes


class RunResult(dict):
    @property
    def verdict(self) -> str:
        return self["verdict"]

    @property
    def text(self) -> str:
        lines = [f"checks: {self['verdict']}"]
        st = self.get("static", {})
        if st.get("worst"):
            w = st["worst"]
            lines.append(f"  static: {st['pairs_checked']} pairs, worst {w['a']}-{w['b']} gap "
                         f"{w['min_gap']:.4f} mm (required {w['required']:.4f}, {w['component']})")
        sw = self.get("swept", {})
        if sw.get("worst"):
            w = sw["worst"]
            lines.append(f"  swept {sw['range_deg']} deg: worst {w['a']}-{w['b']} gap "
                         f"{w['min_gap']:.4f} mm at {w['at_deg']:.3f} deg (certified >= "
                         f"{w['certified_min_gap']:.4f})")
        elif sw.get("error"):
            lines.append(f"  swept: {sw['error']}")
        if self.get("circuit", {}).get("message"):
            lines.append(f"  circuit: {self['circuit']['message']}")
        if self.get("mesh"):
            lines.append(f"  mesh: {self['mesh']['verdict']}")
        if self.get("offending_pairs"):
            lines.append("  offending pairs: " + ", ".join(self["offending_pairs"]))
        return "\n".join(lines)


def run_checks(out_dir: str | Path, *, meshes: bool = True, write: bool = True) -> RunResult:
    """Re-run every check on a built output directory.

    Reads ``pose.json`` (the joints in bed coordinates, the spec path) and ``manifest.json``; the
    plan from ``plan.json`` when the build wrote one (``Assembly.to_json``), else rebuilt from the
    spec with the layers recorded in the pose/manifest; the meshes from ``parts/<part>.stl``.
    Writes ``checks.json`` and returns its content."""
    from ..kinematics import Linkage
    from ..parts import Assembly
    from ..spec import load_spec

    d = Path(out_dir)
    if not d.is_dir():
        raise PipelineError(f"{d}: not a directory", str(d))
    manifest = _read_json(d / "manifest.json") if (d / "manifest.json").exists() else {}
    pose = _read_json(d / "pose.json") if (d / "pose.json").exists() else {}
    spec_path = (manifest.get("spec") or manifest.get("spec_path") or pose.get("spec")
                 or pose.get("spec_path") or pose.get("source"))
    if isinstance(spec_path, dict):
        spec_path = spec_path.get("path")
    name = manifest.get("name") or pose.get("mechanism") or d.name
    cands = [Path(spec_path)] if spec_path else []
    if spec_path and not Path(spec_path).is_absolute():
        cands.append(d / spec_path)
    cands += [Path("models") / f"{name}.yaml", d.resolve().parent.parent / "models" / f"{name}.yaml"]
    sp = next((c for c in cands if c.is_file()), None)
    if sp is None:
        raise PipelineError(f"{d}: cannot find the spec (manifest.json/pose.json name none; tried "
                         f"{', '.join(map(str, cands))})", str(d))
    mech = load_spec(sp)
    want = manifest.get("spec_hash") or pose.get("spec_hash")
    if want and getattr(mech, "spec_hash", want) != want:
        raise PipelineError(f"{sp}: spec changed since the build (sha256 {mech.spec_hash[:12]}..., "
                         f"the build recorded {str(want)[:12]}...)", str(sp))
    L = Linkage.from_mechanism(mech)
    if (d / "plan.json").exists():
        asm = Assembly.from_json(_read_json(d / "plan.json"))
    else:
        from ..fabrication import resolve
        from ..parts import plan_parts

        joints = pose.get("joints") or pose.get("pose", {}).get("joints")
        if not joints:
            raise PipelineError(f"{d}: pose.json has no joints", str(d))
        layers = manifest.get("layers") or pose.get("layers")
        fab = resolve(mech)
        if not layers:  # not recorded: the motion-aware assignment the build makes
            layers = motion_aware_layers(mech, joints, fab, linkage=L)
        asm = plan_parts(mech, {k: tuple(v) for k, v in joints.items()}, layers, fab)
    ms = _load_meshes(d, [p.name for p in asm.parts]) if meshes else None
    res = RunResult(check_assembly(mech, L, asm, meshes=ms))
    res["source"] = {"dir": str(d), "spec": str(sp), "plan": "plan.json" if (d / "plan.json").exists()
                     else "rebuilt from spec", "meshes": "parts/*.stl" if ms else None}
    if write:
        write_checks(d, res)
    return res


def benchmark(models_dir: str | Path | None = None, names: Sequence[str] = ("fourbar", "watt"),
              repeat: int = 3) -> dict:
    """Timings (best of ``repeat``, seconds) of the static check and the certified sweep for the
    named models, each in a pose at input 1 rad centred on the bed with motion-aware layers (for
    ``make bench``; targets: static < 0.5 s, four-bar sweep < 1 s, six-bar sweep < 3 s)."""
    from ..fabrication import resolve
    from ..kinematics import Linkage
    from ..parts import plan_parts
    from ..spec import load_spec

    root = Path(models_dir) if models_dir else Path(__file__).resolve().parents[2] / "models"
    out = {}
    for name in names:
        mech = load_spec(root / f"{name}.yaml")
        L = Linkage.from_mechanism(mech)
        fab = resolve(mech)
        signs = L.branch_signs_for(mech.branch) if L.n_dyads else np.zeros(0, int)
        signs = np.where(signs == 0, 1, signs)
        sol = L.solve(np.full((1, L.n_inputs), 1.0), signs)
        c = 0.5 * (sol.pos[0].min(0) + sol.pos[0].max(0))
        P = L.positions_dict(L.place(sol.pos, 0.0, np.asarray(mech.bed) / 2 - c)[0])
        t0 = time.perf_counter()
        lay = motion_aware_layers(mech, P, fab, linkage=L)
        t_layers = time.perf_counter() - t0
        asm = plan_parts(mech, P, lay, fab)

        def best(fn):
            ts, r = [], None
            for _ in range(repeat):
                t = time.perf_counter()
                r = fn()
                ts.append(time.perf_counter() - t)
            return min(ts), r

        ts, st = best(lambda: static_check(asm))
        tw, sw = best(lambda: swept_check(mech, L, asm))
        out[name] = {"static_s": round(ts, 4), "swept_s": round(tw, 4),
                     "motion_aware_layers_s": round(t_layers, 4), "samples": sw.n_samples,
                     "verdict": "pass" if (st.verdict and sw.verdict) else "fail"}
    return out

