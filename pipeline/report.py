"""The build report: ``report.html`` (self-contained) and ``report.md`` (same content) of an output dir.

:func:`write_report` reads a built output directory (``pose.json`` required; ``manifest.json``,
``checks.json``, ``plan.json`` / ``assembly.json``, ``spec.yaml``, the STLs used when present), draws
the plots (:mod:`pipeline.plots`, PNGs beside the report), and writes both documents from one
document model, so they cannot disagree. Sections (HTML ``id`` in brackets):

1. Summary (``summary``): mechanism, process, pose, optimizer certificate, and a few sentences on why
   the pose is what it is.
2. Links (``links``): per link (per joint pair) nominal length, D_min, D_max, variability and the
   worst-case over- and undersize (``D_max - L``, ``L - D_min``).
3. Variability against orientation (``variability``): paper Figure 9.
4. The pose on the bed (``pose``): paper Figure 10.
5. Constraints (``constraints``): value, limit, margin (how far inside the limit; >= 0 is met).
6. Objective and naive poses (``objective``): the optimum, its certified lower bound and gap, and
   the poses a designer would pick without the tool (see :func:`naive_poses`).
7. Clearance (``clearance``): static check in the pose, swept check across the motion, circuit,
   mesh confirmation, and minimum gap against input angle.
8. Model (``model``): a rendering of the assembled 3D model.
9. Files (``files``): a link to every file in the directory.

Machine-readable numbers: every number shown in a table is a ``<td data-key="..." data-value="...">``
(``data-value`` is ``repr(float)``: exactly the JSON value), and the same ``{key: value}`` map is in
``<script type="application/json" id="numbers">`` (and in a ``json`` block at the end of the
Markdown). Keys: ``objective.value``, ``objective.lower_bound``, ``objective.gap``,
``links.<link>.{nominal,d_min,d_max,variability,oversize,undersize}`` (for links of three or more
joints ``links.<link>.pairs.<i>-<j>.<...>`` and ``links.<link>.variability``),
``constraints.<name>.{value,limit,margin}``, ``naive.<pose>.objective``, ``pose.psi_deg``,
``clearance.static.min_gap``, ``clearance.swept.min_gap``, ``clearance.swept.certified_min_gap``...
"""
from __future__ import annotations

import hashlib
import json
import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from . import jsonio
from .errors import PipelineError
from .document import Cell, Document, Image, Section, Table, to_html, to_markdown
from .outputs import load_output_plan as _load_plan, load_output_spec as _load_spec, read_json as _read_json

__all__ = ["write_report", "report_document", "naive_poses", "stretched_pose", "Document", "SECTIONS"]

SECTIONS = ("summary", "links", "variability", "pose", "constraints", "objective", "clearance",
            "accuracy", "slicer", "model", "files")
"""HTML ids of the report's sections, in order."""

IMAGES = {"variability": "variability.png", "pose": "pose.png", "clearance": "clearance.png",
          "accuracy": "accuracy.png", "accuracy_paths": "accuracy_paths.png", "model": "model.png",
          "pose_variability": "pose_variability.png"}


def _fmt(x: Any, nd: int = 6) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(v):
        return "inf" if v > 0 else ("-inf" if v < 0 else "nan")
    if v == 0:
        return "0"
    if abs(v) >= 1e4 or abs(v) < 1e-4:
        return f"{v:.{nd}g}"
    return f"{v:.{nd}f}".rstrip("0").rstrip(".") if nd > 0 else f"{v:.0f}"


class _Numbers:
    def __init__(self):
        self.map: dict[str, Any] = {}

    def cell(self, key: str, value: Any, nd: int = 6, unit: str = "") -> Cell:
        v = value
        if isinstance(v, (np.floating, np.integer)):
            v = v.item()
        if v is not None and not isinstance(v, (bool, str)):
            v = jsonio.clean(float(v)) if not isinstance(v, int) else v  # as every JSON file states it
        self.map[key] = v
        return Cell(_fmt(value, nd) + unit, key, v)


def _t(s: Any) -> Cell:
    return Cell(str(s))


# ====================================================================================== inputs
def build_margin(mech, pose: Mapping | None = None) -> float:
    """The bed margin the build optimized with: ``pose.json``'s ``bed_margin_mm`` when recorded, else
    what ``pipeline.build`` passes (the largest link outline radius, so every outline fits on the
    bed), never less than the spec's."""
    spec_m = float(mech.constraints.bed_margin)
    for k in ("bed_margin_mm", "margin_mm", "margin"):
        v = (pose or {}).get(k)
        if isinstance(v, (int, float)):
            return max(spec_m, float(v))
    try:
        from .fabrication import resolve

        fab = resolve(mech, check=False)
        return max(spec_m, max(float(max(lf.instance.outline.radii)) for lf in fab.links.values()))
    except Exception:  # noqa: BLE001 - fall back to the spec's margin
        return spec_m


def _objective_words(kind: str) -> str:
    if kind == "accuracy":
        return ("accuracy: the output point's proved worst-case deviation over the range, with a remainder bound that "
                "holds for every build pose (pipeline.optimizer.output_accuracy; pose.json's accuracy gives the pose's "
                "own, tighter worst case)")
    if kind == "accuracy_p997":
        return ("accuracy_p997: the output point's Monte Carlo 99.7 % deviation (common random numbers), found by local "
                "search: statistical, NOT certified")
    return f"{kind} of the link-length variabilities (D_max - D_min, paper eq. 6), ground link included"


def _problem(mech, margin: float | None = None):
    from .kinematics import Linkage
    from .optimizer import parametrization as _parametrization, problem_for

    from .accuracy import objective_clearances

    return problem_for(mech, _parametrization(mech, Linkage), objective_clearances(mech), margin=margin)


# ====================================================================================== naive poses
def _spread(pos: np.ndarray) -> np.ndarray:
    """Joint spread of each pose (K, J, 2) -> (K,): root-mean-square distance of the joints from
    their centroid (large when stretched out, small when folded up)."""
    c = pos - pos.mean(axis=1, keepdims=True)
    return np.sqrt(np.einsum("kjx,kjx->k", c, c) / pos.shape[1])


def _input_samples(m: int, rng) -> np.ndarray:
    if m == 0:
        return np.zeros((1, 0))
    if m == 1:
        return np.linspace(0, 2 * np.pi, 3600, endpoint=False)[:, None]
    if m == 2:
        g = np.linspace(0, 2 * np.pi, 240, endpoint=False)
        a, b = np.meshgrid(g, g, indexing="ij")
        return np.stack([a.ravel(), b.ravel()], -1)
    return rng.uniform(0, 2 * np.pi, (60000, m))


