"""The G-code checked against the plan (``plan.json`` / :class:`pipeline.parts.Assembly`).

Every extrusion segment (skirt and start G-code excepted) is assigned to the part whose section at that
layer is nearest to the segment's midpoint (exact distances to the 2.5D profiles); all parts are
volumes of one object, so the slicer does not tell which is which. Then, per part and layer:

- ``heights``: the part is printed from its plan's bottom to its top, each within ``z_tol`` (one layer).
- ``coverage``: the boundary of the part's section (outline and holes, sampled every ``step`` mm) lies
  within one line width of the part's own extrusion (perimeters trace it; infill is sparse), in every
  layer the part spans completely; at least ``min_coverage`` of the samples.
- ``stacking``: no part is printed directly on another part: a line of one part in a layer never
  overlaps (edge to edge) a line of another part in the layer right below.
- ``radial``: in one layer, lines of different parts keep at least half their designed gap, edge to edge
  (line width accounted for); designed contacts (inserts in pockets) are exempt.
- ``air``: no line is farther than half the process's ``max_bridge_mm`` from a line printed under it
  (or the bed): in the layer below, or a few layers lower where the design leaves empty layers on
  purpose (its as-built axial gaps between stacked links, a support's contact gap; see
  :func:`_support_lookback`). A bridge of span L has its middle L/2 from its supports.
- ``stray``: no line lies farther than one line width from every part.

Segment distances (``stacking``, ``radial``) are exact, segment to segment; the candidates come from a
k-d tree over points sampled along the lines every ``step`` mm, which finds every pair closer than the
threshold. ``air`` and ``coverage`` measure from those samples: a distance to support is at most
``step/2`` too large (so it errs towards a failure), and the unsupported area (samples farther than one
line width from the layer below, times width and step) is an estimate within the same resolution.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import jsonio
from ..clearance import hull_sd, segment_segment_distance
from ..supports import is_support, support_contacts

from .gcode import NON_PART_TYPES, Gcode

__all__ = ["check_gcode", "section_distance"]

EPS = 1e-6


# ---- geometry (vectorized, exact: pipeline.clearance) --------------------------------------------
def _profile_distance(p: np.ndarray, prof: Any) -> np.ndarray:
    """Exact distance from points (n, 2) to a Disc or HullOfDiscs region (0 inside): a point is a disc
    of radius 0 for :func:`pipeline.clearance.hull_sd`."""
    hull = prof.as_hull()
    return np.maximum(hull_sd(p[:, None, :], np.zeros(1), hull.centers, hull.radii), 0.0)


def section_distance(p: np.ndarray, prisms) -> np.ndarray:
    """Distance from points to the union of the prisms' sections (profile minus holes), exact for
    holes inside their profile."""
    out = np.full(len(p), np.inf)
    for q in prisms:
        d = _profile_distance(p, q.profile)
        for h in q.holes:
            d = np.maximum(d, h.r - np.hypot(p[:, 0] - h.center[0], p[:, 1] - h.center[1]))
        out = np.minimum(out, d)
    return out


def _boundary_samples(prism, step: float) -> np.ndarray:
    pts = []
    for e in prism.profile.as_hull().elements():
        if e[0] == "line":
            (x0, y0), (x1, y1) = e[1], e[2]
            n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / step))
            t = np.arange(n) / n
            pts.append(np.c_[x0 + t * (x1 - x0), y0 + t * (y1 - y0)])
        else:
            (cx, cy), r = e[1], e[2]
            a0, a1 = (e[3], e[4]) if e[0] == "arc" else (0.0, 2 * math.pi)
            n = max(1, math.ceil(r * (a1 - a0) / step))
            t = a0 + (a1 - a0) * np.arange(n) / n
            pts.append(np.c_[cx + r * np.cos(t), cy + r * np.sin(t)])
    for h in prism.holes:
        n = max(8, math.ceil(2 * math.pi * h.r / step))
        t = 2 * math.pi * np.arange(n) / n
        pts.append(np.c_[h.center[0] + h.r * np.cos(t), h.center[1] + h.r * np.sin(t)])
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _samples(xy: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points along segments (rows x0, y0, x1, y1) every ``step`` mm, both ends included, and the
    row each point belongs to."""
    ln = np.hypot(xy[:, 2] - xy[:, 0], xy[:, 3] - xy[:, 1])
    n = np.maximum(1, np.ceil(ln / step).astype(int)) + 1
    row = np.repeat(np.arange(len(xy)), n)
    start = np.repeat(np.cumsum(n) - n, n)
    t = (np.arange(n.sum()) - start) / np.repeat(n - 1, n)
    pts = xy[row, :2] + t[:, None] * (xy[row, 2:] - xy[row, :2])
    return pts, row


