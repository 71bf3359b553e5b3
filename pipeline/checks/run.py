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
from .. import supports as sup
from ..layergrid import as_sliced_gaps
from ..errors import CheckError
from .bodies import _Rules
from .circuits import CircuitResult, circuit_check
from .mesh import mesh_check
from .motion_layers import motion_aware_layers
from .static import static_check
from .strokes import stroke_check
from .swept import _pose, swept_check

__all__ = ["check_assembly", "checks_json", "write_checks", "mesh_requirements", "benchmark"]


def check_assembly(mech: Any, linkage: Any, asm: Any, *, meshes: Mapping | None = None,
                   working_branch: Any = "spec", n0: int = 64) -> dict:
    """Static, circuit and swept checks (and mesh checks when ``meshes`` are given): one dict."""
    st = static_check(asm)
    wb = mech.branch if working_branch == "spec" else working_branch
    try:
        circ = (circuit_check(linkage, _pose(asm), wb, mech.input_link)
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
    out["static"]["as_sliced"] = as_sliced_gaps(asm)  # axial gaps as the slicer's layers give them
    out["supports"] = sup.support_check(asm)  # nothing over air, with the plan's supports
    try:
        out["strokes"] = stroke_check(mech, linkage, asm)  # slider blocks captive over the motion
    except CheckError as e:
        out["strokes"] = {"ok": False, "error": str(e)}
    ok = st.verdict and circ is not None and circ.ok and sw is not None and sw.verdict
    ok = ok and all(g["ok"] for g in out["static"]["as_sliced"])
    ok = ok and (out["supports"] is None or out["supports"]["ok"])
    ok = ok and (out["strokes"] is None or out["strokes"]["ok"])
    if meshes is not None:
        req, contacts = mesh_requirements(asm)
        ms = mesh_check(meshes, float(asm.chord_error), req, contacts)
        out["mesh"] = ms.to_json()
        ok = ok and ms.verdict
    out["verdict"] = "pass" if ok else "fail"
    fails = [f"{p['a']}-{p['b']}" for p in out["static"]["failures"]]
    if sw is not None:
        fails += [f"{p['a']}-{p['b']} (swept)" for p in sw.failures]
    fails += [f"{g['a']}-{g['b']} (as sliced)" for g in out["static"]["as_sliced"] if not g["ok"]]
    fails += [f"{f['part']} (over air)" for f in (out["supports"] or {}).get("faces", []) if not f["ok"]]
    fails += [f"{v.get('block')}-{v.get('rail')} (stroke)" for v in ((out["strokes"] or {}).get("joints") or {}).values()
              if not v["ok"]]
    out["offending_pairs"] = sorted(set(fails))
    return out


def mesh_requirements(asm: Any) -> tuple[dict, list]:
    """The 3D gap each pair of parts must keep on a deliverable (meshes, the STEP's solids):
    ``({frozenset(a, b): gap, "default": gap}, contacts)``: a designed pair its smallest radial or axial
    gap, a support its contact gap, any other pair the process clearance; ``contacts`` (designed
    contacts, supports with each other) may touch."""
    rules = _Rules.of(asm)
    req: dict = {"default": min(rules.clearance, rules.axial)}
    for key, cs in rules.designed.items():
        req[key] = min(min(float(c.radial), float(c.axial or c.radial)) for c in cs)
    req.update(sup.support_mesh_requirements(asm))
    return req, list(asm.contacts) + sup.support_contacts(asm)


def checks_json(result: Mapping) -> str:
    return jsonio.dumps(result, indent=1, default=str)


def write_checks(out_dir: str | Path, result: Mapping) -> Path:
    """``checks.json`` without run times (those go to ``timings.json``, see :mod:`pipeline.jsonio`)."""
    path = Path(out_dir) / "checks.json"
    if "slice" not in result and path.is_file():  # the slicer round trip is its own step: keep it
        old = json.loads(path.read_text())
        if "slice" in old:
            result = dict(result, slice=old["slice"])
    result = json.loads(checks_json(result))
    jsonio.add_timings(out_dir, "checks.json", jsonio.pop_timings(result))
    return jsonio.write_json(Path(out_dir) / "checks.json", result)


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

