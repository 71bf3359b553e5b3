"""The :class:`Linkage`: one object per mechanism, holding its :class:`Topology` and delegating each
question to the module of its concern (solve, intervals, branches, sweep, circuits)."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from . import branches as _branches
from . import circuits as _circuits
from . import intervals as _intervals
from . import solve as _solve
from . import sweep as _sweep
from .circuits import Circuit, GrashofInfo, ReachableInterval
from .intervals import IntervalSolution
from .solve import Solution
from .sweep import SweepResult
from .topology import Topology

__all__ = ["Linkage"]


class Linkage:
    """A planar linkage of rigid links joined by revolute joints, decomposed into solve steps.

    Parameters
    ----------
    links: ``{link: {joint: (x, y)}}`` local coordinates of each link's joints.
    ground: name of the ground link.
    joint_order: order of ``self.joints`` (default: first appearance in ``links``).
    prefer_inputs: links to try first as inputs (e.g. the spec's ``motion.input``).
    tol: absolute closure tolerance at toggles (see the package docstring).
    prismatic: ``{joint: pipeline.mechanism.Prismatic}`` (rail, block, axis, stroke), default none.
    check_closure: scan the inputs for at least one closing configuration (raises otherwise).

    The structure (links, joints, mobility, solve steps) is ``self.topology``
    (:class:`~pipeline.kinematics.topology.Topology`); its attributes are readable here too.
    """

    def __init__(
        self,
        links: Mapping[str, Mapping[str, Sequence[float]]],
        ground: str,
        *,
        joint_order: Sequence[str] | None = None,
        prefer_inputs: Sequence[str] = (),
        tol: float = 1e-12,
        check_closure: bool = True,
        prismatic: Mapping[str, Any] | None = None,
    ):
        self.topology = Topology(links, ground, joint_order=joint_order, prefer_inputs=prefer_inputs,
                                 prismatic=prismatic)
        self.tol = float(tol)
        self._circuits: tuple | None = None  # (n, circuits) of the last circuits(n)
        self.closing_branches: list[np.ndarray] = self.branch_combinations()
        if check_closure:
            self.closing_branches = _branches.closing_branches(self)

    @classmethod
    def from_mechanism(cls, mech: Any, **kw) -> "Linkage":
        """Build from a spec :class:`~pipeline.mechanism.Mechanism`: its links' shapes, ground and
        joint order, with ``motion.input`` (when given) preferred as the input."""
        links = {name: dict(ls.shape) for name, ls in mech.links.items()}
        kw.setdefault("joint_order", mech.joint_names)
        if getattr(mech, "prismatic", None):
            kw.setdefault("prismatic", mech.prismatic)
        inp = mech.input_link
        if inp is not None and "prefer_inputs" not in kw:
            kw["prefer_inputs"] = [inp]
        return cls(links, mech.ground, **kw)

    # -- structure (read from the topology) --------------------------------------------------
    ground = property(lambda self: self.topology.ground, doc="Name of the ground link.")
    link_names = property(lambda self: self.topology.link_names, doc="Links in spec order.")
    shape = property(lambda self: self.topology.shape, doc="{link: {joint: (2,) local coordinates}}.")
    joints = property(lambda self: self.topology.joints, doc="Joints in solve-array order.")
    jidx = property(lambda self: self.topology.jidx, doc="{joint: index in ``joints``}.")
    prismatic = property(lambda self: self.topology.prismatic, doc="{joint: Prismatic} (rail, block, axis, stroke).")
    lidx = property(lambda self: self.topology.lidx, doc="{link: index in ``link_names``}.")
    joint_links = property(lambda self: self.topology.joint_links, doc="{joint: links meeting there}.")
    scale = property(lambda self: self.topology.scale, doc="Largest coordinate or link span (mm).")
    mobility = property(lambda self: self.topology.mobility, doc="Grubler mobility (>= 0).")
    steps = property(lambda self: self.topology.steps, doc="Solve steps (Input, Dyad, Rigid).")
    inputs = property(lambda self: self.topology.inputs, doc="The Input steps (list[Input]).")
    dyads = property(lambda self: self.topology.dyads, doc="The Dyad steps (list[Dyad]).")
    fourbar = property(lambda self: self.topology.fourbar, doc="FourBar roles, or None when not a four-bar.")
    n_inputs = property(lambda self: self.topology.n_inputs, doc="Number of inputs.")
    n_dyads = property(lambda self: self.topology.n_dyads, doc="Number of dyads.")

    def dyad_lengths(self, i: int):
        """Lengths (a, b) of dyad ``i``: from its joint to ``p`` and to ``q``."""
        return self.topology.dyad_lengths(i)

    # -- solve (pipeline.kinematics.solve) ---------------------------------------------------
    def as_theta(self, theta) -> np.ndarray:
        """Inputs as a (K, m) array; see :func:`~pipeline.kinematics.solve.as_theta`."""
        return _solve.as_theta(self, theta)

    def solve(self, theta, branches=None) -> Solution:
        """Joint positions for inputs theta (K, m); see :func:`~pipeline.kinematics.solve.solve`."""
        return _solve.solve(self, theta, branches)

    place = staticmethod(_solve.place)

    def link_angles(self, pos) -> np.ndarray:
        """Frame angle (K, n_links) of each link; see :func:`~pipeline.kinematics.solve.link_angles`."""
        return _solve.link_angles(self, pos)

    def positions_dict(self, pos_row) -> dict:
        """One pose (J, 2) -> {joint: (x, y)}."""
        return _solve.positions_dict(self, pos_row)

    def pose_array(self, pose: Mapping[str, Sequence[float]]) -> np.ndarray:
        """{joint: (x, y)} -> (1, J, 2) (every joint required)."""
        return _solve.pose_array(self, pose)

    # -- intervals (pipeline.kinematics.intervals) -------------------------------------------
    def intervals(self, theta_lo, theta_hi, branches=None, refine=None) -> IntervalSolution:
        """Conservative enclosure over input boxes; see :func:`~pipeline.kinematics.intervals.intervals`.
        ``refine``: (pieces, depth) of :func:`~pipeline.kinematics.intervals.refine_unknown` for the boxes
        whose closure it leaves unknown (None: none)."""
        sol = _intervals.intervals(self, theta_lo, theta_hi, branches)
        if refine is None:
            return sol
        return _intervals.refine_unknown(self, theta_lo, theta_hi, branches, sol, *refine)

    # -- branches (pipeline.kinematics.branches) ---------------------------------------------
    def branch_combinations(self, spec_branch: Any = None) -> list[np.ndarray]:
        """All sign vectors compatible with ``spec_branch`` (None: all 2^n_dyads)."""
        return _branches.branch_combinations(self, spec_branch)

    def as_branches(self, branches) -> np.ndarray:
        """Dyad signs (n_dyads,); see :func:`~pipeline.kinematics.branches.as_branches`."""
        return _branches.as_branches(self, branches)

    def branch_of(self, pos) -> np.ndarray:
        """Dyad signs (K, n_dyads) of poses (K, J, 2); see :func:`~pipeline.kinematics.branches.branch_of`."""
        return _branches.branch_of(self, pos)

    def branch_names(self, signs) -> list[str]:
        """Names of a sign vector: "open"/"crossed" for a four-bar, else "<joint>:left|right"."""
        return _branches.branch_names(self, signs)

    def branch_report(self, pos_row) -> dict:
        """{joint: {sign, name, links, p, q}} of one pose (J, 2), for the JSON pose."""
        return _branches.branch_report(self, pos_row)

    def branch_signs_for(self, spec_branch: Any) -> np.ndarray:
        """Sign vector for a spec ``branch:``; see :func:`~pipeline.kinematics.branches.branch_signs_for`."""
        return _branches.branch_signs_for(self, spec_branch)

    # -- sweep and circuits (pipeline.kinematics.sweep, .circuits) ---------------------------
    def sweep(self, theta_path, branches=None, dip_tol: float = 1e-3) -> SweepResult:
        """Solve along a path with the branch held; see :func:`~pipeline.kinematics.sweep.sweep`."""
        return _sweep.sweep(self, theta_path, branches, dip_tol)

    def grashof(self) -> GrashofInfo | None:
        """Grashof classification of a four-bar (None for other mechanisms)."""
        return _circuits.grashof(self)

    def reachable_interval(self, branches=None, input_index: int = 0, start_theta=0.0,
                           n: int = 2048) -> ReachableInterval:
        """Input interval reachable from a pose; see :func:`~pipeline.kinematics.circuits.reachable_interval`."""
        return _circuits.reachable_interval(self, branches, input_index, start_theta, n)

    def circuits(self, n: int = 4096) -> list[Circuit]:
        """Circuits of a one-input mechanism (cached per ``n``); see
        :func:`~pipeline.kinematics.circuits.circuits`."""
        if self._circuits is None or self._circuits[0] != n:
            self._circuits = (n, _circuits.circuits(self, n))
        return self._circuits[1]

    def circuit_of(self, theta: float, branches) -> int:
        """Index in :meth:`circuits` of the circuit holding the pose (theta, branches)."""
        return _circuits.circuit_of(self, theta, branches)

    def same_circuit(self, theta_a, branches_a, theta_b, branches_b) -> bool:
        """True when two poses of a one-input mechanism lie on one circuit."""
        return _circuits.same_circuit(self, theta_a, branches_a, theta_b, branches_b)

    def __repr__(self):
        return (
            f"Linkage({len(self.link_names)} links, {len(self.joints)} joints, M={self.mobility}, "
            f"inputs={[i.link for i in self.inputs]}, dyads={[d.joint for d in self.dyads]})"
        )
