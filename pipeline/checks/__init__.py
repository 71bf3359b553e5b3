"""Proof that it prints and moves: static, swept and mesh clearance checks, branch safety.

Millimetres, radians internally, degrees in JSON. What is certified, and how, is told by the module
of each check, in the order a build runs them:

* :mod:`.bodies`: the prisms of the plan's parts (``pipeline.parts``) and the gap each pair must
  keep (designed pin/bore pairs, designed contacts, the process clearance).
* :mod:`.static` (:func:`static_check`): every pair of prisms in the build pose, exact.
* :mod:`.kinematic`: the linkage seen from the build pose; bodies moving rigidly with their links.
* :mod:`.circuits` (:func:`circuit_check`, :func:`motion_range`): the working branch is on the
  build pose's circuit, and the working range is reachable on it.
* :mod:`.swept` (:func:`swept_check`, :func:`swept_gap_curve`): a certified lower bound of every
  pair's gap over the whole working range, from the kinematics' interval enclosures.
* :mod:`.motion_layers` (:func:`swept_conflicts`, :func:`swept_columns`,
  :func:`motion_aware_layers`): the layer conflicts of the whole motion, before the plan exists.
* :mod:`.mesh` (:func:`mesh_check`, :func:`plan_meshes`): independent confirmation on meshes with
  manifold3d volumes and gaps.
* **Layers and supports**: ``static.as_sliced`` gives each designed axial gap as a slicer's layers
  produce it (:func:`pipeline.layergrid.as_sliced_gaps`); ``supports`` verifies that no bottom face
  is left over air beyond the process's limits with the plan's supports in place
  (:func:`pipeline.supports.support_check`). Supports (parts of kind ``support``) move with no link:
  they are not swept; in the pose they keep the contact gap axially and the clearance in plan.
* :mod:`.run` (:func:`check_assembly`, :func:`write_checks`): all of them into ``checks.json``, from a
  plan. Re-checking a built output directory (and verifying its deliverables) is
  :func:`pipeline.verify.run_checks`.
"""
from __future__ import annotations

from .bodies import TOL, Body, bodies_of
from .circuits import CircuitResult, circuit_check, motion_range
from .mesh import MeshResult, mesh_check, plan_meshes
from .motion_layers import motion_aware_layers, swept_columns, swept_conflicts
from .run import benchmark, check_assembly, checks_json, mesh_requirements, write_checks
from .static import PairCheck, StaticResult, static_check
from .swept import SweptResult, swept_check, swept_gap_curve

__all__ = [
    "TOL",
    "Body",
    "PairCheck",
    "StaticResult",
    "SweptResult",
    "CircuitResult",
    "MeshResult",
    "bodies_of",
    "static_check",
    "swept_check",
    "swept_gap_curve",
    "circuit_check",
    "motion_range",
    "mesh_check",
    "plan_meshes",
    "swept_conflicts",
    "swept_columns",
    "motion_aware_layers",
    "checks_json",
    "write_checks",
    "mesh_requirements",
    "benchmark",
    "check_assembly",
]
