"""Mechanism specs: YAML in, a validated, immutable :class:`Mechanism` out.

:func:`load_spec` reads a spec file (see issue 2 for the base form; ``branch``, ``motion``, ``pose``
and ``fabrication`` come from issues 3-5), validates it strictly and raises :class:`SpecError` with a
one-line message ``"<file>: <field path>: <problem>"`` on the first problem found. Nothing unknown
is guessed: every unknown key is refused (with the valid keys and the nearest one), and every default
is listed below.

Validation happens in three layers:

1. YAML (:class:`_SpecLoader`): syntax errors carry ``line L, column C``; duplicate keys are refused
   with their field path; ``1e-3`` is read as a number (YAML 1.2 style; PyYAML's 1.1 rules would
   read it as text).
2. Structure (the pydantic models ``*Spec`` below, ``extra='forbid'``): keys, types, signs, choices.
   Their JSON Schema is :func:`mechanism_json_schema` (``pipeline schema``).
3. Meaning (:class:`_Builder`): names that must refer to joints or links, link geometry, regions
   (:func:`pipeline.regions.make_region`), the field (:func:`pipeline.fields.make_field`) and
   whether the bed can hold the mechanism.

Defaults (documented, never silent guesses):

- ``name``: the file stem (it must then be a safe name, ``[A-Za-z0-9_-]+``).
- ``units`` is required and must be ``mm``.
- ``joints.<j>.tolerance``: ``process.tolerance``; ``process.field``: uniform.
- ``ground``: the link named ``ground`` if there is one, else the first link.
- ``constraints``: ``min_link_angle_deg`` 0, ``max_link_angle_deg`` 180, ``bed_margin`` 0,
  ``min_joint_spacing`` 0, ``layer_non_crossing`` true (links sharing a layer may not cross).
- ``objective``: ``kind`` sum. ``weights`` may be given only with ``kind: weighted``; a link without
  a weight weighs 1. :attr:`Objective.weights` always holds every link (all 1 for sum and max).
- ``motion.relative_to``: the ground link; ``motion.joint``: the joint the input link shares with
  it (which must then be unique); ``motion.range_deg``: None (decided later from the kinematics).
- ``fabrication``: absent means every default of the ``fdm`` process. Optional values that are None
  are taken from the process data later (the fabrication module also does the process checks).
- Per-link fabrication overrides are ``links.<l>.template`` and ``links.<l>.params``; per-joint
  overrides are ``joints.<j>.joint`` (see :meth:`Mechanism.link_template`, :meth:`Mechanism.joint_fab`).

Other decisions: clearances must be >= 0 and sizes > 0 here (process minimums are checked later);
pin keys and insert keys do not mix in one ``joint`` mapping; ``fabrication.layers`` as a mapping
must give every link; a drawn ``pose`` gives every joint and keeps each link's joint distances within
:data:`POSE_RTOL`; ``motion.range_deg`` needs lo < hi and spans at most 360 degrees; a binary link
given by ``shape`` is stored in the canonical frame ``{j0: (0, 0), j1: (L, 0)}``.
"""
from __future__ import annotations

import difflib
import hashlib
import json
import math
import re
from pathlib import Path
from typing import Annotated, Any, Callable, Literal, Optional, Union

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    WithJsonSchema,
    model_validator,
)
from pydantic_core import PydanticCustomError

from pipeline.errors import RegionError, SpecError
from pipeline.fields import make_field
from pipeline.regions import make_region

__all__ = [
    "load_spec",
    "load_spec_data",
    "mechanism_json_schema",
    "Mechanism",
    "LinkSpec",
    "Objective",
    "Motion",
    "SpecFile",
    "ProcessSpec",
    "RegionSpec",
    "FieldSpec",
    "JointEntry",
    "LinkEntry",
    "ConstraintsSpec",
    "ObjectiveSpec",
    "MotionSpec",
    "FabricationSpec",
    "FabLink",
    "FabJoint",
    "REGION_KINDS",
    "FIELD_KINDS",
    "PROCESSES",
    "SHAPE_RTOL",
    "POSE_RTOL",
    "NAME_PATTERN",
]

#: Region kinds accepted under a ``tolerance:`` key (validated in detail by ``make_region``).
REGION_KINDS = ("box", "circle", "ellipse", "polygon", "points")
#: Field kinds accepted under ``process.field`` (validated in detail by ``make_field``).
FIELD_KINDS = ("uniform", "linear", "radial", "grid")
#: Fabrication processes (their data live under ``templates/``).
PROCESSES = ("fdm", "sla", "sls", "mjf", "sdm")
#: A binary link's ``shape`` agrees with its ``length`` when they differ by at most this, relatively.
SHAPE_RTOL = 1e-9
#: A drawn ``pose`` keeps every link's joint distances within this relative tolerance.
POSE_RTOL = 1e-3
#: Names of the mechanism, joints and links (they end up in file names).
NAME_PATTERN = r"^[A-Za-z0-9_-]+$"
_NAME_RE = re.compile(NAME_PATTERN)


# ----------------------------------------------------------------------------------------------
# Messages
# ----------------------------------------------------------------------------------------------

