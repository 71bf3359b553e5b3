"""Plots of a build for the report (matplotlib, Agg backend: no display needed).

Four figures, each a small PNG (dpi ~100) written beside the report:

* :func:`plot_variability` - paper Figure 9: for every link, its length variability ``D_max - D_min``
  against its orientation on the bed (0..360 deg, machine frame), exact (``Problem.pair_values`` at
  ``d = L u(phi)``; under a field, with each region scaled as at the chosen pose). The chosen
  orientation is marked; for a single-link mechanism every certified optimal orientation too. For a
  link of three or more joints the curve is the link's total over its pairs (the pairs turn together),
  each pair thin beside it. A dotted line shows the first-order estimate ``w_i(u) + w_j(u)`` (the
  regions' widths along the link), which explains the shape of the curve.
* :func:`plot_pose` - paper Figure 10: the chosen pose to scale on the bed (bed outline, bed margin,
  link outlines from the plan when known, links as lines between their joints, joints labelled) and a
  close-up with every tolerance region drawn magnified (the factor is in the legend), as scaled by the
  field at its joint.
* :func:`plot_clearance` - minimum gap against the input angle across the working motion, with the
  required clearance and the build pose's input marked.
* :func:`plot_accuracy` - the output point's deviation against the input angle: the proved worst-case
  bound per angle cell (and its first-order part) above the Monte Carlo percentiles per angle.
* :func:`plot_accuracy_paths` - the point's nominal path with the worst-case band and Monte Carlo paths,
  beside the histogram of each sample's largest deviation.
* :func:`plot_model` - the assembled 3D model rendered from its STL(s): an orthographic, flat-shaded
  projection (painter's algorithm, back faces culled, faces decimated above ``max_faces``).

Data helpers (:func:`variability_curves`, :func:`gap_curve`) return plain dicts, used by the report for
numbers as well as pictures.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = [
    "variability_curves",
    "plot_variability",
    "plot_pose",
    "pose_magnification",
    "gap_curve",
    "plot_clearance",
    "plot_accuracy",
    "plot_accuracy_paths",
    "load_meshes",
    "plot_model",
    "DPI",
]

DPI = 100

CONSTANT_PAIR_STYLE = {  # pair kind (checks' rules) -> (legend words, colour)
    "designed": ("joint gaps (pin/shaft in bore/bushing)", "0.55"),
    "contact": ("contacts (insert in its pocket)", "C5"),
    "other": ("pairs fixed to each other", "C8"),
}
TWO_PI = 2.0 * math.pi


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    """PNG at ``DPI``, quantized to a 256-colour palette (a third of the size, no visible change).
    Reproducible: Pillow writes no time stamp or software chunk, and matplotlib's fallback is told
    to write none."""
    path = Path(path)
    fig.set_dpi(DPI)
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    _plt().close(fig)
    try:
        from PIL import Image

        img = Image.fromarray(rgba[..., :3].copy()).quantize(256, method=Image.Quantize.FASTOCTREE)
        tmp = path.with_name(path.name + ".tmp")
        img.save(tmp, format="PNG", optimize=True)
        tmp.replace(path)
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        _plt().imsave(path, rgba, metadata={"Software": None})
    return path


# ============================================================================== (a) variability
def variability_curves(problem: Any, positions: Mapping[str, Sequence[float]], n: int = 1440,
                       optima: Sequence[Mapping] | None = None, psi_deg: float | None = None) -> list[dict]:
    """Per link: its variability against its orientation, exact.

    The link's orientation ``alpha`` is the machine-frame direction of its first joint pair
    (``joints[0] -> joints[1]``); every pair of the link turns with it. Returns one dict per link:
    ``link, pairs [(i, j)], alpha_deg (n',), per_pair (n_pairs, n'), total (n',), first_order (n',) or
    None, chosen_deg, chosen_value, optima_deg [...]`` (``optima`` from the pose JSON's
    ``optimal_orientations``, whose angles are the pose's psi, converted with ``psi_deg``).
    Samples: ``n`` uniform angles plus the chosen and optimal orientations (minima sit at kinks)."""
    P = problem
    pos = {j: np.asarray(positions[j], float) for j in positions}
    out = []
    for li, name in enumerate(P.links):
        pairs = [p for p in P.pairs if p.link_index == li]
        if not pairs:
            continue
        p0 = pairs[0]
        d0 = pos[p0.j] - pos[p0.i]
        chosen = math.atan2(d0[1], d0[0]) % TWO_PI
        opt = []
        if optima and psi_deg is not None and len(P.links) == 1:
            shift = chosen - math.radians(psi_deg)
            opt = [(math.radians(o["angle_deg"]) + shift) % TWO_PI for o in optima]
        alpha = np.unique(np.concatenate([np.linspace(0.0, TWO_PI, n + 1), [chosen], opt]) % TWO_PI)
        alpha = np.concatenate([alpha, [alpha[0] + TWO_PI]])
        per_pair = []
        first = np.zeros(len(alpha))
        for p in pairs:
            phi = alpha + (p.offset - p0.offset)
            u = np.stack([np.cos(phi), np.sin(phi)], -1)
            d = p.length * u
            si = sj = None
            Ri, Rj = P.mech.regions[p.i], P.mech.regions[p.j]
            if not P.uniform:
                s_i = np.asarray(P.field.scale(pos[p.i][None]), float)[0]
                s_j = np.asarray(P.field.scale(pos[p.j][None]), float)[0]
                si = np.broadcast_to(s_i, d.shape).copy()
                sj = np.broadcast_to(s_j, d.shape).copy()
                Ri, Rj = Ri.scaled(*s_i), Rj.scaled(*s_j)
            dmin, dmax, _ = P.pair_values(p, d, si, sj)
            per_pair.append(dmax - dmin)
            first += Ri.width(u) + Rj.width(u)
        per_pair = np.array(per_pair)
        total = per_pair.sum(0)
        k = int(np.argmin(np.abs(((alpha - chosen + math.pi) % TWO_PI) - math.pi)))
        out.append({
            "link": name,
            "pairs": [(p.i, p.j) for p in pairs],
            "alpha_deg": np.degrees(alpha),
            "per_pair": per_pair,
            "total": total,
            "first_order": first,
            "chosen_deg": math.degrees(chosen),
            "chosen_value": float(total[k]),
            "optima_deg": [math.degrees(a) for a in opt],
            "min_value": float(total.min()),
            "min_deg": float(np.degrees(alpha[int(np.argmin(total))])),
            "field": not P.uniform,
        })
    return out


def plot_variability(curves: Sequence[dict], path: Path, title: str = "") -> Path:
    """Figure 9: variability against orientation, one panel per link."""
    plt = _plt()
    n = len(curves)
    cols = 1 if n == 1 else 2
    rows = int(math.ceil(n / cols))
    fig, axs = plt.subplots(rows, cols, figsize=(6.4 if cols == 1 else 10, 3.0 * rows + 0.4), squeeze=False,
                            sharex=True, sharey=True)
    for ax in axs.flat[n:]:
        ax.set_visible(False)
    for ax, c in zip(axs.flat, curves):
        x = c["alpha_deg"]
        i0, j0 = c["pairs"][0]
        if len(c["pairs"]) > 1:
            for (i, j), v in zip(c["pairs"], c["per_pair"]):
                ax.plot(x, v, lw=0.8, alpha=0.7, label=f"pair {i}-{j}")
            ax.plot(x, c["total"], color="k", lw=1.6, label="link total")
        else:
            ax.plot(x, c["total"], color="C0", lw=1.6, label="exact Dmax - Dmin")
            ax.plot(x, c["first_order"], color="C1", lw=1.4, ls=(0, (2, 2)), zorder=3,
                    label="first order w_i + w_j")
        ax.axvline(c["chosen_deg"], color="C3", lw=1.0, ls="--")
        ax.plot([c["chosen_deg"]], [c["chosen_value"]], "o", color="C3", ms=6,
                label=f"chosen {c['chosen_deg']:.2f} deg: {c['chosen_value']:.5f} mm")
        for k, a in enumerate(c["optima_deg"]):
            ax.plot([a], [c["chosen_value"] if abs(a - c["chosen_deg"]) < 1e-6 else np.interp(a, x, c["total"])],
                    "v", color="C2", ms=9, mfc="none", mew=1.6,
                    label="optimal orientations" if k == 0 else None)
            ax.annotate(f"{a:.2f} deg", (a, np.interp(a, x, c["total"])), textcoords="offset points",
                        xytext=(14, 8), ha="left", fontsize=8, color="C2")
        ax.set_xlim(0, 360)
        ax.set_xticks(range(0, 361, 45))
        idx = list(axs.flat).index(ax)
        if idx + cols >= n:  # no panel below: label the x axis here
            ax.tick_params(labelbottom=True)
            ax.set_xlabel("orientation on the bed (deg from machine X)")
        if idx % cols == 0:
            ax.set_ylabel("variability (mm)")
        sub = ", regions scaled as at the chosen pose" if c.get("field") else ""
        ax.set_title(f"{c['link']} ({i0}->{j0}{sub})", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower center", framealpha=0.85)
    if title:
        fig.suptitle(title, fontsize=11)
    h = 3.0 * rows + 0.4
    fig.subplots_adjust(left=0.08 if cols == 2 else 0.12, right=0.98, bottom=0.5 / h + 0.03,
                        top=1 - 0.6 / h, hspace=0.25, wspace=0.06)
    return _save(fig, path)


# ============================================================================== (b) pose on the bed
def _nice(x: float) -> float:
    """The largest of 1, 2, 5 x 10^k not above x (>= 1)."""
    if x <= 1:
        return 1.0
    e = math.floor(math.log10(x))
    for m in (5, 2, 1):
        if m * 10 ** e <= x:
            return float(m * 10 ** e)
    return float(10 ** e)


def _scaled_regions(mech: Any, positions: Mapping[str, Sequence[float]]) -> dict:
    out = {}
    for j, R in mech.regions.items():
        s = np.asarray(mech.field.scale(np.asarray(positions[j], float)[None]), float)[0]
        out[j] = (R.scaled(float(s[0]), float(s[1])) if not getattr(mech.field, "uniform", True) else R, s)
    return out


def pose_magnification(mech: Any, positions: Mapping[str, Sequence[float]]) -> float:
    """Magnification of the tolerance regions in the pose plot: a round number making the largest
    region about 10 % of the mechanism's extent (at least 1)."""
    pts = np.array([positions[j] for j in mech.joint_names], float)
    ext = float(np.max(pts.max(0) - pts.min(0))) if len(pts) > 1 else 10.0
    ext = max(ext, 10.0)
    rho = max(R.circumradius for R, _ in _scaled_regions(mech, positions).values())
    return _nice(0.1 * ext / rho) if rho > 0 else 1.0


def plot_pose(mech: Any, positions: Mapping[str, Sequence[float]], path: Path, *,
              outlines: Mapping[str, np.ndarray] | None = None, holes: Mapping[str, list] | None = None,
              magnification: float | None = None, margin: float | None = None,
              colors: Mapping[str, Any] | None = None, title: str = "") -> tuple[Path, float]:
    """Figure 10: the pose on the bed (left) and a close-up with magnified tolerance regions (right).

    ``outlines``: link -> closed polyline (bed coordinates) of the link's outline, ``holes``: link ->
    [(centre, r)]; ``margin``: the bed margin (default the spec's). Returns (path, magnification)."""
    plt = _plt()
    from matplotlib.patches import Polygon, Rectangle

    X, Y = (float(v) for v in mech.bed)
    m = float(mech.constraints.bed_margin if margin is None else margin)
    mag = float(magnification or pose_magnification(mech, positions))
    pos = {j: np.asarray(positions[j], float) for j in mech.joint_names}
    pts = np.array(list(pos.values()))
    links = list(mech.links)
    col = {l: (colors or {}).get(l, f"C{k % 10}") for k, l in enumerate(links)}
    regions = _scaled_regions(mech, positions)

    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 5.2), gridspec_kw={"width_ratios": [1, 1.25]})

    def draw_links(ax, lw=2.0, fill=True):
        for l in links:
            js = list(mech.links[l].joints)
            if outlines and l in outlines and fill:
                ax.add_patch(Polygon(outlines[l], closed=True, fc=col[l], ec=col[l], alpha=0.18, lw=0.8))
                for (c, r) in (holes or {}).get(l, []):
                    t = np.linspace(0, TWO_PI, 48)
                    ax.plot(c[0] + r * np.cos(t), c[1] + r * np.sin(t), color=col[l], lw=0.5, alpha=0.6)
            if len(js) == 2:
                q = np.array([pos[js[0]], pos[js[1]]])
                ax.plot(q[:, 0], q[:, 1], "-", color=col[l], lw=lw, label=l, solid_capstyle="round")
            else:
                q = np.array([pos[j] for j in js])
                ax.add_patch(Polygon(q, closed=True, fc="none", ec=col[l], lw=lw, label=l))

    # -- left: the whole bed
    a0.add_patch(Rectangle((0, 0), X, Y, fc="0.96", ec="k", lw=1.2, label=f"bed {X:g} x {Y:g} mm"))
    if m > 0:
        a0.add_patch(Rectangle((m, m), X - 2 * m, Y - 2 * m, fc="none", ec="0.4", lw=0.8, ls="--",
                               label=f"bed margin {m:g} mm"))
    draw_links(a0, lw=1.5)
    a0.plot(pts[:, 0], pts[:, 1], "o", color="k", ms=3)
    a0.set_xlim(-0.03 * X, 1.03 * X)
    a0.set_ylim(-0.03 * Y, 1.03 * Y)
    a0.set_aspect("equal")
    a0.set_xlabel("machine X (mm)")
    a0.set_ylabel("machine Y (mm)")
    a0.set_title("on the bed, to scale", fontsize=10)
    a0.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, framealpha=0.85)

    # -- right: close-up, regions magnified
    draw_links(a1, lw=2.2, fill=False)
    span = max(float(np.max(pts.max(0) - pts.min(0))), 10.0)
    descs = {_region_label(regions[j][0]) for j in mech.joint_names}
    same = len(descs) == 1 and getattr(mech.field, "uniform", True)
    rlabel = f"tolerance regions x{mag:g}" + (f" (each {next(iter(descs))} mm)" if same else "")
    for k, j in enumerate(mech.joint_names):
        R, s = regions[j]
        b = np.asarray(R.boundary(128), float)
        c = pos[j]
        if R.kind == "points":
            a1.plot(c[0] + mag * b[:, 0], c[1] + mag * b[:, 1], ".", color="C3", ms=3,
                    label=rlabel if k == 0 else None)
        else:
            a1.add_patch(Polygon(c + mag * b, closed=True, fc="C3", ec="C3", alpha=0.35, lw=1.0,
                                 label=rlabel if k == 0 else None))
        a1.plot([c[0]], [c[1]], "o", color="k", ms=3)
        desc = _region_label(R)
        if not getattr(mech.field, "uniform", True):
            desc += f" (scale {s[0]:.3f}, {s[1]:.3f})"
        off = c - pts.mean(0)
        off = off / (np.linalg.norm(off) or 1.0)
        text = j if same else f"{j}\n{desc}"
        a1.annotate(text, c, xytext=c + off * (0.09 if same else 0.17) * span, fontsize=8 if not same else 9,
                    ha="center", va="center",
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="0.7", alpha=0.85),
                    arrowprops=dict(arrowstyle="-", color="0.5", lw=0.6, shrinkA=0, shrinkB=4))
    mid = 0.5 * (pts.min(0) + pts.max(0))
    lo = mid - 0.5 * span - 0.3 * span
    hi = mid + 0.5 * span + 0.3 * span
    a1.set_xlim(lo[0], hi[0])
    a1.set_ylim(lo[1], hi[1])
    a1.set_aspect("equal")
    a1.grid(alpha=0.25)
    a1.set_xlabel("machine X (mm)")
    a1.set_ylabel("machine Y (mm)")
    a1.set_title(f"close-up: tolerance regions magnified x{mag:g}, machine axes", fontsize=10)
    a1.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, framealpha=0.85)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.2, top=0.9, wspace=0.2)
    return _save(fig, path), mag