def _extreme_pose(P, sense: int, ground_deg: float):
    """Inputs and branch maximizing (sense=+1) or minimizing (-1) the joint spread (:func:`_spread`), with the
    ground link's first pair along ``ground_deg``; placed with the joints' bounding box on the bed
    centre. Returns (positions dict, inputs_deg, branch) or None when nothing closes."""
    rng = np.random.default_rng(0)
    th = _input_samples(P.m, rng)
    g = P.mech.ground
    gj = list(P.mech.links[g].joints)
    best = None
    for br in P.branch_sets:
        q = np.column_stack([np.zeros(len(th)), th] + ([np.zeros((len(th), 2))] if not P.uniform else []))
        pos, ok = P.poses(q, br)
        if not ok.any():
            continue
        dia = np.where(ok, _spread(pos), -np.inf if sense > 0 else np.inf)
        k = int(np.argmax(dia) if sense > 0 else np.argmin(dia))
        val = float(dia[k])
        # refine the inputs (pattern search on the spread)
        x = th[k].copy()
        step = np.full(P.m, 2 * np.pi / 3600 if P.m == 1 else 2 * np.pi / 240)
        for _ in range(80 if P.m else 0):
            cand = np.concatenate([x + np.eye(P.m) * step, x - np.eye(P.m) * step])
            qc = np.column_stack([np.zeros(len(cand)), cand] + ([np.zeros((len(cand), 2))] if not P.uniform else []))
            pc, okc = P.poses(qc, br)
            dc = np.where(okc, _spread(pc), -np.inf if sense > 0 else np.inf)
            j = int(np.argmax(dc) if sense > 0 else np.argmin(dc))
            if (sense > 0 and dc[j] > val) or (sense < 0 and dc[j] < val):
                x, val = cand[j], float(dc[j])
            else:
                step = step / 4
                if np.all(step < 1e-12):
                    break
        if best is None or (sense > 0 and val > best[0] + 1e-9) or (sense < 0 and val < best[0] - 1e-9):
            best = (val, x, br)
    if best is None:
        return None
    _, x, br = best
    q = np.concatenate([[0.0], x] + ([np.zeros(2)] if not P.uniform else []))[None]
    pos, ok = P.poses(q, br)
    pos = pos[0]
    # rotate so the ground's first pair points along ground_deg, then centre the bounding box
    jidx = {j: k for k, j in enumerate(P.joints)}
    v = pos[jidx[gj[1]]] - pos[jidx[gj[0]]] if len(gj) > 1 else np.array([1.0, 0.0])
    rot = math.radians(ground_deg) - math.atan2(v[1], v[0])
    c, s = math.cos(rot), math.sin(rot)
    pos = pos @ np.array([[c, s], [-s, c]])
    centre = 0.5 * (pos.min(0) + pos.max(0))
    pos = pos - centre + 0.5 * np.array(P.bed)
    positions = {j: (float(pos[k, 0]), float(pos[k, 1])) for k, j in enumerate(P.joints)}
    inputs = {getattr(inp, "link", f"input{k}"): float(np.degrees(x[k]) % 360) for k, inp in enumerate(P.lk.inputs)}
    return positions, inputs, tuple(int(b) for b in br), rot


def stretched_pose(P) -> dict | None:
    """"Fully stretched": the ground link along +X (its first joint pair, machine X axis), the inputs
    (and branch) that spread the joints farthest apart (largest root-mean-square distance of the joints
    from their centroid, searched over the inputs on a grid and refined), the joints' bounding box on
    the bed centre. The constraints are not imposed: whether the pose meets them is reported."""
    r = _extreme_pose(P, +1, 0.0)
    return None if r is None else {"positions": r[0], "inputs_deg": r[1], "branches": r[2], "psi": r[3]}


def folded_pose(P) -> dict | None:
    """"Fully folded along Y": the ground along +Y (the tighter axis of the paper's regions), the inputs
    that bring the joints closest together (smallest joint spread), bounding box centred. The pose the
    paper says intuition suggests; usually ruled out by the link angle limits."""
    r = _extreme_pose(P, -1, 90.0)
    return None if r is None else {"positions": r[0], "inputs_deg": r[1], "branches": r[2], "psi": r[3]}


NAIVE = {
    "stretched": ("fully stretched along X",
                  "ground link along machine +X, inputs spreading the joints farthest apart "
                  "(largest RMS distance from their centroid), bounding box on the bed centre"),
    "folded": ("fully folded along Y",
               "ground link along machine +Y, inputs bringing the joints closest together "
               "(smallest RMS distance from their centroid), bounding box on the bed centre"),
    "drawn": ("as drawn in the spec", "the spec's pose: key, evaluated where it is drawn"),
}


def naive_poses(mech, P=None) -> list[dict]:
    """Poses a designer would pick without the tool, each evaluated exactly like the optimum
    (``optimizer.evaluate_pose``): ``{name, label, definition, positions, objective, feasible,
    violated [names], constraints}``: ``stretched`` (see :func:`stretched_pose`), and ``drawn`` when the
    spec gives a pose. (:func:`folded_pose` is available but not reported: a mechanism whose lengths do
    not allow a fully collinear fold has no well-defined "folded" pose.)"""
    from .optimizer import evaluate_pose

    P = P or _problem(mech, build_margin(mech))
    out = []
    cands = [("stretched", stretched_pose(P))]
    if getattr(mech, "drawn_pose", None):
        cands.append(("drawn", {"positions": {j: tuple(map(float, v)) for j, v in mech.drawn_pose.items()}}))
    for name, pz in cands:
        if pz is None:
            continue
        ev = evaluate_pose(P, pz["positions"], pz.get("psi") if P.lk.prismatic else None)
        viol = [k for k, c in ev["constraints"].items() if not c["satisfied"]]
        label, definition = NAIVE[name]
        out.append({"name": name, "label": label, "definition": definition, "positions": pz["positions"],
                    "inputs_deg": pz.get("inputs_deg"), "objective": float(ev["objective"]),
                    "feasible": not viol, "violated": viol, "constraints": ev["constraints"],
                    "links": ev["links"]})
    return out


# ====================================================================================== building
def _margin(c: Mapping) -> float | None:
    try:
        v, lim = float(c["value"]), float(c["limit"])
    except (KeyError, TypeError, ValueError):
        return None
    return jsonio.difference(v, lim) if c.get("sense", ">=") == ">=" else jsonio.difference(lim, v)


def _file_rows(d: Path, manifest: dict | None, N: _Numbers, extra: Sequence[str]) -> list[list[Cell]]:
    """One row per file of the finished output. The report is written before the final manifest,
    so "listed in" follows the rule that manifest applies (:func:`pipeline.export.manifest.listed`):
    every file but manifest.json, hashed except the UNHASHED ones (run times). Sizes and hashes of
    the report's own pages are not shown (they would have to contain themselves)."""
    from .export.manifest import UNHASHED, listed

    files = (manifest or {}).get("files") or {}
    hashed = {p.relative_to(d).as_posix() for p in listed(d)} | set(extra)
    names = sorted(hashed | {k for k in UNHASHED if (d / k).is_file()} | {"manifest.json"})
    rows = []
    for rel in names:
        p = d / rel
        ent = files.get(rel) if isinstance(files, Mapping) else None
        own = rel in extra or rel == "manifest.json" or rel in UNHASHED
        size = p.stat().st_size if p.exists() and not own else None
        sha = (ent or {}).get("sha256") if isinstance(ent, Mapping) and not own else None
        if sha is None and not own and p.exists() and size is not None and size < 50_000_000:
            sha = hashlib.sha256(p.read_bytes()).hexdigest()
        where = ("manifest" if rel in hashed else "manifest, not hashed" if rel in UNHASHED else "-")
        rows.append([Cell(rel, href=rel), _t(_describe(rel)), _t("-" if size is None else f"{size:,} B"),
                     _t((sha or "-")[:16] + ("..." if sha else "")), _t(where)])
    return rows


