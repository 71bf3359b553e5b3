"""Planar kinematics of linkages (revolute and prismatic joints): mobility, dyad decomposition, solve,
intervals.

Conventions (all documented values, millimetres and radians):

* Every link is a rigid body given by its joints' local coordinates (``shape``). A link's *frame
  angle* ``phi`` places it as ``world(j) = R(phi) @ shape[j] + t``. The ground link is placed in its
  own local frame (``phi = 0, t = 0``): the *ground frame* is the ground link's shape coordinates.
  ``link_angles`` recovers ``phi`` from the first two joints of each link's shape.
* Inputs: the frame angle of an input link, measured in the ground frame (``Input.ref_link`` is
  always the ground link). For a crank pivoted on the ground this is the usual crank angle.
* Dyad branch sign: a dyad places joint ``C`` from ``P`` (on ``link_a``) and ``Q`` (on ``link_b``);
  ``s = +1`` when ``C`` lies to the left of the directed line ``P -> Q`` (``cross(Q-P, C-P) > 0``).
  ``link_a`` is the one of the two links that comes first in the spec's link order.
* Four-bar branch names (Norton's convention, *Design of Machinery*, ch. 4, position analysis:
  the minus root of the tangent half-angle solution for the rocker is "open"): with ``A`` the
  input (crank) pivot, ``B`` the crank-coupler joint, ``C`` the coupler-rocker joint and ``D`` the
  rocker pivot, the branch is **open** when ``cross(D - B, C - B) > 0`` (``C`` to the left of the
  directed line ``B -> D``) and **crossed** otherwise. Drawn with ``A -> D`` along +x and the crank
  pointing up (+90 deg), the open assembly is the convex quadrilateral with ``C`` above the ground.
  This label is constant along a circuit (it changes only at a toggle, where ``B, C, D`` are
  collinear); a purely visual "links do not cross" label is not (it flips when the crank passes
  the ground line). The label is chiral: a mirrored mechanism gets the other name.
* Closure tolerance at toggles: ``eps = max(tol, 1e-12 * max(d, a, b, 1))`` (``Linkage.tol``).
* Prismatic joints (``Linkage(..., prismatic=...)``): the joint is a point of its slider block that
  slides on the line ``a0 + s u`` of its rail (``s``, the station, within the stroke, else the mechanism
  does not assemble); the block's frame angle is its rail's. RRP and RPR dyads
  (:class:`~.topology.Slide`, :mod:`.slides`) carry the branch sign "ahead" (+1: the joint lies ahead
  of the dyad's other placed joint along ``u``) or "behind"; Grubler counts each prismatic pair as one
  degree of freedom.

Modules, in the order of the data flow: :mod:`.topology` (mobility, dyad decomposition),
:mod:`.solve` (positions for given inputs and branches, placing on the bed), :mod:`.intervals`
(enclosures over input boxes and of the input Jacobian), :mod:`.branches` (dyad signs, their names,
which close), :mod:`.sweep` (continuation to the next toggle), :mod:`.circuits` (circuits, Grashof,
reachable input intervals); :mod:`.angles` holds the exact angle ranges they share and
:mod:`.linkage` the :class:`Linkage` that ties them together.
"""
from __future__ import annotations

from .angles import arc_box, cos_range, sin_range
from .circuits import Circuit, GrashofInfo, ReachableInterval, Run
from .intervals import IntervalSolution, angle_jacobian_intervals
from .linkage import Linkage
from .solve import Solution
from .sweep import SweepEvent, SweepResult
from .topology import Dyad, FourBar, Input, Rigid, Slide, grubler

__all__ = [
    "Linkage",
    "angle_jacobian_intervals",
    "cos_range",
    "sin_range",
    "Input",
    "Dyad",
    "Slide",
    "Rigid",
    "Solution",
    "IntervalSolution",
    "GrashofInfo",
    "FourBar",
    "SweepEvent",
    "SweepResult",
    "ReachableInterval",
    "Run",
    "Circuit",
    "arc_box",
    "grubler",
]