def _close_pairs(xa, xb, radius: float, step: float):
    """Row pairs (i of xa, j of xb) whose segments may be within ``radius``: every pair that is, is
    found (sample points every ``step`` lie within step/2 of any point of their segment)."""
    from scipy.spatial import cKDTree

    none = (np.zeros(0, int), np.zeros(0, int))
    # only lines within reach of the other set's bounding box can be close
    ia = _near_box(xa, xb, radius)
    ib = _near_box(xb, xa[ia], radius) if len(ia) else ia
    if len(ia) == 0 or len(ib) == 0:
        return none
    pa, ra = _samples(xa[ia], step)
    pb, rb = _samples(xb[ib], step)
    hits = cKDTree(pb).query_ball_point(pa, radius + step, return_sorted=False)
    cnt = np.fromiter((len(h) for h in hits), int, len(hits))
    if cnt.sum() == 0:
        return none
    ii = np.repeat(ra, cnt)
    jj = rb[np.fromiter((j for h in hits for j in h), int, int(cnt.sum()))]
    pairs = np.unique(np.c_[ii, jj], axis=0)
    return ia[pairs[:, 0]], ib[pairs[:, 1]]


def _near_box(x: np.ndarray, other: np.ndarray, radius: float) -> np.ndarray:
    """Rows of ``x`` whose segment's box comes within ``radius`` of the box of ``other``."""
    if len(other) == 0:
        return np.zeros(0, int)
    lo = np.minimum(other[:, :2], other[:, 2:]).min(axis=0) - radius
    hi = np.maximum(other[:, :2], other[:, 2:]).max(axis=0) + radius
    xlo, xhi = np.minimum(x[:, :2], x[:, 2:]), np.maximum(x[:, :2], x[:, 2:])
    return np.nonzero(np.all((xhi >= lo) & (xlo <= hi), axis=1))[0]


def _min_edge_gap(xa, wa, xb, wb, radius: float, step: float):
    """Smallest edge-to-edge distance (centre distance minus half the two widths) between lines of
    xa and lines of xb, among pairs closer than ``radius`` (None when none is); with the place."""
    i, j = _close_pairs(xa, xb, radius, step)
    if len(i) == 0:
        return None
    d = segment_segment_distance(xa[i, :2], xa[i, 2:], xb[j, :2], xb[j, 2:]) - 0.5 * (wa[i] + wb[j])
    k = int(np.argmin(d))
    mid = 0.5 * (xa[i[k], :2] + xa[i[k], 2:])
    return float(d[k]), [round(float(mid[0]), 3), round(float(mid[1]), 3)]


# ---- the check -------------------------------------------------------------------------------------
def _designed_gap(asm, a: str, b: str) -> float | None:
    """Designed in-plane gap between parts a and b; None where they may touch (a designed contact,
    two supports: :func:`pipeline.supports.support_contacts`)."""
    if {a, b} in [{c.a, c.b} for c in asm.contacts] + [set(c) for c in support_contacts(asm)]:
        return None
    radial = [c.radial for c in asm.clearance_pairs if {c.a, c.b} == {a, b}]
    return min(radial) if radial else asm.clearance