def _describe(rel: str) -> str:
    n = rel.rsplit("/", 1)[-1]
    ext = n.rsplit(".", 1)[-1].lower() if "." in n else ""
    known = {"pose.json": "optimizer result (pose, distances, certificate)", "manifest.json": "files, hashes, versions",
             "checks.json": "clearance and interference checks", "plan.json": "2.5D plan of the parts",
             "assembly.json": "2.5D plan of the parts", "spec.yaml": "the spec it was built from",
             "build_plan.json": "SDM planner hand-off (insertion order, machine coordinates)",
             "report.html": "this report", "report.md": "this report (Markdown)",
             "timings.json": "run times of the build steps and checks (differ from run to run)"}
    if n in known:
        return known[n]
    if rel.startswith("parts/") and ext == "stl":
        return "one part alone, in place (STL)"
    return {"stl": "everything as placed, print in place (STL)", "3mf": "printers: one object, a named volume per part, print settings",
            "step": "B-rep assembly, named colored solids", "glb": "viewer model", "png": "report figure"}.get(ext, "")


def report_document(out_dir: str | Path, *, draw: bool = True, timings: dict | None = None) -> Document:
    """Read ``out_dir``, draw the plots (when ``draw``) and return the report's document model."""
    from . import plots

    t0 = time.perf_counter()
    tm = timings if timings is not None else {}
    d = Path(out_dir)
    pose = _read_json(d / "pose.json")
    if not pose:
        raise PipelineError(f"{d}: no pose.json (build the mechanism first)")
    manifest = _read_json(d / "manifest.json")
    checks = _read_json(d / "checks.json")
    mech, spec_path = _load_spec(d, pose, manifest)
    asm, plan_file = _load_plan(d)
    margin = build_margin(mech, pose)
    P = _problem(mech, margin)
    tm["load"] = time.perf_counter() - t0
    N = _Numbers()
    name = pose.get("mechanism", mech.name)
    sections: list[Section] = []
    obj = pose.get("objective", {})
    ps = pose.get("pose", {})

    # ------------------------------------------------------------------ curves (numbers + figure 9)
    t = time.perf_counter()
    curves = plots.variability_curves(P, pose["joints"], optima=pose.get("optimal_orientations"),
                                      psi_deg=ps.get("psi_deg"))
    tm["curves"] = time.perf_counter() - t

    # ------------------------------------------------------------------ naive poses
    t = time.perf_counter()
    naive = naive_poses(mech, P)
    tm["naive"] = time.perf_counter() - t

    # ------------------------------------------------------------------ 1. summary
    S = Section("summary", "Summary")
    fab = getattr(mech, "fabrication", None)
    process = (manifest or {}).get("process") or (asm.process if asm else None) or getattr(fab, "process", "fdm")
    field_kind = getattr(mech.field, "kind", "uniform")
    n_links, n_joints = len(mech.links), len(mech.joint_names)
    default_region = (mech.raw.get("process", {}) or {}).get("tolerance") if hasattr(mech, "raw") else None
    rows = [
        [_t("mechanism"), _t(f"{name}: {n_links} link{'s' * (n_links != 1)}, {n_joints} joints, ground {mech.ground}, "
                               f"{P.m} input{'s' * (P.m != 1)}")],
        [_t("spec"), _t((spec_path.name if spec_path.parent.resolve() == d.resolve() else str(spec_path))
                        + (f" (copy of {pose['spec']})" if pose.get("spec") else "")
                        + f", sha256 {mech.spec_hash[:16]}...")],
        [_t("process"), _t(f"{process}; bed {mech.bed[0]:g} x {mech.bed[1]:g} mm; default tolerance region "
                           f"{json.dumps(default_region) if default_region else '-'}; field {field_kind}")],
        [_t("objective"), _t(_objective_words(obj.get("kind", P.kind)))],
        [_t("chosen pose"), _t(f"psi {ps.get('psi_deg', 0):.4f} deg"
                               + "".join(f", {k} {v:.4f} deg" for k, v in (ps.get("inputs_deg") or {}).items())
                               + (f", branch {ps['branch']}" if ps.get("branch") else "")
                               + (f", offset ({ps['offset'][0]:.3f}, {ps['offset'][1]:.3f}) mm" if ps.get("offset") else "")
                               + (f"; {ps['placement']}" if ps.get("placement") else ""))],
        [_t("objective value"), N.cell("objective.value", obj.get("value"), 8, " mm")],
        [_t("certified lower bound"), N.cell("objective.lower_bound", obj.get("lower_bound"), 8, " mm")],
        [_t("relative gap"), N.cell("objective.gap", obj.get("gap"), 3)],
        [_t("certified"), _t("yes" if obj.get("certified") else "NO (search stopped early)")],
    ]
    srch = pose.get("search") or {}
    if srch:
        rows.append([_t("search"), _t(f"{srch.get('boxes', '-')} boxes, "
                                      f"{srch.get('branch_sets', '-')} branch combination(s) (run times: timings.json)")])
        for k, fl in enumerate(srch.get("link_floors") or []):  # a link alone bounds a max (optimizer/floors.py)
            rows.append([_t(f"link floor: the {fl.get('link')} link alone on the bed varies at least "
                            f"({fl.get('boxes')} boxes, {fl.get('stop')})"),
                         N.cell(f"search.link_floors.{k}.lower_bound", fl.get("lower_bound"), 8, " mm")])
    rows.insert(5, [_t("rotation psi (deg)"), N.cell("pose.psi_deg", ps.get("psi_deg"), 6)])
    for k, (inp, v) in enumerate((ps.get("inputs_deg") or {}).items()):
        rows.insert(6 + k, [_t(f"input {inp} (deg)"), N.cell(f"pose.inputs_deg.{inp}", v, 6)])
    if asm is not None:
        rows.append([_t("fabrication"), _t(f"{len(asm.parts)} parts, layers "
                                           + ", ".join(f"{k} {v}" for k, v in asm.layers.items())
                                           + f"; height {asm.height:.2f} mm; chord error {asm.chord_error:g} mm; "
                                           f"clearance {asm.clearance:g} mm, axial gap {asm.axial_gap:g} mm")])
    if checks:
        rows.append([_t("checks verdict"), _t(str(checks.get("verdict", "-")).upper())])
    if manifest and manifest.get("spec_hash") and manifest["spec_hash"] != mech.spec_hash:
        rows.append([_t("warning"), _t("the spec changed since the build (hash differs from the manifest)")])
    if not obj.get("certified"):
        S.blocks.append(f"NOT certified: the search stopped at relative gap {_fmt(obj.get('gap'), 3)} before it proved "
                        f"this pose optimal. Its objective {_fmt(obj.get('value'), 8)} mm may exceed the optimum, which "
                        f"is at least {_fmt(obj.get('lower_bound'), 8)} mm; give the search more time "
                        "(--time-limit) or a looser --gap.")
    S.blocks.append(Table(["item", "value"], rows))
    S.blocks.append(_why(mech, pose, curves, naive))
    sections.append(S)

    # ------------------------------------------------------------------ 2. links
    S = Section("links", "Links: nominal length, extremal distances, variability")
    rows = []
    for ln, L in pose.get("links", {}).items():
        if "pairs" in L:
            for pr in L["pairs"]:
                i, j = pr["joints"]
                k = f"links.{ln}.pairs.{i}-{j}"
                rows.append(_link_row(N, k, f"{ln} ({i}-{j})", pr))
            rows.append([_t(f"{ln} (total)"), _t(""), _t(""), _t(""), N.cell(f"links.{ln}.variability", L["variability"], 6),
                         _t(""), _t("")])
        else:
            i, j = L["joints"]
            rows.append(_link_row(N, f"links.{ln}", f"{ln} ({i}-{j})", L))
    S.blocks.append(Table(["link (joints)", "nominal L (mm)", "D_min (mm)", "D_max (mm)", "variability (mm)",
                           "oversize D_max-L (mm)", "undersize L-D_min (mm)"], rows,
                          "Worst case over all joint placements inside the tolerance regions (exact)."))
    _rails_block(S, N, pose, (checks or {}).get("strokes"))
    sections.append(S)

    # ------------------------------------------------------------------ 3. variability (figure 9)
    S = Section("variability", "Variability against orientation (paper Figure 9)")
    t = time.perf_counter()
    if draw:
        plots.plot_variability(curves, d / IMAGES["variability"], title=f"{name}: link variability against orientation")
    tm["plot_variability"] = time.perf_counter() - t
    S.blocks.append("Each link's variability D_max - D_min (exact) as the link is turned on the bed, the regions "
                    "keeping the machine's axes" + (" and their size as scaled by the field at the chosen pose"
                                                    if not P.uniform else "")
                    + ". The red dot is the chosen orientation; the dotted line the first-order estimate "
                    "w_i(u) + w_j(u) (the two regions' widths along the link).")
    S.blocks.append(Image(IMAGES["variability"], "variability against orientation, per link"))
    rows = []
    for c in curves:
        rows.append([_t(c["link"]), N.cell(f"orientation.{c['link']}.chosen_deg", c["chosen_deg"], 4),
                     N.cell(f"orientation.{c['link']}.chosen_variability", c["chosen_value"], 6),
                     N.cell(f"orientation.{c['link']}.best_deg", c["min_deg"], 4),
                     N.cell(f"orientation.{c['link']}.best_variability", c["min_value"], 6)])
    S.blocks.append(Table(["link", "chosen orientation (deg)", "variability there (mm)",
                           "best orientation alone (deg)", "best variability alone (mm)"], rows,
                          "'Alone': the link's own minimum, ignoring the rest of the mechanism and the constraints."))
    opts = pose.get("optimal_orientations") or []
    if opts:
        rows = [[_t(str(k + 1)), N.cell(f"optimal_orientations.{k}.angle_deg", o["angle_deg"], 6),
                 _t(f"{o.get('from_deg', float('nan')):.6f} .. {o.get('to_deg', float('nan')):.6f}"),
                 N.cell(f"optimal_orientations.{k}.value", o["value"], 8)] for k, o in enumerate(opts)]
        S.blocks.append(Table(["optimum", "orientation psi (deg)", "certified interval (deg)", "variability (mm)"], rows,
                              f"Every optimal orientation of the single link ({len(opts)}), certified."))
    sections.append(S)

    # ------------------------------------------------------------------ 4. pose (figure 10)
    S = Section("pose", "The pose on the bed (paper Figure 10)")
    outlines, holes, colors = {}, {}, {}
    if asm is not None:
        for p in asm.parts:
            if p.kind == "link" and p.link:
                outlines[p.link] = p.prisms[0].profile.polyline()
                holes[p.link] = [(h.center, h.r) for h in p.prisms[0].holes]
                colors[p.link] = p.color
    t = time.perf_counter()
    mag = plots.pose_magnification(mech, pose["joints"])
    if draw:
        plots.plot_pose(mech, pose["joints"], d / IMAGES["pose"], outlines=outlines or None, holes=holes,
                        magnification=mag, colors=colors or None, title=f"{name}: chosen build pose")
    tm["plot_pose"] = time.perf_counter() - t
    N.cell("pose.magnification", mag)
    S.blocks.append(f"Left: the whole bed to scale, with the bed margin and the link outlines. Right: close-up with "
                    f"every tolerance region drawn magnified x{mag:g} (in the machine's axes"
                    + ("" if P.uniform else ", scaled by the field at its joint") + ").")
    S.blocks.append(Image(IMAGES["pose"], f"chosen pose on the bed, tolerance regions x{mag:g}"))
    rows = []
    sreg = plots._scaled_regions(mech, pose["joints"])
    for j in mech.joint_names:
        x, y = pose["joints"][j]
        R, s = sreg[j]
        rows.append([_t(j), N.cell(f"joints.{j}.x", x, 4), N.cell(f"joints.{j}.y", y, 4),
                     _t(plots._region_label(R)), _t(f"{s[0]:.4f}, {s[1]:.4f}")])
    S.blocks.append(Table(["joint", "x (mm)", "y (mm)", "tolerance region (machine axes)", "field scale sx, sy"], rows))
    sections.append(S)

    # ------------------------------------------------------------------ 5. constraints
    S = Section("constraints", "Constraints")
    rows = []
    for cn, c in (pose.get("constraints") or {}).items():
        m = _margin(c)
        rows.append([_t(cn), N.cell(f"constraints.{cn}.value", c.get("value"), 6), _t(c.get("sense", "")),
                     N.cell(f"constraints.{cn}.limit", c.get("limit"), 6), N.cell(f"constraints.{cn}.margin", m, 6),
                     _t("met" if c.get("satisfied") else "VIOLATED")
                     ])
    S.blocks.append(Table(["constraint", "value", "sense", "limit", "margin", "status"], rows,
                          "Margin: how far inside its limit the pose is (value - limit for >=, limit - value for <=); "
                          "a margin near 0 is an active constraint that shapes the pose. bed_margin is reported as "
                          "the slack beyond the required margin."))
    sections.append(S)

    # ------------------------------------------------------------------ 6. objective vs naive
    S = Section("objective", "Objective, certificate, and the poses a designer would pick")
    val = obj.get("value")
    lb = obj.get("lower_bound")
    S.blocks.append(f"The optimizer's objective is {_fmt(val, 8)} mm; no feasible pose has an objective below "
                    f"the certified lower bound {_fmt(lb, 8)} mm (relative gap {_fmt(obj.get('gap'), 3)}).")
    rows = [[_t("optimum (this build)"), _t("certified branch and bound over every feasible pose"),
             N.cell("naive.optimum.objective", val, 8), _t("0 %"), _t("yes")]]
    for nv in naive:
        rel = (nv["objective"] / val - 1.0) * 100 if val else float("nan")
        rows.append([_t(nv["label"]), _t(nv["definition"]), N.cell(f"naive.{nv['name']}.objective", nv["objective"], 8),
                     N.cell(f"naive.{nv['name']}.worse_percent", rel, 2, " %"),
                     _t("yes" if nv["feasible"] else "NO: violates " + ", ".join(nv["violated"]))])
        N.map[f"naive.{nv['name']}.feasible"] = nv["feasible"]
    S.blocks.append(Table(["pose", "definition", "objective (mm)", "worse than optimum", "feasible"], rows,
                          f"Each evaluated exactly like the optimum, with the constraints of the build "
                          f"(bed margin {margin:g} mm: the link outlines must fit on the bed)."))
    rows = []
    for nv in naive:
        rows.append([_t(nv["label"]), _t(", ".join(f"{j} ({x:.2f}, {y:.2f})" for j, (x, y) in nv["positions"].items())),
                     _t(", ".join(f"{k} {v:.2f} deg" for k, v in (nv.get("inputs_deg") or {}).items()) or "-")])
    if rows:
        S.blocks.append(Table(["pose", "joints (mm)", "inputs"], rows))
    sections.append(S)

    # ------------------------------------------------------------------ 7. clearance
    S = Section("clearance", "Clearance and interference")
    t = time.perf_counter()
    _clearance_section(S, N, checks, mech, asm, d, draw, name)
    tm["clearance"] = time.perf_counter() - t
    sections.append(S)

    # ------------------------------------------------------------------ 7a. output-point accuracy
    S = Section("accuracy", "How accurately the output point moves")
    if (pose or {}).get("accuracy"):
        t = time.perf_counter()
        _accuracy_section(S, N, pose["accuracy"])
        if "error" not in pose["accuracy"]:
            _accuracy_plot(S, mech, pose, d, draw, name)
        if isinstance(pose.get("comparison"), Mapping):
            _comparison_section(S, N, mech, pose, d, draw, name)
        tm["accuracy"] = time.perf_counter() - t
    else:
        S.blocks.append("Not computed: the spec names no output point (accuracy: {point: {link: L, at: [x, y]}}).")
    sections.append(S)

    # ------------------------------------------------------------------ 7b. slicer round trip
    S = Section("slicer", "The slicer round trip (the 3MF sliced, the G-code read back)")
    # checks.json's entry only (verdict and checks): the slicer's own figures vary a little from run to
    # run and are in slice.json, so that the report stays reproducible
    _slicer_section(S, N, (checks or {}).get("slice"))
    sections.append(S)

    # ------------------------------------------------------------------ 8. model
    S = Section("model", "The assembled model")
    t = time.perf_counter()
    stls = []
    if asm is not None and all((d / "parts" / f"{p.name}.stl").exists() for p in asm.parts):
        stls = [(d / "parts" / f"{p.name}.stl", p.color) for p in asm.parts]
    elif (d / f"{name}.stl").exists():
        stls = [(d / f"{name}.stl", None)]
    if stls:
        if draw:
            meshes = plots.load_meshes(stls)
            plots.plot_model(meshes, d / IMAGES["model"], title=f"{name}: assembled, as printed (orthographic)")
        S.blocks.append(f"Rendered from {', '.join(p.relative_to(d).as_posix() for p, _ in stls)} "
                        "(orthographic, flat shaded).")
        S.blocks.append(Image(IMAGES["model"], "assembled 3D model"))
    else:
        S.blocks.append("No STL in this directory: the CAD stage did not run.")
    tm["model"] = time.perf_counter() - t
    sections.append(S)

    # ------------------------------------------------------------------ 9. files
    S = Section("files", "Files")
    S.blocks.append(Table(["file", "what", "size", "sha256", "listed in"],
                          _file_rows(d, manifest, N, ["report.html", "report.md"]),
                          "Every file in the directory; sizes and hashes as manifest.json lists them (the report's "
                          "own pages, manifest.json and timings.json carry none: they cannot hash themselves, "
                          "or differ from run to run)."))
    sections.append(S)
    tm["document"] = time.perf_counter() - t0
    return Document(f"{name}: build report", sections, N.map)