def _short(v: Any) -> str:
    """A short, readable rendering of an offending value."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, dict):
        return "a mapping" if len(repr(v)) > 40 else repr(v)
    r = repr(v)
    return r if len(r) <= 40 else r[:37] + "..."


def _num(x: float) -> str:
    return f"{x:g}"


def _suggest(word: Any, options: Any) -> str:
    """``"; did you mean 'x'?"`` for the nearest option, or ``""``."""
    match = difflib.get_close_matches(str(word), [str(o) for o in options], n=1, cutoff=0.6)
    return f"; did you mean '{match[0]}'?" if match else ""


def _unknown(what: str, word: Any, options: Any) -> str:
    """``unknown joint 'X'`` plus the nearest valid name, if any is close."""
    return f"unknown {what} {_short(word)}" + _suggest(word, options)


def _err(msg: str, *sub: Any) -> PydanticCustomError:
    """A validation error with our message; ``sub`` extends the field path below the current one."""
    return PydanticCustomError("spec", "{msg}", {"msg": msg, "sub": tuple(sub)})


def _raise(msg: str) -> Any:
    """Raise our validation error from an expression (for inline validators)."""
    raise _err(msg)


def _fmt_path(parts: Any) -> str:
    """``('links', 'crank', 'joints', 1)`` -> ``links.crank.joints[1]``."""
    out = ""
    for p in parts:
        if isinstance(p, int) and not isinstance(p, bool):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


# ----------------------------------------------------------------------------------------------
# Field types with our messages (the pydantic type behind each gives the JSON Schema)
# ----------------------------------------------------------------------------------------------

def _number(v: Any) -> float:
    if not _is_number(v):
        raise _err(f"expected a number (got {_short(v)})")
    if not math.isfinite(v):
        raise _err(f"must be finite (got {_short(v)})")
    return float(v)


def _string(v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise _err(f"expected a non-empty string (got {_short(v)})")
    return v


def _boolean(v: Any) -> bool:
    if not isinstance(v, bool):
        raise _err(f"expected true or false (got {_short(v)})")
    return v


def _pair(v: Any) -> Any:
    if not isinstance(v, (list, tuple)) or len(v) != 2 or not all(_is_number(x) for x in v):
        raise _err(f"expected a list of 2 numbers (got {_short(v)})")
    return v


def _mapping(v: Any) -> Any:
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise _err(f"expected a mapping (got {_short(v)})")
    return v


def _named_mapping(what: str, allow_null_values: bool = False) -> Callable[[Any], Any]:
    """A mapping whose keys are names (of joints, links); null values become ``{}`` if allowed."""

    def check(v: Any) -> Any:
        if not isinstance(v, dict):
            raise _err(f"expected a mapping of {what} names (got {_short(v)})")
        for k in v:
            if not isinstance(k, str) or not _NAME_RE.match(k):
                raise _err(f"{what} name {_short(k)} is not a safe name "
                           f"(letters, digits, '_' and '-' only; quote it if YAML reads it as a number)")
        if allow_null_values:
            v = {k: ({} if x is None else x) for k, x in v.items()}
        return v

    return check


def _choice(*options: Any) -> Callable[[Any], Any]:
    """One of ``options`` (compared strictly: 1 is not true), with the nearest as a suggestion."""

    def check(v: Any) -> Any:
        for o in options:
            if type(v) is type(o) and v == o:
                return v
        listed = ", ".join(str(o) for o in options)
        if len(options) == 1:
            raise _err(f"must be {_short(options[0])} (got {_short(v)})")
        raise _err(f"must be one of {listed} (got {_short(v)})" + _suggest(v, options))

    return check


Num = Annotated[float, BeforeValidator(_number)]
PosNum = Annotated[float, Field(gt=0), BeforeValidator(_number)]
NonNegNum = Annotated[float, Field(ge=0), BeforeValidator(_number)]
Angle180 = Annotated[float, Field(ge=0, le=180), BeforeValidator(_number)]
Str = Annotated[str, BeforeValidator(_string)]
Bool = Annotated[bool, BeforeValidator(_boolean)]
Vec2 = Annotated[tuple[Num, Num], BeforeValidator(_pair)]
PosVec2 = Annotated[tuple[PosNum, PosNum], BeforeValidator(_pair)]
OpenMapping = Annotated[dict[str, Any], BeforeValidator(_mapping)]


def _region_schema(description: str) -> WithJsonSchema:
    return WithJsonSchema({"description": description})


class _Strict(BaseModel):
    """Base of the spec models: frozen, unknown keys refused with the valid ones and a suggestion."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if data is None:
            return {}
        if not isinstance(data, dict):
            raise _err(f"expected a mapping (got {_short(data)})")
        valid = [f.alias or n for n, f in cls.model_fields.items()]
        for k in data:
            if k not in valid:
                raise _err(f"unknown key {_short(k)} (valid: {', '.join(valid)})" + _suggest(k, valid))
        return data


def _exactly_one(model: BaseModel, kinds: tuple[str, ...]) -> str:
    given = [k for k in kinds if k in model.model_fields_set]
    if len(given) != 1:
        got = ", ".join(given) if given else "none"
        raise _err(f"give exactly one of {', '.join(kinds)} (got {got})")
    return given[0]


# ----------------------------------------------------------------------------------------------
# The spec file, as written (validated structure; its JSON Schema is the spec's schema)
# ----------------------------------------------------------------------------------------------