def _region_label(R: Any) -> str:
    k = R.kind
    if k == "box":
        s = f"box +-{R.hx:.4g} x +-{R.hy:.4g}"
        return s + (f" @{math.degrees(R.angle):.3g} deg" if R.angle else "")
    if k == "circle":
        return f"circle r {R.r:.4g}"
    if k == "ellipse":
        return f"ellipse {R.a:.4g} x {R.b:.4g} @{math.degrees(R.angle):.3g} deg"
    if k == "polygon":
        return f"polygon ({len(R.vertices)} vertices)"
    if k == "points":
        return f"{len(R.measured)} measured points"
    return k


# ============================================================================== (c) clearance
_ANGLE_KEYS = ("angle_deg", "theta_deg", "input_deg", "deg", "angles_deg")
_GAP_KEYS = ("min_gap", "gap", "min_gaps", "gaps", "min_gap_mm")


def _curve_from(obj: Any) -> dict | None:
    if not isinstance(obj, Mapping):
        return None
    a = next((obj[k] for k in _ANGLE_KEYS if k in obj), None)
    g = next((obj[k] for k in _GAP_KEYS if k in obj), None)
    if a is None or g is None:
        return None
    a = np.asarray(a, float).ravel()
    g = np.asarray(g, float)
    if g.ndim != 1 or len(a) != len(g) or not len(a):
        return None
    return {"angle_deg": a, "min_gap": g, "required": obj.get("required"), "pairs": None}