def _link_row(N: _Numbers, k: str, label: str, L: Mapping) -> list[Cell]:
    nom, dmin, dmax = L.get("nominal"), L.get("d_min"), L.get("d_max")
    over = None if dmax is None or nom is None else jsonio.difference(dmax, nom)
    under = None if dmin is None or nom is None else jsonio.difference(nom, dmin)
    return [_t(label), N.cell(f"{k}.nominal", nom, 4), N.cell(f"{k}.d_min", dmin, 6), N.cell(f"{k}.d_max", dmax, 6),
            N.cell(f"{k}.variability", L.get("variability"), 6), N.cell(f"{k}.oversize", over, 6),
            N.cell(f"{k}.undersize", under, 6)]


def _rails_block(S: Section, N: _Numbers, pose: Mapping, strokes: Mapping | None) -> None:
    """Prismatic joints: each rail's sliding line as placed (pose.json ``prismatic``): the offsets of its
    defining points from the line, their variability and the direction's range; the stroke and the
    block's certified station range over the motion (checks.json ``strokes``)."""
    rails = pose.get("prismatic") or {}
    if not rails:
        return
    rows = []
    for j, r in rails.items():
        for pt, o in (r.get("offsets") or {}).items():
            k = f"prismatic.{j}.offsets.{pt}"
            rows.append([_t(f"{j}: {pt} from {r['rail']}'s line"), N.cell(f"{k}.nominal", o.get("nominal"), 4),
                         N.cell(f"{k}.h_min", o.get("h_min"), 6), N.cell(f"{k}.h_max", o.get("h_max"), 6),
                         N.cell(f"{k}.variability", o.get("variability"), 6)])
        lo, hi = r.get("direction_deg") or (None, None)
        rows.append([_t(f"{j}: rail {r['rail']}, block {r['block']} (total)"), _t(""),
                     _t("" if lo is None else f"direction {_fmt(lo, 4)} deg"),
                     _t("" if hi is None else f"direction {_fmt(hi, 4)} deg"),
                     N.cell(f"prismatic.{j}.variability", r.get("variability"), 6)])
    S.blocks.append(Table(["prismatic joint: point", "nominal offset (mm)", "h_min (mm)", "h_max (mm)",
                           "variability (mm)"], rows,
                          "A rail is a line placed through its defining points: the offsets of the points "
                          "riding on it and the line's direction vary with the placements (exact, box and "
                          "polygon regions); the rail link's variability adds them."))
    js = (strokes or {}).get("joints") or {}
    if js:
        S.blocks.append(Table(["prismatic joint", "stroke (mm)", "station over the motion, certified (mm)", "captive"],
                              [[_t(j), _t("{:g} .. {:g}".format(*s["stroke"])),
                                _t("{} .. {}".format(*(_fmt(v, 4) for v in s["station_certified"]))
                                   if s.get("station_certified") else s.get("error", "-")),
                                _t("yes" if s.get("ok") else "NO")] for j, s in js.items()],
                              "The block's station along its rail, enclosed over the whole working motion by "
                              "the interval kinematics: inside the stroke (and a linear guide's travel), the block stays captive."))