def _support_lookback(asm: Any, layer: float) -> int:
    """How many layers below a line may hold what carries it: the layer under it, plus the empty
    layers the design leaves on purpose under a part that rests on another (its as-built axial gaps,
    and the supports' one-layer contact gap). A line with nothing printed that close under it (within
    half the bridge limit) is over air."""
    gaps = [float(c.axial) for c in asm.clearance_pairs if c.axial is not None]
    empty = max([round(g / layer) for g in gaps] + [1])
    return 1 + empty


def check_gcode(asm: Any, g: Gcode, settings: Any, *, z_tol: float | None = None, step: float = 0.2,
                min_coverage: float = 0.95) -> dict:
    """Check the G-code ``g`` of the plan ``asm`` sliced with ``settings``
    (:class:`pipeline.slicer.settings.SliceSettings`). Returns a JSON-able result with ``verdict``
    ('pass' / 'fail'), ``failures`` (one line each) and per-part figures."""
    layer = settings.layer_height
    z_tol = layer + EPS if z_tol is None else z_tol
    bridge = settings.max_bridge_mm
    keep = ~np.isin(np.asarray(g.types, dtype=object)[g.type] if len(g) else np.zeros(0, object),
                    list(NON_PART_TYPES))
    zt, h = np.round(g.z[keep], 4), np.round(g.height[keep], 4)
    xy, w = g.xy[keep], g.width[keep]
    names = [p.name for p in asm.parts]
    support = {k for k, p in enumerate(asm.parts) if is_support(p)}  # removed after printing
    owner = np.full(len(zt), -1)
    dist = np.full(len(zt), np.inf)
    layers = sorted(set(zip(zt.tolist(), h.tolist())))
    mids = 0.5 * (xy[:, :2] + xy[:, 2:])
    for ztop, hh in layers:
        zb = ztop - hh
        sel = np.nonzero((zt == ztop) & (h == hh))[0]
        for k, p in enumerate(asm.parts):
            prisms = [q for q in p.prisms if q.z0 < ztop - EPS and q.z1 > zb + EPS]
            if not prisms:
                continue
            d = section_distance(mids[sel], prisms)
            better = d < dist[sel]
            dist[sel[better]] = d[better]
            owner[sel[better]] = k
    failures: list[str] = []
    stray = (owner < 0) | (dist > w)
    if stray.any():
        k = int(np.argmax(np.where(stray, dist, -1)))
        failures.append(f"stray: {int(stray.sum())} lines belong to no part (worst {dist[k]:.3g} mm off, "
                        f"z {zt[k]:.3g} at ({mids[k, 0]:.2f}, {mids[k, 1]:.2f}))")

    per_part: dict[str, dict] = {}
    for k, p in enumerate(asm.parts):
        mine = owner == k
        z0, z1 = p.z_span
        rec: dict[str, Any] = {"plan_z": [round(z0, 6), round(z1, 6)]}
        if not mine.any():
            rec["sliced_z"] = None
            failures.append(f"heights: {p.name} is not printed at all (plan z {z0:g}..{z1:g})")
        else:
            s0, s1 = float((zt[mine] - h[mine]).min()), float(zt[mine].max())
            rec["sliced_z"] = [round(s0, 6), round(s1, 6)]
            rec["z_error"] = round(max(abs(s0 - z0), abs(s1 - z1)), 6)
            if abs(s0 - z0) > z_tol or abs(s1 - z1) > z_tol:
                failures.append(f"heights: {p.name} printed at z {s0:g}..{s1:g}, plan {z0:g}..{z1:g} "
                                f"(more than {z_tol:g} mm off)")
        per_part[p.name] = rec

    # coverage of each part's section by its own lines
    from scipy.spatial import cKDTree

    worst_cov: dict[str, tuple[float, float]] = {}
    for ztop, hh in layers:
        zb = ztop - hh
        in_layer = (zt == ztop) & (h == hh)
        for k, p in enumerate(asm.parts):
            if k in support:  # thin breakaway bodies: printed (heights, air), their outline is not traced
                continue
            full = [q for q in p.prisms if q.z0 <= zb + EPS and q.z1 >= ztop - EPS]
            if not full:
                continue
            pts = np.concatenate([_boundary_samples(q, 0.5) for q in full])
            lines = np.nonzero(in_layer & (owner == k))[0]
            if len(lines) == 0:
                cov = 0.0
            else:
                sp, sr = _samples(xy[lines], step)
                dd, ii = cKDTree(sp).query(pts)
                cov = float(np.mean(dd <= w[lines][sr[ii]] + step)) if len(pts) else 1.0
            if p.name not in worst_cov or cov < worst_cov[p.name][0]:
                worst_cov[p.name] = (cov, ztop)
    for name, (cov, z) in worst_cov.items():
        per_part[name]["min_coverage"] = round(cov, 4)
        per_part[name]["min_coverage_z"] = z
        if cov < min_coverage:
            failures.append(f"coverage: {name} at z {z:g}: only {100 * cov:.1f} % of its section's boundary "
                            f"is traced by its lines (need {100 * min_coverage:g} %)")

    # stacking, radial gaps, air: layer by layer
    stacking: list[dict] = []
    radial: dict[tuple[str, str], dict] = {}
    air: dict[str, dict] = {}
    wmax = float(w.max()) if len(w) else 0.0
    prev = None
    back = _support_lookback(asm, layer)
    history: list[tuple[float, np.ndarray]] = []  # the last ``back`` printed layers (z top, lines)
    for ztop, hh in layers:
        zb = ztop - hh
        cur = np.nonzero((zt == ztop) & (h == hh) & (owner >= 0))[0]
        parts_here = sorted(set(owner[cur].tolist()))
        for ia, a in enumerate(parts_here):
            la = cur[owner[cur] == a]
            for b in parts_here[ia + 1:]:
                gap = _designed_gap(asm, names[a], names[b])
                if gap is None:
                    continue
                lb = cur[owner[cur] == b]
                got = _min_edge_gap(xy[la], w[la], xy[lb], w[lb], 0.5 * gap + wmax, step)
                if got is None:
                    continue
                key = (names[a], names[b])
                if key not in radial or got[0] < radial[key]["min_gap"]:
                    radial[key] = {"a": names[a], "b": names[b], "min_gap": round(got[0], 4), "z": ztop,
                                   "at": got[1], "need": round(0.5 * gap, 4)}
        on_bed = zb <= EPS
        below = prev if prev is not None and abs(prev[0] - zb) <= 1e-3 else None
        if below is not None:
            lb_all = below[1]
            for a in parts_here:
                la = cur[owner[cur] == a]
                for b in sorted(set(owner[lb_all].tolist()) - {a}):
                    if _designed_gap(asm, names[a], names[b]) is None:
                        continue  # parts that may touch may also rest on each other
                    lb = lb_all[owner[lb_all] == b]
                    got = _min_edge_gap(xy[la], w[la], xy[lb], w[lb], wmax, step)
                    if got is not None and got[0] < -EPS:
                        stacking.append({"part": names[a], "on": names[b], "z": ztop,
                                         "overlap": round(-got[0], 4), "at": got[1]})
        if not on_bed and bridge is not None and len(cur):
            sp, sr = _samples(xy[cur], step)
            held = [c for zc, c in history if zb - zc <= back * layer + 1e-3]
            held = np.concatenate(held) if held else np.zeros(0, int)
            if len(held):
                bp, _ = _samples(xy[held], step)
                dd, _ = cKDTree(bp).query(sp)
            else:
                dd = np.full(len(sp), np.inf)
            over = dd - 0.5 * bridge - w[cur][sr]
            for a in parts_here:
                m = owner[cur][sr] == a
                if not m.any():
                    continue
                worst = float(np.max(dd[m]))
                unsup = m & (dd > w[cur][sr])
                rec = air.setdefault(names[a], {"max_distance_to_support": 0.0, "unsupported_mm2": 0.0,
                                                "z": None, "over_limit": False})
                rec["unsupported_mm2"] += float(np.sum(w[cur][sr][unsup])) * step
                if worst > rec["max_distance_to_support"]:
                    rec["max_distance_to_support"], rec["z"] = worst, ztop
                if np.any(over[m] > 0):
                    rec["over_limit"] = True
                    rec.setdefault("first_over_z", ztop)
        prev = (ztop, cur)
        history = [(zc, c) for zc, c in history if ztop - zc <= back * layer + 1e-3] + [(ztop, cur)]
    for s in stacking[:20]:
        failures.append(f"stacking: {s['part']} printed directly on {s['on']} at z {s['z']:g} "
                        f"(lines overlap by {s['overlap']:.3g} mm at {s['at']})")
    if len(stacking) > 20:
        failures.append(f"stacking: ... {len(stacking) - 20} more")
    for r in radial.values():
        if r["min_gap"] < r["need"] - EPS:
            failures.append(f"radial: {r['a']}-{r['b']} lines {r['min_gap']:.3g} mm apart at z {r['z']:g} "
                            f"{r['at']}, need at least {r['need']:.3g} (half the designed gap)")
    for name, rec in air.items():
        rec["max_distance_to_support"] = round(min(rec["max_distance_to_support"], 1e9), 4)
        rec["unsupported_mm2"] = round(rec["unsupported_mm2"], 2)
        if rec["over_limit"]:
            failures.append(f"air: {name} prints over air from z {rec['first_over_z']:g}: a line "
                            f"{rec['max_distance_to_support']:.3g} mm from any support, beyond half the "
                            f"{bridge:g} mm bridge limit")
    for name, rec in air.items():
        per_part[name]["air"] = rec
    checks = {c: not any(f.startswith(c + ":") for f in failures)
              for c in ("heights", "coverage", "stacking", "radial", "air", "stray")}
    if bridge is None:
        checks["air"] = None  # the process supports every overhang itself
    return {
        "verdict": "pass" if not failures else "fail",
        "checks": checks,
        "failures": failures,
        "parts": per_part,
        "radial_gaps": sorted(radial.values(), key=lambda r: r["min_gap"]),
        "stacking": stacking,
        "layers": len(layers),
        "layer_height": layer,
        "z_tol": z_tol,
        "print_time_s": g.print_time_s(),
        "filament_mm": g.filament_mm(),
        "filament_cm3": g.filament_cm3(),
        "slicer": g.slicer_version(),
    }


