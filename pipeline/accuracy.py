"""How accurately the built mechanism moves (issue 12): the output point's figures for a build pose, with
the joints' clearances from the fabrication (:func:`model_for`, :func:`analyse`), as ``pose.json``'s
``accuracy`` section, the human summary, the pose chosen for accuracy beside the one chosen for link
variability, and a sweep's accuracy columns. The model, its worst case and its Monte Carlo are in
:mod:`pipeline.accuracy_model` (the model and its proofs are described there)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

from .accuracy_model import AccuracyError, AccuracyModel, MonteCarlo, PoseTerms, WorstCase, build_model, sample_region

__all__ = ["AccuracyError", "AccuracyModel", "WorstCase", "MonteCarlo", "Analysis", "PoseTerms", "model_for",
           "analyse", "sample_region", "accuracy_json", "accuracy_text", "accuracy_section", "variability_comparison",
           "BUILD_SAMPLES", "sweep_columns", "joint_clearances", "objective_clearances"]

#: Monte Carlo samples of the ``accuracy`` section a build writes into ``pose.json`` (seed 0).
BUILD_SAMPLES = 10_000


def model_for(mech, positions: Mapping[str, Sequence[float]], fab=None, clearance=None,
              scaled: bool = True) -> AccuracyModel:
    """:func:`~pipeline.accuracy_model.build_model` with the clearances from ``fab`` (a
    :class:`~pipeline.fabrication.Fabrication`; resolved from the spec when None) unless ``clearance``
    {joint: mm} is given."""
    if clearance is None:
        clearance = joint_clearances(mech, fab)
    return build_model(mech, positions, clearance, scaled)


def objective_clearances(mech, fab=None) -> dict[str, float] | None:
    """What ``optimize(clearance=...)`` needs for the spec's objective: :func:`joint_clearances` for the
    accuracy objectives, None for the links' variability."""
    return joint_clearances(mech, fab) if mech.objective.kind.startswith("accuracy") else None


def joint_clearances(mech, fab=None) -> dict[str, float]:
    """{joint: radial clearance mm} of the fabrication ``fab`` (resolved from the spec when None)."""
    if fab is None:
        from . import fabrication

        fab = fabrication.resolve(mech, check=False)
    return {j: float(f.params.radial_clearance) for j, f in fab.joints.items()}


@dataclass(frozen=True)
class Analysis:
    model: AccuracyModel
    worst: WorstCase
    placement: WorstCase
    clearance: WorstCase
    lower_bound_mm: float
    lower_at_deg: float
    mc: MonteCarlo | None


def analyse(mech, positions, fab=None, samples: int = 10_000, seed: int = 0, clearance=None,
            curves: bool = False) -> Analysis:
    """Worst case (total, placement only, clearance only), its exact lower bound and the Monte Carlo."""
    m = model_for(mech, positions, fab, clearance)
    wc = m.worst_case()
    pl = m.worst_case(use_c=False) if m.rho.any() else wc
    cl = m.worst_case(use_e=False)
    lb, lat = m.lower_bound(wc)
    mc = m.monte_carlo(samples, seed, curves=curves) if samples else None
    if mc is not None and float(mc.per_sample.max()) > wc.bound_mm:
        raise AccuracyError(f"Monte Carlo max {mc.per_sample.max():.9g} mm exceeds the proved worst case "
                            f"{wc.bound_mm:.9g} mm: the bound is wrong", mech.name)
    return Analysis(m, wc, pl, cl, lb, lat, mc)


def _r(x: float, nd: int = 6) -> float:
    return float(round(float(x), nd))


def accuracy_json(a: Analysis) -> dict:
    """The ``accuracy`` section of ``pose.json`` (mm and degrees, rounded to 1e-6)."""
    m = a.model
    out = {
        "point": {"link": m.out, "at": [_r(v) for v in m.at]},
        "range_deg": [_r(v) for v in m.range_deg],
        "worst_case_mm": _r(a.worst.bound_mm),
        "placement_mm": _r(a.placement.bound_mm),
        "clearance_mm": _r(a.clearance.bound_mm),
        "worst_at_deg": _r(a.worst.worst_at_deg, 3),
        "lower_bound_mm": _r(a.lower_bound_mm),
        "first_order_mm": _r(a.worst.first_order_mm),
        "remainder_mm": _r(a.worst.remainder_mm),
        "cell_deg": _r(a.worst.cell_deg),
        "clearance_draw": "one offset per joint and sample, uniform in its disc, held in the ground frame over the motion",
    }
    if a.mc is not None:
        mc = a.mc
        out["monte_carlo"] = {"samples": mc.samples, "seed": mc.seed, "angles": len(mc.theta_deg),
                              "p50_mm": _r(mc.quantile(0.5)), "p95_mm": _r(mc.quantile(0.95)),
                              "p997_mm": _r(mc.quantile(0.997)), "max_mm": _r(mc.per_sample.max())}
    return out