def _why(mech, pose, curves, naive) -> str:
    """A few sentences on why the pose is what it is (generated from the numbers)."""
    obj = pose.get("objective", {})
    val = float(obj.get("value") or 0.0)
    parts = []
    alone = sum(c["min_value"] for c in curves)
    worst = max(curves, key=lambda c: c["chosen_value"] - c["min_value"]) if curves else None
    if len(curves) == 1:
        c = curves[0]
        parts.append(f"A single link varies least along the regions' tighter direction: the chosen orientation "
                     f"{c['chosen_deg']:.2f} deg gives {c['chosen_value']:.6f} mm against up to "
                     f"{float(np.max(c['total'])):.6f} mm in the worst orientation.")
    elif curves:
        parts.append(f"If every link could lie in its own best orientation the total would be {alone:.6f} mm; the "
                     f"linkage ties the links together, so the optimum {val:.6f} mm is the best compromise "
                     f"(the link furthest from its own best is {worst['link']}, at {worst['chosen_deg']:.1f} deg "
                     f"instead of {worst['min_deg']:.1f} deg).")
    active = [n for n, c in (pose.get("constraints") or {}).items()
              if (_margin(c) is not None and abs(_margin(c)) <= 1e-6 * max(1.0, abs(float(c.get("limit") or 1.0))))]
    if active:
        parts.append("Active constraints (at their limit): " + ", ".join(active) + ".")
    for nv in naive:
        if nv["name"] == "folded" and not nv["feasible"]:
            parts.append(f"The fully folded pose the regions suggest ({nv['objective']:.6f} mm) is ruled out by "
                         + ", ".join(nv["violated"]) + ".")
        elif nv["name"] == "stretched" and val:
            parts.append(f"Building it fully stretched along X would give {nv['objective']:.6f} mm "
                         f"({(nv['objective'] / val - 1) * 100:+.1f} %)" + ("" if nv["feasible"] else
                                                                             " and is infeasible") + ".")
        elif nv["name"] == "drawn" and val:
            parts.append(f"The pose as drawn in the spec gives {nv['objective']:.6f} mm "
                         f"({(nv['objective'] / val - 1) * 100:+.1f} %)" + ("" if nv["feasible"] else ", infeasible") + ".")
    return " ".join(parts)