# ---- an output directory, end to end -------------------------------------------------------------
def settings_mismatch(g: Gcode, config: dict[str, str]) -> list[str]:
    """Keys of ``config`` the slicer did not use as given (read from the G-code's config footer)."""
    bad = []
    for k, want in config.items():
        got = g.footer.get(k)
        try:
            same = got is not None and math.isclose(float(got), float(want), abs_tol=1e-9)
        except ValueError:
            same = got == want
        if not same:
            bad.append(f"settings: {k} = {got} in the G-code, the 3MF says {want}")
    return bad


def not_run(reason: str) -> dict:
    """The record of a round trip that did not run: never a pass."""
    return {"status": "not run", "verdict": "not run", "reason": reason}


def check_sliced(asm: Any, gcode_path: Any, settings: Any, **kw) -> dict:
    """Read the G-code at ``gcode_path`` and check it against ``asm`` (and the settings it was sliced
    with: the G-code's own config must equal the 3MF's)."""
    from .gcode import read_gcode

    g = read_gcode(gcode_path)
    res = check_gcode(asm, g, settings, **kw)
    bad = settings_mismatch(g, settings.prusa_config())
    res["checks"]["settings"] = not bad
    res["failures"] = bad + res["failures"]
    res["verdict"] = "pass" if not res["failures"] else "fail"
    return res