class RegionSpec(_Strict):
    """A tolerance region relative to the joint's nominal point, in machine axes: exactly one key."""

    box: Annotated[Any, _region_schema("[hx, hy] or {hx, hy, angle_deg}: the +-hx, +-hy rectangle")] = None
    circle: Annotated[Any, _region_schema("r or {r}")] = None
    ellipse: Annotated[Any, _region_schema("{a, b, angle_deg}")] = None
    polygon: Annotated[Any, _region_schema("[[x, y], ...]: simple, containing the nominal point")] = None
    points: Annotated[Any, _region_schema("[[x, y], ...]: a measured discrete set")] = None

    @model_validator(mode="after")
    def _one(self) -> "RegionSpec":
        _exactly_one(self, REGION_KINDS)
        return self

    def to_obj(self) -> dict[str, Any]:
        """The YAML value, as :func:`pipeline.regions.make_region` takes it."""
        kind = _exactly_one(self, REGION_KINDS)
        return {kind: getattr(self, kind)}


class FieldSpec(_Strict):
    """How regions scale with the joint's position on the bed: exactly one key (default uniform)."""

    uniform: Annotated[Any, _region_schema("{} or null: the same region everywhere")] = None
    linear: Annotated[Any, _region_schema("{gradient: [gx, gy], origin: [x, y]}: s = 1 + g.(p - origin)")] = None
    radial: Annotated[Any, _region_schema("{center: [x, y], rate}: s = 1 + rate |p - center|")] = None
    grid: Annotated[Any, _region_schema("{x: [...], y: [...], sx: [[...]], sy: [[...]]}: bilinear")] = None

    @model_validator(mode="before")
    @classmethod
    def _uniform_word(cls, data: Any) -> Any:
        return {"uniform": None} if data == "uniform" else data

    @model_validator(mode="after")
    def _one(self) -> "FieldSpec":
        _exactly_one(self, FIELD_KINDS)
        return self

    def to_obj(self) -> dict[str, Any]:
        """The YAML value, as :func:`pipeline.fields.make_field` takes it."""
        kind = _exactly_one(self, FIELD_KINDS)
        return {kind: getattr(self, kind)}


class ProcessSpec(_Strict):
    """The machine: bed size, default joint-placement region, optional field."""

    bed: PosVec2 = Field(description="build area [X, Y] in mm; origin at a bed corner")
    tolerance: RegionSpec = Field(description="the default joint-placement region")
    field: Optional[FieldSpec] = Field(None, description="non-homogeneous machine; default uniform")


_PIN_KEYS = ("pin_d", "radial_clearance", "axial_clearance", "cap_d", "cap_thickness")
_INSERT_KEYS = ("shaft_d", "bushing_od", "bushing_len")


class FabJoint(_Strict):
    """A joint's fabrication: print-in-place pin, or SDM insert. None = the process default."""

    kind: Annotated[Optional[Literal["pin", "insert"]], BeforeValidator(
        lambda v: v if v is None else _choice("pin", "insert")(v))] = Field(
        None, description="pin (print in place) | insert (SDM); default from the process")
    pin_d: Optional[PosNum] = None
    radial_clearance: Optional[NonNegNum] = Field(None, description="per side, mm")
    axial_clearance: Optional[NonNegNum] = Field(None, description="between stacked links, mm")
    cap_d: Optional[PosNum] = None
    cap_thickness: Optional[PosNum] = None
    shaft_d: Optional[PosNum] = None
    bushing_od: Optional[PosNum] = None
    bushing_len: Optional[PosNum] = None

    @model_validator(mode="after")
    def _consistent(self) -> "FabJoint":
        pins = [k for k in _PIN_KEYS if getattr(self, k) is not None]
        inserts = [k for k in _INSERT_KEYS if getattr(self, k) is not None]
        if self.kind == "insert" and pins:
            raise _err("only for kind 'pin' (kind is 'insert')", pins[0])
        if self.kind == "pin" and inserts:
            raise _err("only for kind 'insert' (kind is 'pin')", inserts[0])
        if self.kind is None and pins and inserts:
            raise _err(f"mixes pin keys ({', '.join(pins)}) and insert keys ({', '.join(inserts)}); "
                       "set kind")
        if self.shaft_d is not None and self.bushing_od is not None and self.bushing_od <= self.shaft_d:
            raise _err(f"must be > shaft_d {_num(self.shaft_d)} (got {_num(self.bushing_od)})",
                       "bushing_od")
        return self


class FabLink(_Strict):
    """Defaults for every link's template; ``params`` are checked later by the template."""

    template: Str = "bar"
    width: Optional[PosNum] = None
    thickness: Optional[PosNum] = None
    params: OpenMapping = Field(default_factory=dict, description="template parameters")


def _layers(v: Any) -> Any:
    if v == "auto":
        return v
    if not isinstance(v, dict):
        raise _err(f"expected 'auto' or a mapping link: layer (got {_short(v)})")
    for k, x in v.items():
        if not isinstance(x, int) or isinstance(x, bool):
            raise _err(f"expected an integer layer (got {_short(x)})", k)
        if x < 0:
            raise _err(f"must be >= 0 (got {x})", k)
    return v