def accuracy_section(mech, positions, fab=None, samples: int = BUILD_SAMPLES, seed: int = 0) -> dict:
    """pose.json's ``accuracy``: :func:`accuracy_json`, or, when the worst case cannot be certified
    (a toggle in the range, errors too large for the first order), the point, the range and ``error``
    saying why (a build says so rather than guessing, and does not fail for it)."""
    try:
        return accuracy_json(analyse(mech, positions, fab, samples=samples, seed=seed))
    except AccuracyError as e:
        acc = mech.accuracy
        return {"point": {"link": acc.link, "at": [_r(v) for v in acc.at]}, "error": str(e),
                "monte_carlo": {"samples": samples, "seed": seed}}


def _figures(acc: dict) -> dict:
    keys = ("worst_case_mm", "placement_mm", "clearance_mm", "lower_bound_mm", "error")
    out = {k: acc[k] for k in keys if k in acc}
    if "p997_mm" in (acc.get("monte_carlo") or {}):
        out["p997_mm"] = acc["monte_carlo"]["p997_mm"]
    return out


def variability_comparison(mech, pose: dict, fab, margin: float, same_layer=(), deadline=None) -> dict:
    """pose.json's ``comparison`` for an accuracy objective: the chosen pose beside the pose chosen for
    link variability (the default ``sum`` objective, searched with the same margin and layers), each with
    its joints, its links' variabilities and their sum, and its accuracy figures (:func:`accuracy_section`)."""
    from .mechanism import Objective
    from .optimizer import evaluate_pose, optimize

    vm = mech.model_copy(update={"objective": Objective(kind="sum", weights={n: 1.0 for n in mech.links})})
    vres = optimize(vm, margin=margin, same_layer=same_layer, time_limit=None, deadline=deadline)

    def entry(positions, acc):
        ev = evaluate_pose(vres.problem, positions)
        return {"joints": {j: [float(x), float(y)] for j, (x, y) in positions.items()},
                "variability_sum_mm": _r(ev["objective"]),
                "links_mm": {l: _r(e["variability"]) for l, e in ev["links"].items()}, "accuracy": _figures(acc)}

    chosen = {j: tuple(v) for j, v in pose["joints"].items()}
    return {"chosen": {"objective": mech.objective.kind, **entry(chosen, pose["accuracy"])},
            "variability_optimal": {"objective": "sum", "certified": bool(vres.certified), "gap": float(vres.gap),
                                    **entry(vres.positions, accuracy_section(mech, vres.positions, fab))}}


def accuracy_text(name: str, js: dict) -> str:
    """The human summary of an ``accuracy`` section (:func:`accuracy_json`)."""
    p = js["point"]
    if "error" in js:
        return f"{name}: output point on {p['link']} at ({p['at'][0]:g}, {p['at'][1]:g}): NOT certified: {js['error']}"
    lo, hi = js["range_deg"]
    lines = [f"{name}: output point on {p['link']} at ({p['at'][0]:g}, {p['at'][1]:g}), input {lo:g} .. {hi:g} deg",
             f"  worst case {js['worst_case_mm']:.4f} mm (proved: first order {js['first_order_mm']:.4f} + "
             f"remainder {js['remainder_mm']:.4f}) at {js['worst_at_deg']:.2f} deg; placement alone "
             f"{js['placement_mm']:.4f} mm, clearance alone {js['clearance_mm']:.4f} mm",
             f"  lower bound {js['lower_bound_mm']:.4f} mm (extreme errors solved exactly; the worst case is "
             f"{js['worst_case_mm'] / js['lower_bound_mm']:.3f} x it)" if js["lower_bound_mm"] > 0 else
             "  lower bound 0 mm"]
    mc = js.get("monte_carlo")
    if mc:
        lines.append(f"  Monte Carlo ({mc['samples']} samples, seed {mc['seed']}, {mc['angles']} angles; clearance "
                     f"held in the ground frame): p50 {mc['p50_mm']:.4f}, p95 {mc['p95_mm']:.4f}, "
                     f"p99.7 {mc['p997_mm']:.4f}, max {mc['max_mm']:.4f} mm")
    return "\n".join(lines)


#: Monte Carlo samples per variant of a sweep's accuracy columns (:func:`sweep_columns`)
SWEEP_SAMPLES = 2000


def sweep_columns(mech, result) -> dict:
    """A sweep evaluator (``evaluators: [pipeline.accuracy:sweep_columns]``): the output point's
    figures at the variant's certified pose, as columns ``accuracy.<figure>`` (mm; Monte Carlo with
    :data:`SWEEP_SAMPLES` samples, seed 0). A variant without ``accuracy:`` or whose worst case cannot
    be certified is a row with that error."""
    from .fabrication import resolve

    if mech.accuracy is None:
        raise AccuracyError(f"{mech.name}: the spec names no output point (accuracy: {{point: ...}}), "
                            "so the sweep's accuracy columns cannot be computed", mech.name)
    js = accuracy_json(analyse(mech, result.positions, resolve(mech), samples=SWEEP_SAMPLES, seed=0))
    mc = js["monte_carlo"]
    return {"accuracy.worst_case_mm": js["worst_case_mm"], "accuracy.placement_mm": js["placement_mm"],
            "accuracy.clearance_mm": js["clearance_mm"], "accuracy.lower_bound_mm": js["lower_bound_mm"],
            "accuracy.p95_mm": mc["p95_mm"], "accuracy.p997_mm": mc["p997_mm"]}