def _accuracy_section(S: Section, N: _Numbers, acc: Mapping) -> None:
    """pose.json["accuracy"]: the proved worst case beside its exact lower bound, and the Monte Carlo."""
    p = acc["point"]
    if "error" in acc:
        N.map["accuracy.error"] = acc["error"]
        S.blocks.append(f"NOT certified for the point at ({_fmt(p['at'][0], 3)}, {_fmt(p['at'][1], 3)}) on link "
                        f"{p['link']}: {acc['error']}. No figure is given rather than one that is not proved.")
        return
    lo, hi = acc["range_deg"]
    S.blocks.append(f"The point at ({_fmt(p['at'][0], 3)}, {_fmt(p['at'][1], 3)}) on link {p['link']}, input "
                    f"{_fmt(lo, 2)} .. {_fmt(hi, 2)} deg: its distance from the designed path, in the ground link's "
                    "frame, with every joint placed anywhere in its tolerance region (the build pose's field scale) "
                    "and every pin anywhere within its radial clearance. The worst case is proved (first order from "
                    "the exact sensitivities, plus a rigorous bound on the remainder, over the whole continuous range); "
                    "the lower bound is an admissible error solved exactly, so the true worst lies between the two.")
    rows = [[_t("worst case (proved)"), N.cell("accuracy.worst_case_mm", acc["worst_case_mm"], 4, " mm"),
             _t(f"at {_fmt(acc['worst_at_deg'], 2)} deg; first order {_fmt(acc.get('first_order_mm'), 4)} + remainder "
                f"{_fmt(acc.get('remainder_mm'), 4)} mm")],
            [_t("placement errors alone"), N.cell("accuracy.placement_mm", acc["placement_mm"], 4, " mm"), _t("proved")],
            [_t("clearance alone"), N.cell("accuracy.clearance_mm", acc["clearance_mm"], 4, " mm"), _t("proved")],
            [_t("lower bound"), N.cell("accuracy.lower_bound_mm", acc["lower_bound_mm"], 4, " mm"),
             _t("extreme errors of the first-order maximiser, solved exactly")]]
    mc = acc.get("monte_carlo")
    if mc:
        for k, label in (("p50_mm", "median"), ("p95_mm", "95 %"), ("p997_mm", "99.7 %"), ("max_mm", "max")):
            rows.append([_t(f"Monte Carlo {label}"), N.cell(f"accuracy.monte_carlo.{k}", mc[k], 4, " mm"),
                         _t(f"{mc['samples']} built samples, seed {mc['seed']}, largest deviation over the range")])
    S.blocks.append(Table(["figure", "deviation", "how"], rows,
                          "Monte Carlo: placement errors uniform in their regions, each clearance offset uniform in "
                          "its disc and held in the ground frame over the motion; every sample solved exactly."))


def _comparison_section(S: Section, N: _Numbers, mech, pose: Mapping, d: Path, draw: bool, name: str) -> None:
    """pose.json["comparison"]: the pose chosen for accuracy beside the pose chosen for link variability."""
    from . import plots

    cmp_ = pose["comparison"]
    ch, vo = cmp_["chosen"], cmp_["variability_optimal"]
    o = pose.get("objective") or {}
    S.blocks.append(f"The pose chosen for accuracy (objective {ch['objective']}, "
                    + ("certified" if o.get("certified") else f"NOT certified: {o.get('stop', '')}")
                    + ") beside the pose chosen for link variability (objective sum, "
                    + ("certified" if vo.get("certified") else f"NOT certified, gap {_fmt(vo.get('gap'), 3)}")
                    + "). Every figure of both is computed the same way at its own pose.")
    rows = []
    for key, label in (("worst_case_mm", "worst case (proved)"), ("placement_mm", "placement alone"),
                       ("clearance_mm", "clearance alone"), ("lower_bound_mm", "accuracy lower bound"),
                       ("p997_mm", "Monte Carlo 99.7 %")):
        if key in ch["accuracy"] or key in vo["accuracy"]:
            rows.append([_t(label), N.cell(f"comparison.chosen.{key}", ch["accuracy"].get(key), 4, " mm"),
                         N.cell(f"comparison.variability_optimal.{key}", vo["accuracy"].get(key), 4, " mm")])
    rows.append([_t("sum of link variabilities"), N.cell("comparison.chosen.variability_sum_mm", ch["variability_sum_mm"], 4, " mm"),
                 N.cell("comparison.variability_optimal.variability_sum_mm", vo["variability_sum_mm"], 4, " mm")])
    for l in ch["links_mm"]:
        rows.append([_t(f"variability of {l}"), _t(f"{_fmt(ch['links_mm'][l], 4)} mm"),
                     _t(f"{_fmt(vo['links_mm'].get(l), 4)} mm")])
    S.blocks.append(Table(["figure", "pose chosen for accuracy", "pose chosen for link variability"], rows))
    if draw:
        mag = plots.pose_magnification(mech, pose["joints"])
        plots.plot_pose(mech, {j: tuple(v) for j, v in vo["joints"].items()}, d / IMAGES["pose_variability"],
                        magnification=mag, title=f"{name}: the pose chosen for link variability")
    S.blocks.append(Image(IMAGES["pose"], "the chosen (accuracy) pose"))
    S.blocks.append(Image(IMAGES["pose_variability"], "the pose chosen for link variability, same magnification"))