class FabricationSpec(_Strict):
    """The ``fabrication:`` section (issue 4). Process checks are done by the fabrication module."""

    process: Annotated[Literal["fdm", "sla", "sls", "mjf", "sdm"],
                       BeforeValidator(_choice(*PROCESSES))] = "fdm"
    link: FabLink = Field(default_factory=FabLink)
    joint: FabJoint = Field(default_factory=FabJoint)
    layers: Annotated[Union[Literal["auto"], dict[str, Annotated[int, Field(ge=0)]]],
                      BeforeValidator(_layers)] = Field(
        "auto", description="'auto' or a layer number per link, stacked bottom first")


class JointEntry(_Strict):
    """A revolute joint: its own region (else the default) and fabrication override."""

    tolerance: Optional[RegionSpec] = Field(None, description="default: process.tolerance")
    joint: Optional[FabJoint] = Field(None, description="overrides fabrication.joint")


class LinkEntry(_Strict):
    """A rigid link: its joints and either a length (2 joints) or local joint coordinates."""

    joints: Annotated[list[Str], BeforeValidator(
        lambda v: v if isinstance(v, list) else _raise(
            f"expected a list of joint names (got {_short(v)})"))]
    length: Optional[PosNum] = Field(None, description="binary links: the joint distance")
    shape: Optional[Annotated[dict[str, Vec2], BeforeValidator(_mapping)]] = Field(
        None, description="{joint: [x, y]} local coordinates of every joint of the link")
    template: Optional[Str] = Field(None, description="overrides fabrication.link.template")
    params: Optional[OpenMapping] = Field(None, description="template parameters for this link")


class ConstraintsSpec(_Strict):
    """Practical constraints on the build pose (angles in degrees, lengths in mm)."""

    min_link_angle_deg: Angle180 = Field(0.0, description="0 folded .. 180 stretched")
    max_link_angle_deg: Angle180 = 180.0
    bed_margin: NonNegNum = Field(0.0, description="every joint at least this far inside the bed")
    min_joint_spacing: NonNegNum = Field(0.0, description="any two joints at least this far apart")
    layer_non_crossing: Bool = Field(True, description="links sharing a layer may not cross")

    @model_validator(mode="after")
    def _order(self) -> "ConstraintsSpec":
        if self.min_link_angle_deg > self.max_link_angle_deg:
            raise _err(f"must be <= max_link_angle_deg {_num(self.max_link_angle_deg)} "
                       f"(got {_num(self.min_link_angle_deg)})", "min_link_angle_deg")
        return self


class ObjectiveSpec(_Strict):
    """What to minimise: sum (paper eq. 6), max, or weighted sum of link variabilities."""

    kind: Annotated[Literal["sum", "max", "weighted"],
                    BeforeValidator(_choice("sum", "max", "weighted"))] = "sum"
    weights: Optional[Annotated[dict[str, PosNum], BeforeValidator(_mapping)]] = Field(
        None, description="only with kind weighted; a link without a weight weighs 1")

    @model_validator(mode="after")
    def _weights_need_weighted(self) -> "ObjectiveSpec":
        if self.weights is not None and self.kind != "weighted":
            raise _err(f"only with kind 'weighted' (kind is '{self.kind}')", "weights")
        return self


def _branch(v: Any) -> Any:
    if isinstance(v, str):
        return _choice("open", "crossed")(v)
    if not isinstance(v, dict):
        raise _err(f"expected 'open', 'crossed' or a mapping joint: +1|-1 (got {_short(v)})")
    for k, x in v.items():
        if not (isinstance(x, int) and not isinstance(x, bool) and x in (1, -1)):
            raise _err(f"must be +1 or -1 (got {_short(x)})", k)
    return v


class MotionSpec(_Strict):
    """The working motion: the input link's angle relative to ``relative_to`` about ``joint``."""

    input: Str = Field(description="the input link")
    range_deg: Optional[Vec2] = Field(None, description="[lo, hi] in degrees; default from kinematics")
    joint: Optional[Str] = Field(None, description="default: the joint input shares with relative_to")
    relative_to: Optional[Str] = Field(None, description="default: the ground link")

    @model_validator(mode="after")
    def _range(self) -> "MotionSpec":
        if self.range_deg is not None:
            lo, hi = self.range_deg
            if not lo < hi:
                raise _err(f"expected lo < hi (got [{_num(lo)}, {_num(hi)}])", "range_deg")
            if hi - lo > 360:
                raise _err(f"spans more than 360 degrees (got [{_num(lo)}, {_num(hi)}])", "range_deg")
        return self


class SpecFile(_Strict):
    """A planar mechanism of revolute joints and rigid links, and how to build it (units: mm)."""

    model_config = ConfigDict(title="Mechanism spec")

    name: Optional[Annotated[str, Field(pattern=NAME_PATTERN), BeforeValidator(_string)]] = Field(
        None, description="default: the file stem")
    units: Annotated[Literal["mm"], BeforeValidator(_choice("mm"))] = Field(
        description="millimetres, declared")
    process: ProcessSpec
    joints: Annotated[dict[str, Optional[JointEntry]], BeforeValidator(_named_mapping("joint", True))] = Field(
        json_schema_extra={"propertyNames": {"pattern": NAME_PATTERN}})
    links: Annotated[dict[str, LinkEntry], BeforeValidator(_named_mapping("link"))] = Field(
        json_schema_extra={"propertyNames": {"pattern": NAME_PATTERN}})
    ground: Optional[Str] = Field(None, description="default: the link named ground, else the first")
    constraints: ConstraintsSpec = Field(default_factory=ConstraintsSpec)
    objective: ObjectiveSpec = Field(default_factory=ObjectiveSpec)
    branch: Optional[Annotated[Union[Literal["open", "crossed"], dict[str, Literal[1, -1]]],
                               BeforeValidator(_branch)]] = Field(
        None, description="'open' | 'crossed' (four-bar) or {joint: +1 | -1} per closing joint")
    motion: Optional[MotionSpec] = None
    pose: Optional[Annotated[dict[str, Vec2], BeforeValidator(_mapping)]] = Field(
        None, description="a pose drawn by the designer: {joint: [x, y]} for every joint")
    fabrication: FabricationSpec = Field(default_factory=FabricationSpec)


