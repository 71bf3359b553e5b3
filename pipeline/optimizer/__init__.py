"""Certified optimal build pose: branch and bound over the pose variables.

Pose variables ``q = (psi, theta_1..theta_m[, x, y])``: the rotation of the whole mechanism on the bed,
the independent input angles (relative to the ground link), and, under a non-uniform field, the bed
position of the ground frame's origin (eliminated exactly under a linear field with star-shaped regions:
:attr:`Problem.corner`). The dyads' branch signs are a discrete variable: every allowed combination is
searched (one of each mirror pair where :func:`search_symmetries` proves them equivalent).

Objective (paper eq. 6): per link, the sum over its joint pairs of ``D_max - D_min``; then sum, max or a
weighted sum over all links (ground included). Or the output point's proved worst-case deviation
(``accuracy``) or its Monte Carlo p99.7 (``accuracy_p997``): :mod:`.output_accuracy`.

Lower bounds over a box of pose variables (the best of them is kept; each is proved):
* the kinematics' conservative interval extension (joint boxes, link frame-angle intervals),
* first order, for each joint pair, ``V(phi_c, s_c) - Lip_phi * h_phi - 2 (rho_i ds_i + rho_j ds_j) - 2 err``:
  the variability at the middle of the pair's direction interval and of its joints' field-scale ranges
  (joint boxes clipped to the bed less its margin), with the exact Lipschitz constant of V in the
  direction angle (``distances.angle_lipschitz``) and the Hausdorff bound of scaling a region (rho is the
  region's circumradius),
* second order (:meth:`Problem._second_order`): smooth witness minorants of each V with the interval
  Jacobian of the link angles; for ``max`` per link and across the two largest links; with a Lagrangian
  term for the most nearly active link-angle limit,
* constraints classified on the box: surely infeasible boxes are pruned.
* for ``max`` under a field, each box's bound raised to the proved minimum of one link placed alone
  (:mod:`.floors`), where the optimum is that link's own minimum.
Upper bounds are actual poses (box centres) that close and meet every constraint.

Certificate: the search stops when ``UB - LB <= gap * UB``, a relative test with no absolute slack. Every
lower bound subtracts the distances' certified error and a rounding budget (``ROUND_FACTOR``); when that
budget exceeds ``SCALE_SHARE`` of the gap the spec is refused (:class:`ScaleError`). Infeasibility is proved
when every box is pruned; a search stopped by a limit says so (``Result.stop``, ``InfeasibleError.proved``).
"""
from __future__ import annotations

from .bounds import DEFAULT_TIME_LIMIT, TWO_PI, ScaleError
from .pose import evaluate_pose, pose_json
from .output_accuracy import AccuracyProblem, problem_for
from .problem import Problem
from .search import Result, circuit_domains, optimize, parametrization, search_symmetries

__all__ = ["optimize", "Result", "Problem", "AccuracyProblem", "problem_for", "evaluate_pose", "pose_json", "ScaleError", "TWO_PI",
           "DEFAULT_TIME_LIMIT", "circuit_domains", "search_symmetries", "parametrization"]