def _accuracy_plot(S: Section, mech, pose: Mapping, d: Path, draw: bool, name: str, samples: int = 2000) -> None:
    """The deviation against the input angle: the worst case per cell over Monte Carlo percentiles
    (recomputed from the spec and the pose: seeded, so the picture is reproducible)."""
    from . import accuracy, plots
    from .errors import PipelineError

    if not draw:
        return
    try:
        m = accuracy.model_for(mech, pose["joints"])
        wc = m.worst_case()
        mc = m.monte_carlo(samples, seed=0, curves=True)
    except PipelineError as e:
        S.blocks.append(f"No accuracy plot: {e}")
        return
    plots.plot_accuracy({"theta_deg": wc.theta_deg, "bound": wc.first_order + wc.remainder,
                         "first_order": wc.first_order, "mc_deg": mc.theta_deg, "samples": samples, **mc.curves},
                        d / IMAGES["accuracy"], title=f"{name}: output point deviation against the input angle")
    S.blocks.append(Image(IMAGES["accuracy"], "output-point deviation against the input angle"))
    th = np.radians(mc.theta_deg)
    e, dd = m.draw(samples, np.random.default_rng(0))  # the same draw as the Monte Carlo above
    paths = m.point(th, e[:150], dd[:150])
    mag = 5.0
    nominal = m.point(th)[0]
    bound = np.interp(mc.theta_deg, wc.theta_deg, wc.first_order + wc.remainder, period=360)
    plots.plot_accuracy_paths({"nominal": nominal, "paths": nominal[None] + mag * (paths - nominal[None]),
                               "bound": mag * bound, "magnify": mag, "per_sample": mc.per_sample,
                               "worst_case": float(wc.bound_mm)}, d / IMAGES["accuracy_paths"],
                              title=f"{name}: the point's path, deviations magnified x{mag:g}; its largest deviation")
    S.blocks.append(Image(IMAGES["accuracy_paths"], "nominal path, worst-case band and Monte Carlo paths; histogram"))
    S.blocks.append(f"The plot's Monte Carlo uses {samples} samples (seed 0) per angle; the table's figures are "
                    "those of pose.json.")


def _slicer_section(S: Section, N: _Numbers, res: dict | None) -> None:
    """checks.json["slice"]: verdict, per-part heights as printed, print time, filament."""
    if not res or res.get("status") != "run":
        N.map["slice.verdict"] = "not run"
        S.blocks.append("NOT RUN" + (f": {res['reason']}." if res and res.get("reason") else
                                     ": this build has no slicer round trip.")
                        + " Nothing here says the G-code matches the design.")
        return
    N.map["slice.verdict"] = res["verdict"]
    # checks.json's entry has no figures (they are in slice.json): say only what this entry holds
    said = [f"Verdict: {str(res['verdict']).upper()}. {res.get('file', 'the 3MF')} sliced as it is by "
            f"{res.get('slicer', '-')}" + (f" ({res['slicer_command']})" if res.get("slicer_command") else "")]
    if res.get("layers") is not None:
        said.append(f"{res['layers']} layers of {_fmt(res.get('layer_height'), 3)} mm")
    if res.get("print_time_s") is not None:
        said.append(f"print time {_fmt(res['print_time_s'] / 60, 1)} min, filament "
                    f"{_fmt(res.get('filament_mm'), 1)} mm ({_fmt(res.get('filament_cm3'), 2)} cm3)")
    S.blocks.append(", ".join(said) + ".")
    N.cell("slice.print_time_s", res.get("print_time_s"))
    N.cell("slice.filament_mm", res.get("filament_mm"))
    checks = res.get("checks") or {}
    S.blocks.append(Table(["check", "result"], [[_t(k), _t("not applicable" if v is None else ("pass" if v else "FAIL"))]
                                                for k, v in checks.items()]))
    rows = []
    for name, p in (res.get("parts") or {}).items():
        air = p.get("air") or {}
        rows.append([_t(name), _t("{:g} .. {:g}".format(*p["plan_z"])),
                     _t("{:g} .. {:g}".format(*p["sliced_z"]) if p.get("sliced_z") else "not printed"),
                     N.cell(f"slice.{name}.min_coverage", p.get("min_coverage"), 3),
                     N.cell(f"slice.{name}.unsupported_mm2", air.get("unsupported_mm2"), 1),
                     N.cell(f"slice.{name}.max_distance_to_support", air.get("max_distance_to_support"), 2)])
    if rows:
        S.blocks.append(Table(["part", "plan z (mm)", "printed z (mm)", "section traced", "over air (mm2)",
                               "farthest from support (mm)"], rows))
    gaps = res.get("radial_gaps") or []
    if gaps:
        S.blocks.append(Table(["parts", "closest lines, edge to edge (mm)", "need (mm)", "z (mm)"],
                              [[_t(f"{g['a']}-{g['b']}"), _t(_fmt(g["min_gap"], 3)), _t(_fmt(g["need"], 3)),
                                _t(_fmt(g["z"], 3))] for g in gaps[:8]]))
    if res.get("failures"):
        S.blocks.append(list(res["failures"][:12]))
    if res.get("details"):
        S.blocks.append(f"{res.get('failed', 0)} checks failed. Per part and per layer figures, print time and "
                        f"filament: {res['details']} (PrusaSlicer's output varies a little from run to run).")