# ----------------------------------------------------------------------------------------------
# The validated mechanism
# ----------------------------------------------------------------------------------------------

class LinkSpec(BaseModel):
    """A rigid link: ``joints`` in spec order, ``shape`` their local coordinates.

    A binary link of length L has ``shape == {j0: (0, 0), j1: (L, 0)}`` and ``length == L``; a link
    of three or more joints keeps the given coordinates and has ``length`` None. ``template`` and
    ``params`` are the per-link fabrication overrides (None when not given).
    """

    model_config = ConfigDict(frozen=True)

    name: str
    joints: tuple[str, ...]
    shape: dict[str, tuple[float, float]]
    length: Optional[float] = None
    template: Optional[str] = None
    params: Optional[dict[str, Any]] = None

    def pairs(self) -> list[tuple[str, str, float]]:
        """Every pair of joints (spec order) with its nominal distance."""
        out = []
        for a in range(len(self.joints)):
            for b in range(a + 1, len(self.joints)):
                ji, jj = self.joints[a], self.joints[b]
                out.append((ji, jj, _dist(self.shape[ji], self.shape[jj])))
        return out


class Objective(BaseModel):
    """``kind`` in sum | max | weighted; ``weights`` for every link (1 unless given)."""

    model_config = ConfigDict(frozen=True)

    kind: Literal["sum", "max", "weighted"]
    weights: dict[str, float]


class Motion(BaseModel):
    """The input link's angle about ``joint`` relative to link ``relative_to`` (resolved names)."""

    model_config = ConfigDict(frozen=True)

    input: str
    range_deg: Optional[tuple[float, float]]
    joint: str
    relative_to: str

    def __getitem__(self, key: str) -> Any:
        """Mapping-style access (``motion["input"]``), as docs/architecture.md writes the contract."""
        if key not in type(self).model_fields:
            raise KeyError(key)
        return getattr(self, key)


class Mechanism(BaseModel):
    """A validated mechanism spec (see docs/architecture.md). Built only by :func:`load_spec`.

    Besides the attributes of the contract: ``joint_fabrication`` holds each joint's
    ``joints.<j>.joint`` override as written (None if absent; use :meth:`joint_fab`), and ``raw``
    the parsed YAML mapping.
    """

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)

    name: str
    source: Path
    spec_hash: str
    bed: tuple[float, float]
    field: Any  # pipeline.fields.Field
    joint_names: list[str]
    regions: dict[str, Any]  # joint -> pipeline.regions.Region, at unit scale
    links: dict[str, LinkSpec]
    ground: str
    constraints: ConstraintsSpec
    objective: Objective
    branch: Optional[Union[Literal["open", "crossed"], dict[str, int]]]
    motion: Optional[Motion]
    fabrication: FabricationSpec
    drawn_pose: Optional[dict[str, tuple[float, float]]]
    joint_fabrication: dict[str, Optional[FabJoint]]  # per-joint overrides as written
    raw: dict[str, Any]

    def link_pairs(self, link: str) -> list[tuple[str, str, float]]:
        """All joint pairs ``(ji, jj, nominal distance)`` of ``link``."""
        return self.links[link].pairs()

    def joint_links(self, joint: str) -> list[str]:
        """The links (spec order) carrying ``joint``."""
        return [name for name, lk in self.links.items() if joint in lk.joints]

    def link_template(self, link: str) -> tuple[str, dict[str, Any]]:
        """``(template, params)`` for ``link``: ``fabrication.link`` with the link's overrides.

        params = {width, thickness (when given)} | fabrication.link.params | links.<link>.params.
        """
        fl = self.fabrication.link
        params: dict[str, Any] = {}
        if fl.width is not None:
            params["width"] = fl.width
        if fl.thickness is not None:
            params["thickness"] = fl.thickness
        params.update(fl.params)
        lk = self.links[link]
        params.update(lk.params or {})
        return (lk.template or fl.template), params

    def joint_fab(self, joint: str) -> FabJoint:
        """``fabrication.joint`` with ``joints.<joint>.joint`` laid over it, key by key.

        An override of another ``kind`` replaces the default entirely (pin and insert keys do
        not mix). Values still None are the process defaults, filled in by the fabrication module.
        """
        base = self.fabrication.joint
        over = self.joint_fabrication.get(joint)
        if over is None:
            return base
        if over.kind is not None and over.kind != base.kind:
            return over
        merged = base.model_dump()
        merged.update({k: getattr(over, k) for k in over.model_fields_set})
        return FabJoint.model_validate(merged)


# ----------------------------------------------------------------------------------------------
# YAML
# ----------------------------------------------------------------------------------------------

