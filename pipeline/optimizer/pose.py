"""A pose's figures (constraints, per-link variabilities) and the ``pose.json`` contract."""
from __future__ import annotations

import numpy as np

from .problem import Problem

__all__ = ["SPEC_FIELD", "evaluate_pose", "pose_json", "not_certified_text"]


def not_certified_text(o: dict) -> str:
    """The line saying why pose.json's ``objective`` ``o`` is not certified."""
    if o.get("kind") == "accuracy_p997":
        return f"NOT certified: {o.get('stop')}; the pose is the best found"
    return (f"NOT certified: the search stopped at gap {o['gap']:.2e} before certifying the optimum; "
            "the pose is the best found, not proved optimal")

SPEC_FIELD = {
    "min_link_angle": "constraints.min_link_angle_deg",
    "max_link_angle": "constraints.max_link_angle_deg",
    "min_joint_spacing": "constraints.min_joint_spacing",
    "bed_margin": "process.bed",
    "layer_non_crossing": "fabrication.layers",
}
"""The spec field each constraint comes from (for error messages)."""


def evaluate_pose(problem: Problem, positions: dict, psi: float | None = None) -> dict:
    """Per-link and per-pair distances and constraint values at one pose given by bed positions
    (``psi``: the bed rotation in radians, needed for a prismatic joint's rail on the ground)."""
    P = problem
    pos = np.array([[positions[j] for j in P.joints]], float)
    val, per_link, detail = P.objective_at(pos, None if psi is None else np.array([psi]))
    links = {}
    for li, name in enumerate(P.links):
        ps = [(p, detail[k]) for k, p in enumerate(P.pairs) if p.link_index == li]
        entry = {"joints": list(P.mech.links[name].joints)}
        if len(ps) == 1:
            p, (dmin, dmax, err) = ps[0]
            entry.update(nominal=p.length, d_min=float(dmin[0]), d_max=float(dmax[0]),
                         variability=float(dmax[0] - dmin[0]), error_bound=float(2 * err[0]))
        else:
            entry["pairs"] = [{"joints": [p.i, p.j], "nominal": p.length, "d_min": float(dmin[0]),
                               "d_max": float(dmax[0]), "variability": float(dmax[0] - dmin[0])}
                              for p, (dmin, dmax, err) in ps]
            entry["variability"] = float(per_link[0, li])
        if any(t.li == li for t in P.line_terms):  # a rail: its offsets count (see "prismatic")
            if "pairs" not in entry:
                keys = ("nominal", "d_min", "d_max", "variability")
                entry["pairs"] = [{"joints": [ps[0][0].i, ps[0][0].j], **{k: entry.pop(k) for k in keys}}]
                entry.pop("error_bound")
            entry["variability"] = float(per_link[0, li])
            entry["rail_variability"] = float(per_link[0, li]) - sum(x["variability"] for x in entry["pairs"])
        links[name] = entry
    ang = P.lk.link_angles(pos)
    ev = P.cons.evaluate(pos, ang, P.uniform)
    cons = {n: {"value": float(v[0]), "limit": float(lim), "sense": s, "satisfied": bool(sat[0])}
            for n, (v, lim, s, sat) in ev.items()}
    return {"objective": float(val[0]), "links": links, "constraints": cons}


def pose_json(res) -> dict:
    P = res.problem
    ev = evaluate_pose(P, res.positions, float(res.q[0]))
    q = res.q
    inputs = {}
    for k, inp in enumerate(P.lk.inputs):
        inputs[getattr(inp, "link", f"input{k}")] = float(np.degrees(q[1 + k]) % 360.0)
    pos_row = np.array([res.positions[j] for j in P.joints], float)
    report = P.lk.branch_report(pos_row) if P.lk.dyads else {}
    pose = {
        "psi_deg": float(np.degrees(q[0]) % 360.0),
        "inputs_deg": inputs,
        "branches": report,
    }
    if P.lk.fourbar is not None and report:
        pose["branch"] = next(iter(report.values()))["name"]
    if P.corner or P.tau:
        sol = P.lk.solve(q[None, 1:1 + P.m], np.asarray(res.branches, int))
        turned = P.lk.place(sol.pos, q[:1], np.zeros((1, 2)))
        pose["offset"] = [float(v) for v in P.offset(turned, q[None])[0]]
        if P.corner:
            pose["placement"] = ("pushed against the linear field's gradient to the bed margin (exact: every scale is "
                                 "smallest there)")
        else:
            pose["placement"] = (f"offset with g.t = {float(q[-1]):.6g} (the linear field's gradient g; the variabilities "
                                 "depend on the offset only through g.t, which the search optimised)")
    elif not P.uniform:
        pose["offset"] = [float(q[-2]), float(q[-1])]
    else:
        pose["placement"] = "joints' bounding box centred on the bed (uniform field)"
    out = {
        "mechanism": res.mech.name,
        "joints": {j: [x, y] for j, (x, y) in res.positions.items()},
        "links": ev["links"],
        "objective": {"kind": P.kind, "value": ev["objective"], "lower_bound": res.lower_bound,
                      "gap": res.gap, "certified": res.certified, "stop": res.stop},
        "constraints": ev["constraints"],
        "pose": pose,
        "search": {"boxes": res.boxes, "seconds": res.seconds, "branch_sets": len(P.branch_sets),
                   "symmetries": list(P.symmetries), "stop": res.stop,
                   "link_floors": [dict(f) for f in res.floors]},
    }
    if res.optima:
        out["optimal_orientations"] = res.optima
    if P.line_terms:
        from .rails import prismatic_json

        out["prismatic"] = prismatic_json(P, res.positions, float(res.q[0]))
    return out