def slice_output(out_dir: Any, *, timeout: float = 600.0) -> dict:
    """Slice ``<out_dir>/<name>.3mf`` as it is with PrusaSlicer and check the G-code against
    ``<out_dir>/plan.json``. Raises :class:`pipeline.slicer.prusa.SlicerMissing` without a slicer."""
    import json
    import tempfile
    import time
    from pathlib import Path

    from ..errors import PipelineError
    from ..parts import Assembly
    from . import prusa
    from .settings import slice_settings

    d = Path(out_dir)
    plan = d / "plan.json"
    try:
        asm = Assembly.from_json(json.loads(plan.read_text()))
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise PipelineError(f"{plan}: cannot read the plan ({err})", str(plan)) from err
    threemf = d / f"{asm.name}.3mf"
    if not threemf.is_file():
        raise PipelineError(f"{threemf}: no such file (plan.json names {asm.name!r})", str(threemf))
    settings = slice_settings(asm)
    exe = prusa.require_slicer()
    with tempfile.TemporaryDirectory(prefix="slice.") as tmp:
        t = time.perf_counter()
        gcode = prusa.slice_3mf(threemf, tmp, timeout=timeout)
        seconds = time.perf_counter() - t
        res = check_sliced(asm, gcode, settings)
    res.update(status="run", file=threemf.name, slicer_command=f"{Path(exe).name} --export-gcode --dont-arrange",
               slicer_seconds=round(seconds, 2), settings=settings.to_json())
    return res