class _SpecLoader(yaml.SafeLoader):
    """SafeLoader that reads ``1e-3`` as a float (YAML 1.2); duplicates are found by :func:`_parse`."""


_SpecLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _check_duplicates(file: str, node: yaml.Node, path: tuple, seen: set[int]) -> None:
    """Refuse duplicate keys anywhere in the document, naming the mapping's field path."""
    if id(node) in seen:
        return
    seen.add(id(node))
    if isinstance(node, yaml.MappingNode):
        keys: dict[Any, yaml.Node] = {}
        for knode, vnode in node.value:
            key = knode.value if isinstance(knode, yaml.ScalarNode) else None
            if key is not None and key != "<<":
                if key in keys:
                    where = _fmt_path(path) or "top level"
                    m = knode.start_mark
                    raise SpecError(file, where, f"duplicate key '{key}' "
                                    f"(line {m.line + 1}, column {m.column + 1})")
                keys[key] = knode
            _check_duplicates(file, vnode, path + ((key,) if key is not None else ()), seen)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _check_duplicates(file, item, path + (i,), seen)


def _parse(file: str, text: str) -> Any:
    """Parse one YAML document; syntax errors name the line and column."""
    loader = _SpecLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_duplicates(file, node, (), set())
        return loader.construct_document(node)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        problem = e.problem or e.context or "invalid YAML"
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise SpecError(file, where, problem) from e
    except yaml.YAMLError as e:
        raise SpecError(file, "", f"invalid YAML: {str(e).splitlines()[0]}") from e
    finally:
        loader.dispose()


# ----------------------------------------------------------------------------------------------
# Pydantic errors -> one line
# ----------------------------------------------------------------------------------------------

def _pydantic_message(e: dict[str, Any]) -> tuple[str, str]:
    """``(field path, message)`` for one pydantic error."""
    loc = [p for p in e["loc"] if p != "[key]"]
    ctx = e.get("ctx") or {}
    typ, value = e["type"], e.get("input")
    if typ == "spec":
        return _fmt_path(loc + list(ctx.get("sub", ()))), ctx["msg"]
    path = _fmt_path(loc)
    if typ == "missing":
        return path, "required but missing"
    if typ in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<",
              "less_than_equal": "<="}[typ]
        limit = ctx.get({">": "gt", ">=": "ge", "<": "lt", "<=": "le"}[op])
        return path, f"must be {op} {_short(limit)} (got {_short(value)})"
    if typ == "string_pattern_mismatch":
        return path, (f"{_short(value)} is not a safe name (letters, digits, '_' and '-' only)")
    if typ in ("dict_type", "model_type", "model_attributes_type"):
        return path, f"expected a mapping (got {_short(value)})"
    if typ in ("list_type", "tuple_type"):
        return path, f"expected a list (got {_short(value)})"
    if typ == "extra_forbidden":
        return _fmt_path(loc[:-1]), f"unknown key {_short(loc[-1])}"
    return path, f"{e['msg']} (got {_short(value)})"


# ----------------------------------------------------------------------------------------------
# Meaning
# ----------------------------------------------------------------------------------------------

def _dist(p: Any, q: Any) -> float:
    return math.hypot(q[0] - p[0], q[1] - p[1])


def _split_sub(path: str, message: str) -> tuple[str, str]:
    """Join a RegionError's leading sub-path (``box[1]: ...``) onto ``path``."""
    m = re.match(r"^([A-Za-z_]\w*(?:\[\d+\])*(?:\.\w+(?:\[\d+\])*)*|\[\d+\](?:\[\d+\])*): (.*)$",
                 message, re.S)
    if not m:
        return path, message
    sub, rest = m.groups()
    return (path + sub if sub.startswith("[") else f"{path}.{sub}"), rest