def gap_curve(checks: Mapping | None, *, mech: Any = None, assembly: Any = None, n: int = 721) -> dict | None:
    """Minimum gap against input angle: ``{angle_deg, min_gap, required, pairs, source, build_deg}``.

    Read from ``checks.json``'s swept section when it carries samples (``swept.curve`` /
    ``swept.samples`` / ``swept.profile`` with ``angle_deg`` and ``min_gap`` lists, or the lists
    ``swept.samples_deg`` + ``swept.min_gap_samples``); else recomputed here from the plan with the
    checks' exact 2D gap routine at ``n`` angles over the swept range (``pairs``: per pair of parts,
    its gap curve). None when neither is possible (no motion, no plan)."""
    sw = (checks or {}).get("swept") if checks else None
    if isinstance(sw, Mapping):
        for key in ("curve", "samples", "profile", "gap_curve", "min_gap_curve"):
            c = _curve_from(sw.get(key))
            if c is not None:
                c["source"] = f"checks.json swept.{key}"
                if c["required"] is None and isinstance(sw.get("worst"), Mapping):
                    c["required"] = sw["worst"].get("required")
                c["build_deg"] = sw.get("build_deg")
                return c
        if "samples_deg" in sw and "min_gap_samples" in sw:
            c = _curve_from({"angle_deg": sw["samples_deg"], "min_gap": sw["min_gap_samples"]})
            if c is not None:
                c["source"] = "checks.json swept.samples_deg"
                c["required"] = (sw.get("worst") or {}).get("required")
                c["build_deg"] = sw.get("build_deg")
                return c
    if mech is None or assembly is None:
        return None
    try:
        from .checks import swept_gap_curve

        return swept_gap_curve(mech, assembly, sw if isinstance(sw, Mapping) else None, n)
    except Exception:  # noqa: BLE001 - a missing picture must not fail the report
        return None