def _clearance_section(S: Section, N: _Numbers, checks: dict | None, mech, asm, d: Path, draw: bool, name: str):
    from . import plots

    if not checks:
        S.blocks.append("No checks.json in this directory: the clearance checks did not run.")
        return
    S.blocks.append(f"Overall verdict: {str(checks.get('verdict', '-')).upper()}"
                    + (f"; offending pairs: {', '.join(checks['offending_pairs'])}" if checks.get("offending_pairs") else "")
                    + ".")
    N.map["clearance.verdict"] = checks.get("verdict")
    st = checks.get("static") or {}
    if st:
        w = st.get("worst") or {}
        rows = [[_t("static (build pose)"), _t(str(st.get("verdict", "-"))), _t(str(st.get("pairs_checked", "-"))),
                 _t(f"{w.get('a', '-')}-{w.get('b', '-')}" + (f" ({w.get('component')})" if w.get("component") else "")),
                 N.cell("clearance.static.min_gap", w.get("min_gap"), 4), N.cell("clearance.static.required", w.get("required"), 4),
                 N.cell("clearance.static.margin", w.get("margin"), 4), _t("exact (2.5D)")]]
        N.map["clearance.static.verdict"] = st.get("verdict")
        cs = st.get("contacts") or {}
        if cs.get("pairs"):  # inserts seated in their pockets: a contact by design, not a gap
            rows.append([_t("designed contacts"), _t("seated" if cs.get("seated") else "NOT seated"),
                         _t(str(cs["pairs"])), _t(", ".join(cs.get("names") or [])), _t("contact"), _t("contact"),
                         _t("-"), _t("insert in its pocket: must touch, must not intersect")])
            N.map["clearance.contacts.pairs"] = cs["pairs"]
            N.map["clearance.contacts.seated"] = bool(cs.get("seated"))
    else:
        rows = []
    sw = checks.get("swept") or {}
    if sw:
        w = sw.get("worst") or {}
        res = sw.get("resolution_deg") or {}
        rows.append([_t("swept (motion)"), _t(str(sw.get("verdict", "-"))), _t(str(len(sw.get("pairs") or [])) if sw.get("pairs") is not None else "-"),
                     _t(f"{w.get('a', '-')}-{w.get('b', '-')}" + (f" at {float(w['at_deg']):.3f} deg" if w.get("at_deg") is not None else "")),
                     N.cell("clearance.swept.min_gap", w.get("min_gap"), 4), N.cell("clearance.swept.required", w.get("required"), 4),
                     N.cell("clearance.swept.margin", w.get("margin"), 4),
                     _t(f"certified >= {_fmt(w.get('certified_min_gap'), 4)} mm between samples")])
        N.cell("clearance.swept.certified_min_gap", w.get("certified_min_gap"))
        N.map["clearance.swept.verdict"] = sw.get("verdict")
    ms = checks.get("mesh") or {}
    if ms:
        gaps = [p.get("min_gap") for p in ms.get("pairs", []) if p.get("min_gap") is not None]
        rows.append([_t("mesh (manifold3d)"), _t(str(ms.get("verdict", "-"))), _t(str(len(ms.get("pairs", [])))), _t("-"),
                     N.cell("clearance.mesh.min_gap", min(gaps) if gaps else None, 4), _t("-"), _t("-"),
                     _t(f"chord error {_fmt(ms.get('chord_error'), 4)} mm allowed")])
    if rows:
        S.blocks.append(Table(["check", "verdict", "pairs", "closest pair", "min gap (mm)", "required (mm)",
                               "margin (mm)", "how"], rows))
    if sw:
        bits = []
        if sw.get("range_deg"):
            bits.append(f"range {sw['range_deg'][0]:g} .. {sw['range_deg'][1]:g} deg of the input"
                        + (f" ({sw.get('range_source')})" if sw.get("range_source") else ""))
        res = sw.get("resolution_deg") or {}
        if res:
            bits.append(f"adaptive steps {_fmt(res.get('min_step'), 4)} .. {_fmt(res.get('max_step'), 4)} deg, "
                        f"{sw.get('samples', '-')} configurations, {sw.get('intervals', '-')} certified intervals")
        if sw.get("branch_names"):
            bits.append("branch " + ", ".join(map(str, sw["branch_names"])))
        if sw.get("events"):
            bits.append(f"{len(sw['events'])} toggle/branch event(s) in range")
        if sw.get("error"):
            bits.append("error: " + str(sw["error"]))
        if bits:
            S.blocks.append("Swept check: " + "; ".join(bits) + ".")
        fails = sw.get("failures") or []
        if fails:
            S.blocks.append(Table(["pair", "min gap (mm)", "at (deg)", "required (mm)", "first violation (deg)"],
                                  [[_t(f"{f.get('a')}-{f.get('b')}"), _t(_fmt(f.get("min_gap"), 4)),
                                    _t(_fmt(f.get("at_deg"), 4)), _t(_fmt(f.get("required"), 4)),
                                    _t(_fmt(f.get("first_violation_deg"), 4))] for f in fails],
                                  "Pairs that lose their clearance during the motion."))
    circ = checks.get("circuit") or {}
    if circ:
        S.blocks.append("Circuit: " + str(circ.get("message", "ok" if circ.get("ok") else "not ok"))
                        + (f" (Grashof: {circ['grashof']})" if circ.get("grashof") else "") + ".")
    curve = plots.gap_curve(checks, mech=mech, assembly=asm)
    if curve is not None:
        if draw:
            plots.plot_clearance(curve, d / IMAGES["clearance"], worst=(sw or {}).get("worst"),
                                 title=f"{name}: minimum gap across the motion")
        S.blocks.append(f"Minimum gap against input angle ({curve['source']}); dashed: the required clearance.")
        S.blocks.append(Image(IMAGES["clearance"], "minimum gap against input angle"))
        N.cell("clearance.curve.min_gap", float(np.min(curve["min_gap"])))
    else:
        S.blocks.append("No gap curve: the mechanism has no single-input motion to sweep, or no plan was found.")


def _finite(obj):
    """NaN/inf -> None so the numbers block is strict JSON."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_report(out_dir: str | Path, *, timings: dict | None = None, build_plan: bool = True) -> Path:
    """Write ``report.html`` (self-contained) and ``report.md`` with the PNGs beside them into
    ``out_dir`` (a built output directory); returns the path of ``report.html``.

    With ``build_plan`` and no ``build_plan.json`` yet, the SDM hand-off is written first
    (:func:`pipeline.handoff.write_build_plan`) so the report links it."""
    d = Path(out_dir)
    if not (d / "pose.json").exists():
        raise PipelineError(f"{d}: no pose.json (build the mechanism first)")
    from .export import manifest

    manifest.read(d)  # a manifest the report cannot keep true is refused before anything is written
    ours = ["report.md", "report.html", "build_plan.json", *IMAGES.values()]
    before = {f: _stat(d / f) for f in ours}
    if build_plan and not (d / "build_plan.json").exists():
        try:
            from .handoff import write_build_plan

            write_build_plan(d)
        except PipelineError:
            pass
    doc = report_document(d, timings=timings)
    doc.numbers = {k: _finite(v) for k, v in doc.numbers.items()}
    md = to_markdown(doc)
    _atomic_write(d / "report.md", md)
    page = to_html(doc, d)
    path = d / "report.html"
    _atomic_write(path, page)
    manifest.refresh(d, [f for f in ours if _stat(d / f) != before[f]])  # what this call wrote
    return path


def _stat(p: Path):
    try:
        st = p.stat()
    except OSError:
        return None
    return (st.st_ino, st.st_mtime_ns, st.st_size)


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