class _Builder:
    """Turns a validated :class:`SpecFile` into a :class:`Mechanism`, raising on the first problem."""

    def __init__(self, file: str, source: Path, digest: str, raw: dict, spec: SpecFile):
        self.file, self.source, self.digest, self.raw, self.spec = file, source, digest, raw, spec

    def fail(self, path: str, message: str, cause: BaseException | None = None) -> None:
        err = SpecError(self.file, path, message)
        if cause is not None:
            raise err from cause
        raise err

    def region(self, path: str, spec: RegionSpec) -> Any:
        try:
            return make_region(spec.to_obj())
        except RegionError as e:
            self.fail(*_split_sub(path, e.message), cause=e)

    def name(self) -> str:
        if self.spec.name is not None:
            return self.spec.name
        stem = self.source.stem
        if not _NAME_RE.match(stem):
            self.fail("name", f"the file stem '{stem}' is not a safe name; give name:")
        return stem

    def known(self, path: str, what: str, value: str, options: list[str]) -> str:
        if value not in options:
            self.fail(path, _unknown(what, value, options))
        return value

    def links(self, joint_names: list[str]) -> dict[str, LinkSpec]:
        out: dict[str, LinkSpec] = {}
        for lname, entry in self.spec.links.items():
            base = f"links.{lname}"
            js = entry.joints
            if len(js) < 2:
                self.fail(f"{base}.joints", f"a link needs at least 2 joints (got {len(js)})")
            for i, j in enumerate(js):
                self.known(f"{base}.joints[{i}]", "joint", j, joint_names)
                if j in js[:i]:
                    self.fail(f"{base}.joints[{i}]", f"joint '{j}' listed twice")
            out[lname] = self.link_shape(base, lname, entry)
        return out

    def link_shape(self, base: str, lname: str, entry: LinkEntry) -> LinkSpec:
        js = tuple(entry.joints)
        shape = None
        if entry.shape is not None:
            for k in entry.shape:
                if k not in js:
                    self.fail(f"{base}.shape.{k}", f"not a joint of this link (joints: {', '.join(js)})")
            missing = [j for j in js if j not in entry.shape]
            if missing:
                self.fail(f"{base}.shape", f"missing joint{'s' if len(missing) > 1 else ''} "
                          f"{', '.join(missing)}")
            shape = {j: (float(entry.shape[j][0]), float(entry.shape[j][1])) for j in js}
            scale = max(max(abs(c) for c in p) for p in shape.values()) or 1.0
            for a in range(len(js)):
                for b in range(a):
                    if _dist(shape[js[a]], shape[js[b]]) <= 1e-12 * scale:
                        self.fail(f"{base}.shape.{js[a]}", f"coincides with {js[b]}")
        if len(js) > 2:
            if entry.length is not None:
                self.fail(f"{base}.length", f"only for a link of 2 joints (this one has {len(js)}); "
                          "give shape")
            if shape is None:
                self.fail(base, f"a link of {len(js)} joints needs shape: {{joint: [x, y]}}")
            return LinkSpec(name=lname, joints=js, shape=shape, template=entry.template,
                            params=entry.params)
        if entry.length is None and shape is None:
            self.fail(base, "give length (or shape)")
        length = entry.length
        if shape is not None:
            d = _dist(shape[js[0]], shape[js[1]])
            if length is not None and abs(d - length) > SHAPE_RTOL * max(d, length):
                self.fail(f"{base}.shape", f"shape disagrees with length: joints are {d:.12g} apart, "
                          f"length is {_num(length)}")
            length = d if length is None else length
        return LinkSpec(name=lname, joints=js, shape={js[0]: (0.0, 0.0), js[1]: (float(length), 0.0)},
                        length=float(length), template=entry.template, params=entry.params)

    def objective(self, links: dict[str, LinkSpec]) -> Objective:
        o = self.spec.objective
        weights = {name: 1.0 for name in links}
        for k, w in (o.weights or {}).items():
            self.known(f"objective.weights.{k}", "link", k, list(links))
            weights[k] = float(w)
        return Objective(kind=o.kind, weights=weights)

    def branch(self, joint_names: list[str]) -> Any:
        b = self.spec.branch
        if isinstance(b, dict):
            for k in b:
                self.known(f"branch.{k}", "joint", k, joint_names)
            return {k: int(v) for k, v in b.items()}
        return b

    def motion(self, links: dict[str, LinkSpec], ground: str) -> Optional[Motion]:
        m = self.spec.motion
        if m is None:
            return None
        names = list(links)
        self.known("motion.input", "link", m.input, names)
        ref = ground if m.relative_to is None else self.known(
            "motion.relative_to", "link", m.relative_to, names)
        if ref == m.input:
            what = "motion.relative_to" if m.relative_to is not None else "motion.input"
            self.fail(what, f"the input link '{m.input}' cannot turn relative to itself")
        shared = [j for j in links[m.input].joints if j in links[ref].joints]
        if m.joint is not None:
            self.known("motion.joint", "joint", m.joint, list(self.spec.joints))
            if m.joint not in shared:
                self.fail("motion.joint", f"'{m.joint}' does not join links '{m.input}' and '{ref}'")
            joint = m.joint
        elif len(shared) == 1:
            joint = shared[0]
        else:
            self.fail("motion", f"links '{m.input}' and '{ref}' share "
                      f"{'no joint' if not shared else 'joints ' + ', '.join(shared)}; "
                      "name the pivot with joint (and relative_to)")
        rng = None if m.range_deg is None else (float(m.range_deg[0]), float(m.range_deg[1]))
        return Motion(input=m.input, range_deg=rng, joint=joint, relative_to=ref)

    def pose(self, joint_names: list[str], links: dict[str, LinkSpec]) -> Any:
        p = self.spec.pose
        if p is None:
            return None
        for k in p:
            self.known(f"pose.{k}", "joint", k, joint_names)
        missing = [j for j in joint_names if j not in p]
        if missing:
            self.fail("pose", f"missing joint{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                      "(a drawn pose gives every joint)")
        pose = {j: (float(p[j][0]), float(p[j][1])) for j in joint_names}
        for lname, lk in links.items():
            for ji, jj, nominal in lk.pairs():
                d = _dist(pose[ji], pose[jj])
                if abs(d - nominal) > POSE_RTOL * nominal:
                    self.fail(f"pose.{jj}", f"{ji}-{jj} is {d:.6g} apart, link {lname} needs "
                              f"{nominal:.6g} (tolerance {POSE_RTOL:g} relative)")
        return pose

    def fabrication(self, links: dict[str, LinkSpec]) -> FabricationSpec:
        fab = self.spec.fabrication
        if isinstance(fab.layers, dict):
            for k in fab.layers:
                self.known(f"fabrication.layers.{k}", "link", k, list(links))
            missing = [k for k in links if k not in fab.layers]
            if missing:
                self.fail("fabrication.layers", f"no layer for {', '.join(missing)} "
                          "(give every link a layer, or write 'auto')")
        return fab

    def field(self, bed: tuple[float, float]) -> Any:
        obj = None if self.spec.process.field is None else self.spec.process.field.to_obj()
        try:
            fld = make_field(obj)
            smin = float(np.min(fld.min_scale(bed)))
        except RegionError as e:
            self.fail(*_split_sub("process.field", e.message), cause=e)
        if not smin > 0:
            self.fail("process.field", f"scale reaches {smin:.6g} <= 0 on the bed")
        return fld

    def bed_fits(self, bed: tuple[float, float], links: dict[str, LinkSpec]) -> None:
        margin = self.spec.constraints.bed_margin
        ix, iy = bed[0] - 2 * margin, bed[1] - 2 * margin
        if ix <= 0 or iy <= 0:
            self.fail("process.bed", f"[{_num(bed[0])}, {_num(bed[1])}] leaves no room inside "
                      f"bed_margin {_num(margin)}")
        diag = math.hypot(ix, iy)
        longest, where = 0.0, ""
        for lname, lk in links.items():
            for ji, jj, d in lk.pairs():
                if d > longest:
                    longest, where = d, f"link {lname} ({ji}-{jj})"
        if longest > diag:
            self.fail("process.bed", f"[{_num(bed[0])}, {_num(bed[1])}] cannot hold {where}: "
                      f"{longest:.6g} mm is longer than the diagonal {diag:.6g} mm inside "
                      f"bed_margin {_num(margin)}")

    def build(self) -> Mechanism:
        s = self.spec
        name = self.name()
        bed = (float(s.process.bed[0]), float(s.process.bed[1]))
        if not s.joints:
            self.fail("joints", "no joints")
        if not s.links:
            self.fail("links", "no links")
        default = self.region("process.tolerance", s.process.tolerance)
        joint_names = list(s.joints)
        regions = {}
        entries = {j: (e if e is not None else JointEntry()) for j, e in s.joints.items()}
        for j, entry in entries.items():
            regions[j] = default if entry.tolerance is None else self.region(
                f"joints.{j}.tolerance", entry.tolerance)
        links = self.links(joint_names)
        for j in joint_names:
            if not any(j in lk.joints for lk in links.values()):
                self.fail(f"joints.{j}", "on no link")
        if s.ground is not None:
            ground = self.known("ground", "link", s.ground, list(links))
        else:
            ground = "ground" if "ground" in links else next(iter(links))
        objective = self.objective(links)
        branch = self.branch(joint_names)
        motion = self.motion(links, ground)
        pose = self.pose(joint_names, links)
        fab = self.fabrication(links)
        fld = self.field(bed)
        self.bed_fits(bed, links)
        return Mechanism(
            name=name, source=self.source, spec_hash=self.digest, bed=bed, field=fld,
            joint_names=joint_names, regions=regions, links=links, ground=ground,
            constraints=s.constraints, objective=objective, branch=branch, motion=motion,
            fabrication=fab, drawn_pose=pose,
            joint_fabrication={j: e.joint for j, e in entries.items()}, raw=self.raw)


# ----------------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------------

def load_spec(path: str | Path) -> Mechanism:
    """Read, validate and build the mechanism spec at ``path``.

    Raises :class:`pipeline.errors.SpecError` whose ``str`` is one line,
    ``"<path as given>: <field path>: <problem>"`` (``line L, column C`` for YAML syntax errors).
    """
    source = Path(path)
    file = str(path)
    try:
        data = source.read_bytes()
    except OSError as e:
        raise SpecError(file, "", f"cannot read: {e.strerror or e}") from e
    digest = hashlib.sha256(data).hexdigest()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SpecError(file, "", f"not UTF-8 text (byte {e.start})") from e
    return load_spec_data(_parse(file, text), source, file=file, digest=digest)


def load_spec_data(raw: Any, source: str | Path, *, file: str | None = None,
                   digest: str | None = None) -> Mechanism:
    """Validate and build a mechanism from spec data already read (a sweep's variants).

    ``source`` is the path the data stands for (its stem names a mechanism without ``name``), ``file``
    what error messages start with (default ``source``), ``digest`` the spec hash (default: sha256 of the
    data's canonical JSON). Raises :class:`pipeline.errors.SpecError` exactly as :func:`load_spec`.
    """
    file = str(source) if file is None else file
    if digest is None:
        canon = json.dumps(raw, sort_keys=True, separators=(",", ":"), default=str)
        digest = hashlib.sha256(canon.encode()).hexdigest()
    if raw is None:
        raise SpecError(file, "", "empty spec (expected a mapping with units, process, joints, links)")
    if not isinstance(raw, dict):
        raise SpecError(file, "", f"the top level must be a mapping (got {_short(raw)})")
    try:
        spec = SpecFile.model_validate(raw)
    except ValidationError as e:
        where, message = _pydantic_message(e.errors()[0])
        raise SpecError(file, where, message) from e
    return _Builder(file, Path(source), digest, raw, spec).build()


def mechanism_json_schema() -> dict[str, Any]:
    """The spec's JSON Schema (draft 2020-12), for ``pipeline schema`` and editor completion.

    It describes the structure; the meaning (names that must exist, link geometry, region and
    field details, the bed) is checked by :func:`load_spec`.
    """
    schema = SpecFile.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema}