def plot_clearance(curve: Mapping, path: Path, *, worst: Mapping | None = None, title: str = "") -> Path:
    """Minimum gap against input angle, per pair of parts (thin) and over all pairs (thick)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(11, 3.8))
    x = np.asarray(curve["angle_deg"], float)
    g = np.asarray(curve["min_gap"], float)
    req = curve.get("required")
    reqs = [float(r) for r in (req if isinstance(req, (list, tuple)) else [req]) if r is not None]
    pairs = curve.get("pairs") or {}
    # pairs whose gap changes with the motion, closest first (at most 6, to keep the plot readable);
    # pairs with a constant gap are summarised in one legend entry per kind of pair
    moving = {k: v for k, v in pairs.items() if float(np.ptp(v["gap"])) > 1e-6}
    const = {k: v for k, v in pairs.items() if k not in moving}
    order = sorted(moving.items(), key=lambda kv: float(np.min(kv[1]["margin"])))[:6]
    for k, (name, v) in enumerate(order):
        ax.plot(x, v["gap"], lw=0.9, alpha=0.85, label=name, color=f"C{k % 10}")
    by_kind: dict[str, list[float]] = {}
    for v in const.values():
        by_kind.setdefault(v.get("kind") or "other", []).append(round(float(v["gap"][0]), 6))
    for kind, gaps in sorted(by_kind.items()):
        cg = sorted(set(gaps))
        vals = ", ".join(f"{c:g}" for c in cg) if len(cg) <= 3 else f"{cg[0]:g} .. {cg[-1]:g}"
        for k, c0 in enumerate(cg):
            ax.axhline(c0, color=CONSTANT_PAIR_STYLE[kind][1], lw=2.2, alpha=0.5,
                       label=(f"{len(gaps)} {CONSTANT_PAIR_STYLE[kind][0]}: constant {vals} mm"
                              if k == 0 else None))
    ax.plot(x, g, color="k", lw=1.8, label="minimum over the gaps (contacts excluded)")
    for k, r in enumerate(reqs):
        ax.axhline(r, color="C3", ls="--", lw=1.1, label=f"required clearance {r:g} mm" if k == 0 or len(reqs) < 4 else None)
    # below the requirement: some pair below its own required gap (pairs may require different gaps)
    margins = [np.asarray(v["margin"], float) for v in pairs.values() if v.get("kind") != "contact" and "margin" in v]
    bad = (np.min(margins, axis=0) < -1e-9) if margins else (g < min(reqs, default=-np.inf) - 1e-9)
    if reqs and bad.any():
        ax.fill_between(x, g, max(reqs), where=bad, color="C3", alpha=0.2, label="below the requirement")
    if curve.get("build_deg") is not None:
        ax.axvline(float(curve["build_deg"]), color="C2", lw=1.0, ls=":", label="build pose")
    if worst and worst.get("at_deg") is not None and worst.get("min_gap") is not None:
        ax.plot([worst["at_deg"]], [worst["min_gap"]], "x", color="C3", ms=9, mew=2,
                label=f"worst {worst.get('a')}-{worst.get('b')}: {float(worst['min_gap']):.3f} mm")
    # symmetric-log axis: the required clearance (tenths of a mm) and gaps of tens of mm both readable
    lin = max(1.0, 3 * max(reqs, default=0.0))
    ax.set_yscale("symlog", linthresh=lin, linscale=1.5)
    every = [np.asarray(v["gap"], float) for _, v in order] + [g]
    from matplotlib.ticker import FuncFormatter

    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    top = max(float(np.max([np.max(e) for e in every])) * 1.3, 2 * lin)
    lo = min(float(np.min(g)) * 1.3, 0.0) - 0.05 * lin
    ax.set_ylim(lo, top)
    ax.set_xlim(x.min(), x.max())
    ax.set_xlabel("input angle (deg)")
    ax.set_ylabel(f"gap (mm, linear below {lin:g}, log above)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.85, borderaxespad=0)
    ax.set_title(title or "clearance across the motion", fontsize=10)
    fig.subplots_adjust(left=0.07, right=0.66, bottom=0.13, top=0.91)  # the legend beside the curves
    return _save(fig, path)


# ============================================================================== (c') accuracy
def plot_accuracy(curve: Mapping, path: Path, title: str = "") -> Path:
    """Deviation against input angle: ``theta_deg``/``bound``/``first_order`` per worst-case cell,
    ``mc_deg`` with ``p50``, ``p95``, ``p997``, ``max`` of the Monte Carlo per angle (``samples``)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(11, 3.8))
    x = np.asarray(curve["theta_deg"], float)
    ax.plot(x, curve["bound"], color="C3", lw=1.8, label=f"worst case, proved (max {float(np.max(curve['bound'])):.3f} mm)")
    ax.plot(x, curve["first_order"], color="C3", lw=0.9, ls=(0, (3, 2)), label="its first-order part")
    m = np.asarray(curve["mc_deg"], float)
    ax.fill_between(m, 0, curve["p997"], color="C0", alpha=0.15, label="Monte Carlo 99.7 %")
    ax.plot(m, curve["p95"], color="C0", lw=1.0, label="Monte Carlo 95 %")
    ax.plot(m, curve["p50"], color="C0", lw=1.6, label="Monte Carlo median")
    ax.plot(m, curve["max"], color="k", lw=0.7, alpha=0.7, label=f"Monte Carlo max ({curve['samples']} samples)")
    ax.set_xlim(min(x.min(), m.min()), max(x.max(), m.max()))
    ax.set_ylim(0, float(np.max(curve["bound"])) * 1.08)
    ax.set_xlabel("input angle (deg)")
    ax.set_ylabel("deviation of the output point (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), framealpha=0.85, borderaxespad=0)
    ax.set_title(title or "output-point accuracy across the motion", fontsize=10)
    fig.subplots_adjust(left=0.07, right=0.72, bottom=0.13, top=0.91)
    return _save(fig, path)


def plot_accuracy_paths(data: Mapping, path: Path, title: str = "") -> Path:
    """Left: the nominal path ``nominal`` (K, 2), Monte Carlo paths ``paths`` (n, K, 2) and the band
    ``bound`` (K,): the union of the discs of that radius about the nominal points. Right: histogram of ``per_sample`` with its percentiles and the proved ``worst_case``."""
    plt = _plt()
    fig, (ax, hx) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [1.2, 1]})
    Y = np.asarray(data["nominal"], float)
    for k, P in enumerate(np.asarray(data["paths"], float)):
        ax.plot(P[:, 0], P[:, 1], color="C0", lw=0.4, alpha=0.25, label="Monte Carlo paths" if k == 0 else None)
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    # the band: the union of the discs of radius bound about each nominal point (opaque, so the union)
    discs = [Circle((float(x), float(y)), float(r)) for (x, y), r in zip(Y, np.asarray(data["bound"], float))]
    ax.add_collection(PatchCollection(discs, facecolor="#f6c9c4", edgecolor="none", zorder=0))
    ax.plot([], [], color="#f6c9c4", lw=6, label="worst-case band (proved)")
    ax.plot(Y[:, 0], Y[:, 1], color="k", lw=1.4, label="nominal path")
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x in the ground frame (mm)")
    ax.set_ylabel("y (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best", framealpha=0.85)
    ax.set_title(f"path (band x{data.get('magnify', 1):g})" if data.get("magnify", 1) != 1 else "path", fontsize=10)
    v = np.asarray(data["per_sample"], float)
    hx.hist(v, bins=60, color="C0", alpha=0.7)
    for q, ls in ((0.5, "-"), (0.95, "--"), (0.997, ":")):
        x = float(np.quantile(v, q))
        hx.axvline(x, color="C0", ls=ls, lw=1.2, label=f"{q * 100:g} %: {x:.3f} mm")
    hx.axvline(float(data["worst_case"]), color="C3", lw=1.6, label=f"worst case {float(data['worst_case']):.3f} mm")
    hx.set_xlabel("largest deviation over the range (mm)")
    hx.set_ylabel("samples")
    hx.grid(alpha=0.3)
    hx.legend(fontsize=7, loc="upper right", framealpha=0.85)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.13, top=0.88, wspace=0.22)
    return _save(fig, path)