def slice_step(out_dir: Any, process: str, *, timeout: float = 600.0) -> dict:
    """The build's ``slice`` step: the round trip for FDM when a slicer is installed, else a
    "not run" record saying why (never a pass). A slicer that fails is a failed check."""
    from ..errors import PipelineError
    from . import prusa

    if process != "fdm":
        return not_run(f"process {process}: the slicer round trip is for FDM (PrusaSlicer)")
    if prusa.find_slicer() is None:
        return not_run(f"{prusa.EXECUTABLE} not installed (Debian package {prusa.PACKAGE}; make slicer)")
    try:
        return slice_output(out_dir, timeout=timeout)
    except PipelineError as err:
        return {"status": "run", "verdict": "fail", "failures": [f"slicer: {err}"], "checks": {}}


SLICE_FILE = jsonio.SLICE_FILE
"""The full round trip of a build (per part, per layer figures): PrusaSlicer's G-code varies a little from
run to run, so these figures live in their own file, named but not hashed by the manifest; checks.json
keeps the verdict and the checks that passed or failed."""


def write_details(out_dir: Any, res: dict) -> dict:
    """Write the full result ``res`` to ``<out_dir>/slice.json`` (when the round trip ran) and return
    the entry ``checks.json`` keeps (status, verdict, the checks, the slicer, where the details are)."""
    from pathlib import Path

    if res.get("status") != "run":
        return res
    jsonio.write_json(Path(out_dir) / SLICE_FILE, res)
    return {k: res[k] for k in ("status", "verdict", "checks", "slicer", "file") if k in res} | {
        "failed": len(res.get("failures") or []), "details": SLICE_FILE}


def read_details(out_dir: Any, entry: dict | None) -> dict | None:
    """The full round trip behind a ``checks.json`` entry (the entry itself when it holds no details)."""
    from pathlib import Path

    from ..outputs import read_json

    if not entry or not entry.get("details"):
        return entry
    full = read_json(Path(out_dir) / entry["details"])
    return full if isinstance(full, dict) else dict(entry, failures=[f"{entry['details']}: missing or unreadable"])


def summary_line(res: dict | None) -> str:
    """One line for the build summary and the CLI."""
    if not res:
        return "slicer round trip: not run"
    if res.get("status") != "run":
        return f"slicer round trip: not run ({res.get('reason', '')})"
    t = res.get("print_time_s")
    f = res.get("filament_mm")
    extra = (f", print time {int(t // 3600)}h {int(t % 3600 // 60)}m" if t else "") + \
        (f", filament {f / 1000:.2f} m" if f else "")
    head = f"slicer round trip ({res.get('slicer', 'slicer')}): {res['verdict']}{extra}"
    fails = res.get("failures") or []
    return head + (f"; {len(fails)} failed: {fails[0]}" + (" ..." if len(fails) > 1 else "") if fails else "")