# ============================================================================== (d) 3D model
def read_stl(path: Path) -> np.ndarray:
    """Triangles (n, 3, 3) of a binary or ASCII STL file (numpy only: fast, no mesh processing)."""
    data = Path(path).read_bytes()
    if len(data) >= 84:
        n = int(np.frombuffer(data, "<u4", 1, 80)[0])
        if 84 + 50 * n == len(data):
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
            return np.frombuffer(data, rec, n, 84)["v"].astype(float)
    txt = data.decode("ascii", "replace").split()
    out = [(float(txt[k + 1]), float(txt[k + 2]), float(txt[k + 3]))
           for k in range(len(txt) - 3) if txt[k] == "vertex"]
    return np.array(out, float).reshape(-1, 3, 3)


def load_meshes(paths: Sequence[tuple[Path, Any]]) -> list[tuple[np.ndarray, Any]]:
    """[(triangles (n,3,3), color)] from (STL path, color) pairs."""
    return [(read_stl(p), color) for p, color in paths]


def _subdivide(T: np.ndarray, h: float, max_out: int) -> np.ndarray:
    """Split triangles (n,3,3) at edge midpoints (4 ways) until every edge is <= h, so the
    painter's depth order of small pieces is right (long faces of extruded bars otherwise are not)."""
    out = []
    while len(T):
        e = np.stack([np.linalg.norm(T[:, 1] - T[:, 0], axis=1), np.linalg.norm(T[:, 2] - T[:, 1], axis=1),
                      np.linalg.norm(T[:, 0] - T[:, 2], axis=1)], 1).max(1)
        big = e > h
        out.append(T[~big])
        T = T[big]
        if not len(T) or sum(len(o) for o in out) + 4 * len(T) > max_out:
            out.append(T)
            break
        a, b, c = T[:, 0], T[:, 1], T[:, 2]
        ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
        T = np.concatenate([np.stack(t, 1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return np.concatenate(out) if out else T


def _auto_azimuth(meshes) -> float:
    """A view from 35 deg off the normal of the model's long horizontal axis (never along it)."""
    pts = np.concatenate([T.reshape(-1, 3)[:, :2] for T, _ in meshes if len(T)]) if meshes else np.zeros((1, 2))
    c = pts - pts.mean(0)
    w, v = np.linalg.eigh(c.T @ c)
    ax = v[:, -1]
    beta = math.degrees(math.atan2(ax[1], ax[0]))
    return beta - 90.0 - 35.0


def _normals(T: np.ndarray) -> np.ndarray:
    n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def plot_model(meshes: Sequence[tuple[np.ndarray, Any]], path: Path, *, max_faces: int = 16000,
               azim_deg: float | None = None, elev_deg: float = 40.0, title: str = "") -> Path:
    """Orthographic flat-shaded rendering of meshes [(triangles (n,3,3), rgba)], painter's algorithm.

    Back faces are culled and large faces subdivided (depth order); above ``max_faces`` front faces
    the smallest (in projection) are dropped (they cover few pixels at this resolution). The default
    azimuth looks across the model's long axis."""
    plt = _plt()
    from matplotlib.collections import PolyCollection

    if azim_deg is None:
        azim_deg = _auto_azimuth(meshes)
    allv = [T.reshape(-1, 3) for T, _ in meshes if len(T)]
    size = float(np.max(np.ptp(np.concatenate(allv), axis=0))) if allv else 1.0
    az, el = math.radians(azim_deg), math.radians(elev_deg)
    view = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])  # towards eye
    right = np.array([-math.sin(az), math.cos(az), 0.0])
    up = np.cross(view, right)
    light = view * 0.6 + up * 0.5 + right * 0.3
    light /= np.linalg.norm(light)
    tris, cols, depth, area = [], [], [], []
    for T, color in meshes:
        if len(T) == 0:
            continue
        nrm = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
        ln = np.linalg.norm(nrm, axis=1)
        ok = ln > 0
        T, nrm, ln = T[ok], nrm[ok], ln[ok]
        nrm = nrm / ln[:, None]
        front = nrm @ view > 0
        T, nrm = T[front], nrm[front]
        if len(T) < max_faces // 2:
            k = len(T)
            T = _subdivide(T, size / 25.0, max_faces // max(len(meshes), 1))
            nrm = np.repeat(nrm, 1, axis=0) if len(T) == k else _normals(T)
        P2 = np.stack([T @ right, T @ up], -1)  # (n, 3, 2)
        e1, e2 = P2[:, 1] - P2[:, 0], P2[:, 2] - P2[:, 0]
        a2 = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        shade = 0.35 + 0.65 * np.clip(nrm @ light, 0, 1)
        base = np.array(color if color is not None else (0.6, 0.6, 0.65, 1.0), float)[:3]
        c = np.clip(base[None] * shade[:, None], 0, 1)
        tris.append(P2)
        cols.append(c)
        depth.append((T @ view).mean(1))
        area.append(a2)
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    ax.set_axis_off()
    if tris:
        P2 = np.concatenate(tris)
        C = np.concatenate(cols)
        D = np.concatenate(depth)
        A = np.concatenate(area)
        if len(P2) > max_faces:
            keep = np.argpartition(-A, max_faces)[:max_faces]
            P2, C, D = P2[keep], C[keep], D[keep]
        order = np.argsort(D)  # far first
        pc = PolyCollection(P2[order], facecolors=C[order], edgecolors=C[order], linewidths=0.2)
        ax.add_collection(pc)
        lo, hi = P2.reshape(-1, 2).min(0), P2.reshape(-1, 2).max(0)
        pad = 0.04 * float(np.max(hi - lo))
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_title(title or "assembled model (orthographic view)", fontsize=10)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.93)
    return _save(fig, path)
