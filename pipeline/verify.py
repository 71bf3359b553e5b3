"""What ``pipeline check DIR`` verifies beyond the clearance proofs of the plan (numpy, trimesh,
manifold3d; the STEP is re-read in :mod:`pipeline.cad.step_check`).

* **Inputs** (:func:`read_output`): ``manifest.json``, ``pose.json``, ``plan.json`` and the output's own
  ``spec.yaml`` (never the spec path recorded at build time) are read strictly; a missing or
  unreadable one, or a field of the wrong kind, is a :class:`~pipeline.errors.PipelineError` naming the
  file and the field (exit 2).
* **Manifest**: every listed file exists with its sha256 and size; every deliverable (STEP, STL, every
  part's STL, 3MF, GLB, plan, pose, spec) is listed; the manifest's parts are the plan's; the spec's
  hash is the one the build recorded.
* **Pose against the spec**: the pose's joints are the spec's; every link is recomputed from them
  (a rigid fit of its local shape onto its joints, residual within ``length_tol``: every distance
  between two of its joints is its designed one); the plan's joints are the pose's; the constraints
  and the objective are re-evaluated at the pose (:func:`pipeline.optimizer.evaluate_pose`) and the
  constraints hold; when the build used only bundled templates, the plan is re-derived from the spec,
  the pose and the layers and must equal ``plan.json``.
* **STEP against the plan**: one solid per part with the part's name, its exact volume (B-rep) within
  ``tol * area`` of the plan's prisms, its bounding box within ``tol``, and every pair of solids in
  the pose: no common volume, minimum distance (BRepExtrema) at least the designed gap.
* **Meshes against the plan** (``<name>.stl``, ``parts/*.stl``, ``<name>.3mf``, ``<name>.glb``, read
  generically: every object, volume or node as the file gives it): readable, watertight (manifold3d,
  vertices merged), and, per named part and in total, volume within ``chord_error * area`` of the
  plan's and bounds within ``chord_error`` (the meshes are inscribed within the chord error of the
  exact surface; float32 rounding is added as ``1e-6 mm`` per unit of scale).

Every check that ran is listed in ``checks.json`` (``verified``) and in the text with the files it
read; any failure makes the verdict ``fail`` (exit 1) and names the file.
"""
from __future__ import annotations

import json
import math
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence
from xml.etree import ElementTree

import numpy as np

from .errors import CheckError, PipelineError

__all__ = ["LENGTH_TOL", "Output", "read_output", "part_meshes", "read_meshes", "verify_output",
           "write_result", "summary_lines", "RunResult", "run_checks"]

LENGTH_TOL = 1e-6
"""Default tolerance (mm) of exact comparisons (rounding only): link lengths, plan and STEP geometry."""

MESH_READ_LIMIT = 1 << 30
"""Largest uncompressed 3MF part read (bytes): a bigger one is refused, not unpacked."""

_HEX64 = re.compile(r"[0-9a-f]{64}")


# ======================================================================================= inputs
@dataclass
class Output:
    """A built output directory, its inputs read and validated."""

    dir: Path
    manifest: dict
    pose: dict
    plan: dict
    mech: Any
    asm: Any

    @property
    def name(self) -> str:
        return self.manifest["name"]


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise PipelineError(f"{path}: missing (cannot check without it)", str(path))
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise PipelineError(f"{path}: cannot read ({type(e).__name__}: {e})", str(path)) from e
    except ValueError as e:
        raise PipelineError(f"{path}: not valid JSON ({e})", str(path)) from e
    if not isinstance(obj, dict):
        raise PipelineError(f"{path}: must hold a JSON object, not {type(obj).__name__}", str(path))
    return obj


def _need(obj: Any, file: Path, field: str, kind: type | tuple, what: str) -> Any:
    cur = obj
    for key in field.split("."):
        if not isinstance(cur, dict) or key not in cur:
            raise PipelineError(f"{file}: {field}: missing", field)
        cur = cur[key]
    if not isinstance(cur, kind) or isinstance(cur, bool):
        raise PipelineError(f"{file}: {field}: must be {what} (got {type(cur).__name__})", field)
    return cur


def _point(v: Any, file: Path, field: str) -> tuple[float, float]:
    if (not isinstance(v, list) or len(v) != 2
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
        raise PipelineError(f"{file}: {field}: must be [x, y] (two finite numbers)", field)
    return float(v[0]), float(v[1])


def read_output(out_dir: str | Path) -> Output:
    """Read and validate the inputs of ``pipeline check`` (raises PipelineError, exit 2)."""
    from .parts import Assembly
    from .spec import load_spec

    d = Path(out_dir)
    if not d.is_dir():
        raise PipelineError(f"{d}: not a directory", str(d))
    mp, pp, lp, sp = d / "manifest.json", d / "pose.json", d / "plan.json", d / "spec.yaml"
    man = _read_json(mp)
    _need(man, mp, "name", str, "a string")
    files = _need(man, mp, "files", dict, "an object of file -> {sha256, bytes}")
    for rel, ent in files.items():
        if Path(rel).is_absolute() or ".." in Path(rel).parts or not rel:
            raise PipelineError(f"{mp}: files.{rel}: not a path inside the output", rel)
        if not isinstance(ent, dict):
            raise PipelineError(f"{mp}: files.{rel}: must be an object {{sha256, bytes}}", rel)
        if not isinstance(ent.get("sha256"), str) or not _HEX64.fullmatch(ent["sha256"]):
            raise PipelineError(f"{mp}: files.{rel}.sha256: must be 64 lowercase hex digits", rel)
        if not isinstance(ent.get("bytes"), int) or isinstance(ent.get("bytes"), bool):
            raise PipelineError(f"{mp}: files.{rel}.bytes: must be an integer", rel)
    parts = _need(man, mp, "parts", list, "a list of part names")
    if not all(isinstance(p, str) for p in parts):
        raise PipelineError(f"{mp}: parts: must be a list of part names", parts)
    _need(man, mp, "spec_hash", str, "a sha256")
    pose = _read_json(pp)
    joints = _need(pose, pp, "joints", dict, "an object of joint -> [x, y]")
    for j, v in joints.items():
        _point(v, pp, f"joints.{j}")
    plan = _read_json(lp)
    _plan_types(plan, lp)
    try:
        asm = Assembly.from_json(plan)
    except KeyError as e:
        raise PipelineError(f"{lp}: {e.args[0]}: missing (not a plan written by pipeline build)", str(lp)) from e
    except (TypeError, ValueError, AttributeError, IndexError) as e:
        raise PipelineError(f"{lp}: not a valid plan ({type(e).__name__}: {e})"[:300], str(lp)) from e
    if not (isinstance(asm.chord_error, (int, float)) and asm.chord_error > 0):
        raise PipelineError(f"{lp}: chord_error: must be a number > 0", asm.chord_error)
    if not sp.is_file():
        raise PipelineError(f"{sp}: missing (the output's copy of its spec)", str(sp))
    return Output(d, man, pose, plan, load_spec(sp), asm)


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _plan_types(plan: dict, lp: Path) -> None:
    """The numbers of ``plan.json`` are finite numbers where the checks compute with them."""
    def need(ok: bool, field: str, what: str) -> None:
        if not ok:
            raise PipelineError(f"{lp}: {field}: must be {what}", field)

    def pt(v, field):
        need(isinstance(v, list) and len(v) == 2 and all(map(_num, v)), field, "[x, y] (two finite numbers)")

    for k in ("chord_error", "clearance", "axial_gap"):
        need(_num(plan.get(k, 0.0)), k, "a finite number")
    for k in ("parts", "clearance_pairs", "contacts"):
        need(isinstance(plan.get(k), list), k, "a list")
    for k in ("joints", "layers", "layer_z"):
        need(isinstance(plan.get(k), dict), k, "an object")
    for j, v in plan["joints"].items():
        pt(v, f"joints.{j}")
    for i, p in enumerate(plan["parts"]):
        need(isinstance(p, dict) and isinstance(p.get("name"), str) and isinstance(p.get("prisms"), list)
             and p["prisms"], f"parts[{i}]", "a part {name, prisms: [...]}")
        for k, q in enumerate(p["prisms"]):
            f = f"parts[{i}].prisms[{k}]"
            need(isinstance(q, dict) and _num(q.get("z0")) and _num(q.get("z1")), f, "a prism {z0, z1, ...}")
            prof = q.get("profile") or {}
            if "disc" in prof:
                d = prof["disc"]
                need(isinstance(d, dict) and _num(d.get("r")), f"{f}.profile.disc", "{center, r}")
                pt(d.get("center"), f"{f}.profile.disc.center")
            else:
                h = prof.get("hull")
                need(isinstance(h, dict) and isinstance(h.get("radii"), list) and all(map(_num, h["radii"]))
                     and isinstance(h.get("centers"), list), f"{f}.profile", "{disc: ...} or {hull: {centers, radii}}")
                for n, c in enumerate(h["centers"]):
                    pt(c, f"{f}.profile.hull.centers[{n}]")
            need(isinstance(q.get("holes"), list), f"{f}.holes", "a list")
            for n, h in enumerate(q["holes"]):
                need(isinstance(h, dict) and _num(h.get("r")), f"{f}.holes[{n}]", "{center, r}")
                pt(h.get("center"), f"{f}.holes[{n}].center")
    for i, c in enumerate(plan["clearance_pairs"]):
        f = f"clearance_pairs[{i}]"
        need(isinstance(c, dict) and all(_num(c.get(k)) for k in ("pin_r", "bore_r", "radial"))
             and (c.get("axial") is None or _num(c["axial"])), f, "{a, b, pin_r, bore_r, radial, axial, ...}")
        pt(c.get("center"), f"{f}.center")
    for k, v in plan["layer_z"].items():
        pt(v, f"layer_z.{k}")


# ======================================================================================= meshes
@dataclass
class Mesh:
    """A named triangle mesh in bed coordinates (mm); ``name`` None when the file names no part."""

    name: str | None
    vertices: np.ndarray
    faces: np.ndarray


def _stl(path: Path) -> list[Mesh]:
    import trimesh

    m = trimesh.load_mesh(str(path), file_type="stl", process=False)
    return [Mesh(None, np.asarray(m.vertices, float), np.asarray(m.faces, np.int64))]


def _glb(path: Path) -> list[Mesh]:
    """Every node's geometry placed by the scene graph, from glTF's metres, Y up to mm, Z up."""
    import trimesh

    scene = trimesh.load(str(path), file_type="glb", force="scene", process=False)
    to_bed = np.array([[1000.0, 0, 0], [0, 0, -1000.0], [0, 1000.0, 0]])
    out = []
    for node in scene.graph.nodes_geometry:
        T, geom = scene.graph[node]
        g = scene.geometry[geom]
        v = np.asarray(g.vertices, float) @ T[:3, :3].T + T[:3, 3]
        out.append(Mesh(str(node), v @ to_bed.T, np.asarray(g.faces, np.int64)))
    return out


def _attr(el, local: str):
    for k, v in el.attrib.items():
        if k == local or k.endswith("}" + local):
            return v
    return None


def _tag(el) -> str:
    return el.tag.rsplit("}", 1)[-1]


def _matrix(s: str | None) -> np.ndarray:
    T = np.eye(4)
    if s:
        m = [float(x) for x in s.split()]
        if len(m) != 12:
            raise ValueError(f"transform must have 12 numbers, got {len(m)}")
        T[:3, :3] = np.array(m[:9]).reshape(3, 3).T  # 3MF: row vectors, v' = v M
        T[:3, 3] = m[9:]
    return T


_UNITS = {"micron": 1e-3, "millimeter": 1.0, "centimeter": 10.0, "inch": 25.4, "foot": 304.8, "meter": 1000.0}


def _3mf(path: Path) -> list[Mesh]:
    """Every build item of a 3MF package, components and transforms applied, in mm; an object split
    into its named volumes when ``Metadata/Slic3r_PE_model.config`` gives triangle ranges."""
    with zipfile.ZipFile(path) as z:
        if sum(i.file_size for i in z.infolist()) > MESH_READ_LIMIT:
            raise ValueError("uncompressed size above the read limit")
        names = set(z.namelist())
        models: dict[str, Any] = {}

        def model(part: str):
            part = part.lstrip("/")
            if part not in models:
                models[part] = ElementTree.fromstring(z.read(part))
            return models[part]

        root_part = "3D/3dmodel.model"
        if "_rels/.rels" in names:
            for rel in ElementTree.fromstring(z.read("_rels/.rels")):
                if (_attr(rel, "Type") or "").endswith("/3dmodel"):
                    root_part = (_attr(rel, "Target") or root_part).lstrip("/")
        volumes: dict[str, list] = {}
        if "Metadata/Slic3r_PE_model.config" in names:
            cfg = ElementTree.fromstring(z.read("Metadata/Slic3r_PE_model.config"))
            for ob in cfg.iter("object"):
                vs = []
                for vol in ob.iter("volume"):
                    nm = next((m.get("value") for m in vol.iter("metadata") if m.get("key") == "name"), None)
                    vs.append((int(vol.get("firstid")), int(vol.get("lastid")), nm))
                volumes[ob.get("id")] = vs
        root = model(root_part)
        scale = _UNITS.get(root.get("unit", "millimeter"))
        if scale is None:
            raise ValueError(f"unknown unit {root.get('unit')!r}")

        def objects(part: str) -> dict:
            return {o.get("id"): o for o in model(part).iter() if _tag(o) == "object"}

        out: list[Mesh] = []

        def emit(part: str, oid: str, T: np.ndarray, top_id: str | None, depth: int = 0):
            if depth > 16:
                raise ValueError("components nested too deep")
            ob = objects(part).get(oid)
            if ob is None:
                raise ValueError(f"object {oid} not found in {part}")
            for child in ob:
                if _tag(child) == "mesh":
                    vx = [el for el in child.iter() if _tag(el) == "vertex"]
                    tr = [el for el in child.iter() if _tag(el) == "triangle"]
                    v = np.array([[float(e.get("x")), float(e.get("y")), float(e.get("z"))] for e in vx]).reshape(-1, 3)
                    f = np.array([[int(e.get("v1")), int(e.get("v2")), int(e.get("v3"))] for e in tr],
                                 np.int64).reshape(-1, 3)
                    v = (v @ T[:3, :3].T + T[:3, 3]) * scale
                    vols = volumes.get(top_id or oid) if part == root_part else None
                    if vols:
                        for a, b, nm in vols:
                            out.append(Mesh(nm, v, f[a:b + 1]))
                    else:
                        out.append(Mesh(ob.get("name"), v, f))
                elif _tag(child) == "components":
                    for c in child:
                        cp = _attr(c, "path") or part
                        emit(cp.lstrip("/"), c.get("objectid"), T @ _matrix(c.get("transform")), top_id,
                             depth + 1)

        for item in (el for el in root.iter() if _tag(el) == "item"):
            emit(root_part, item.get("objectid"), _matrix(item.get("transform")), item.get("objectid"))
        return out


READERS = {".stl": _stl, ".glb": _glb, ".3mf": _3mf}
"""File suffix -> reader ``(path) -> [Mesh]`` (bed coordinates, mm)."""


def read_meshes(path: Path, label: str | None = None) -> list[Mesh]:
    """The meshes of a deliverable; raises CheckError naming the file (``label``, default its name)
    when it is missing or cannot be read."""
    label = label or path.name
    if not path.is_file():
        raise CheckError(f"{label}: missing", str(path))
    try:
        got = READERS[path.suffix.lower()](path)
    except Exception as e:  # noqa: BLE001 - readers of hostile files raise every kind of error
        raise CheckError(f"{label}: unreadable as {path.suffix[1:].upper()} ({type(e).__name__}: {e})"[:300],
                         str(path)) from e
    if not got or any(len(m.faces) == 0 or not np.all(np.isfinite(m.vertices)) for m in got):
        raise CheckError(f"{label}: holds no mesh, an empty one or non-finite vertices", str(path))
    for m in got:
        if m.faces.min() < 0 or m.faces.max() >= len(m.vertices):
            raise CheckError(f"{label}: a triangle refers to a vertex that does not exist", str(path))
    return got


def _measure(m: Mesh, label: str) -> tuple[float, float, np.ndarray]:
    """(volume, area, bbox (6,)) of a mesh, vertices merged; CheckError unless watertight (manifold3d)."""
    from .cad.mesh import merge_vertices, to_manifold

    used = np.unique(m.faces)
    scale = max(1.0, float(np.abs(m.vertices[used]).max()))
    v, f = merge_vertices(m.vertices, m.faces, 1e-9 * scale)
    man = to_manifold(v, f, label)
    keep = np.unique(f)
    return float(man.volume()), float(man.surface_area()), np.concatenate([v[keep].min(0), v[keep].max(0)])


def part_meshes(out: Output) -> tuple[dict | None, str]:
    """Meshes of ``parts/<part>.stl`` for the mesh clearance check, or None and why not."""
    meshes = {}
    for p in out.asm.parts:
        try:
            m = read_meshes(out.dir / "parts" / f"{p.name}.stl", f"parts/{p.name}.stl")[0]
        except CheckError as e:
            return None, str(e)
        meshes[p.name] = (m.vertices, m.faces)
    return meshes, "parts/*.stl"


# ======================================================================================= plan side
def _plan_part(p) -> tuple[float, np.ndarray]:
    """(exact volume, bbox (6,)) of a plan part."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for q in p.prisms:
        x0, y0, x1, y1 = q.profile.bbox()
        lo = np.minimum(lo, [x0, y0, q.z0])
        hi = np.maximum(hi, [x1, y1, q.z1])
    return p.volume(), np.concatenate([lo, hi])


# ======================================================================================= checks
class _Check:
    """One verification: what it read, what it did, what failed."""

    def __init__(self, name: str, on: Sequence[str], what: str):
        self.name, self.on, self.what = name, list(on), what
        self.failures: list[str] = []
        self.notes: list[str] = []
        self.detail: dict = {}

    def fail(self, msg: str) -> None:
        self.failures.append(msg)

    def to_json(self) -> dict:
        return {"on": self.on, "what": self.what, "ok": not self.failures, "failures": self.failures,
                **({"notes": self.notes} if self.notes else {}), **self.detail}


def _manifest_check(out: Output, c: _Check) -> None:
    """Hashes and sizes of every listed file; every deliverable listed."""
    from .export.files import sha256

    d, files = out.dir, out.manifest["files"]
    for rel, ent in sorted(files.items()):
        f = d / rel
        if not f.is_file():
            c.fail(f"{rel}: missing (listed in manifest.json)")
        elif f.stat().st_size != ent["bytes"] or sha256(f) != ent["sha256"]:
            c.fail(f"{rel}: changed since the build (sha256 differs from manifest.json)")
    n = out.name
    need = [f"{n}.step", f"{n}.stl", f"{n}.3mf", f"{n}.glb", "plan.json", "pose.json", "spec.yaml"]
    need += [f"parts/{p.name}.stl" for p in out.asm.parts]
    for rel in need:
        if rel not in files:
            c.fail(f"{rel}: not listed in manifest.json" + ("" if (d / rel).is_file() else " (and missing)"))
    if list(out.manifest["parts"]) != [p.name for p in out.asm.parts]:
        c.fail(f"manifest.json: parts {out.manifest['parts']} are not plan.json's "
               f"{[p.name for p in out.asm.parts]}")
    if out.manifest["spec_hash"] != out.mech.spec_hash or out.pose.get("spec_hash", out.mech.spec_hash) != out.mech.spec_hash:
        c.fail("spec.yaml: its sha256 is not the spec hash recorded in manifest.json/pose.json")
    from .export.manifest import listed

    # what a build would hash (manifest.listed: not the unhashed run-time files, temporary or hidden ones)
    extra = sorted(r for r in (p.relative_to(d).as_posix() for p in listed(d)) if r not in files)
    if extra:
        c.notes.append("not listed (not checked): " + ", ".join(extra))
    c.detail["files_checked"] = len(files)


def _pose_positions(out) -> dict:
    """pose.json's joints and, with prismatic joints, each rail's axis re-derived from the pose's bed
    rotation (the build's :func:`pipeline.build.rail_positions`; pose.json's own ``axis_bed`` is not
    trusted)."""
    from .build import rail_positions

    joints = {j: tuple(v) for j, v in out.pose["joints"].items()}
    return rail_positions(out.mech, joints, json.loads(json.dumps(out.pose)))


def _pose_check(out: Output, c: _Check, tol: float) -> None:
    from .kinematics import Linkage
    from .accuracy import objective_clearances
    from .optimizer import evaluate_pose, problem_for
    from .parts import rigid_fit

    mech, pp = out.mech, out.dir / "pose.json"
    joints = {j: np.array(_point(v, pp, f"joints.{j}")) for j, v in out.pose["joints"].items()}
    want = list(mech.joint_names)
    for j in want:
        if j not in joints:
            c.fail(f"pose.json: joints.{j}: missing (the spec has joints {', '.join(want)})")
    for j in joints:
        if j not in want:
            c.fail(f"pose.json: joints.{j}: not a joint of spec.yaml")
    if c.failures:
        return
    worst = 0.0
    for name, ln in mech.links.items():
        js = list(ln.joints)
        loc = np.array([ln.shape[j] for j in js], float)
        bed = np.array([joints[j] for j in js])
        R, t = rigid_fit(loc, bed)
        res = np.linalg.norm(loc @ R.T + t - bed, axis=1)
        iu = np.triu_indices(len(js), 1)
        dl = np.abs(np.linalg.norm(bed[iu[1]] - bed[iu[0]], axis=1) - np.linalg.norm(loc[iu[1]] - loc[iu[0]], axis=1))
        worst = max(worst, float(dl.max()) if len(dl) else 0.0)
        if res.max() > tol:
            k = int(np.argmax(res))
            c.fail(f"pose.json: links.{name}: joint {js[k]} is {res[k]:.6g} mm from where the spec's link "
                   f"puts it (lengths {', '.join(f'{js[a]}{js[b]} {np.linalg.norm(bed[b] - bed[a]):.6f}' for a in range(len(js)) for b in range(a + 1, len(js)))} mm)")
    c.detail["max_length_error_mm"] = worst
    for j, p in out.asm.joints.items():
        if j not in joints or np.hypot(*(np.asarray(p, float) - joints[j])) > tol:
            c.fail(f"plan.json: joints.{j}: not the pose's joint {j}")
    margin = out.pose.get("bed_margin_mm")
    margin = float(margin) if isinstance(margin, (int, float)) and not isinstance(margin, bool) else None
    P = problem_for(mech, Linkage.from_mechanism(mech), objective_clearances(mech), margin=margin)
    psi = (out.pose.get("pose") or {}).get("psi_deg")
    ev = evaluate_pose(P, {j: tuple(v) for j, v in joints.items()},
                       math.radians(float(psi)) if mech.prismatic and isinstance(psi, (int, float)) else None)
    for k, v in ev["constraints"].items():
        if not v["satisfied"]:
            c.fail(f"pose.json: constraint {k}: {v['value']:.6g} {v['sense']} {v['limit']:.6g} violated at the pose")
    c.detail["constraints"] = {k: {"value": v["value"], "limit": v["limit"], "satisfied": v["satisfied"]}
                               for k, v in ev["constraints"].items()}
    claimed = (out.pose.get("objective") or {}).get("value") if isinstance(out.pose.get("objective"), dict) else None
    c.detail["objective"] = ev["objective"]
    if not isinstance(claimed, (int, float)) or abs(claimed - ev["objective"]) > 1e-9 * max(1.0, abs(ev["objective"])):
        c.fail(f"pose.json: objective.value: {claimed!r} is not the objective at the pose ({ev['objective']:.9g} mm)")
    _accuracy_check(out, c, {j: tuple(v) for j, v in joints.items()})


def _accuracy_check(out: Output, c: _Check, positions: dict) -> None:
    """pose.json's ``accuracy`` re-derived from the spec and the pose (the same samples and seed)."""
    from .accuracy import accuracy_section

    got, want = out.pose.get("accuracy"), out.mech.accuracy
    if want is None:
        if got is not None:
            c.fail("pose.json: accuracy: present, but spec.yaml names no output point")
        return
    if not isinstance(got, dict):
        c.fail("pose.json: accuracy: missing (spec.yaml names an output point)")
        return
    mc = got.get("monte_carlo") if isinstance(got.get("monte_carlo"), dict) else {}
    n, seed = mc.get("samples", 0), mc.get("seed", 0)
    if not (isinstance(n, int) and isinstance(seed, int) and 0 <= n <= 10_000_000 and seed >= 0):
        c.fail(f"pose.json: accuracy.monte_carlo: samples {n!r}, seed {seed!r} are not a count and a seed")
        return
    ref = accuracy_section(out.mech, positions, samples=n, seed=seed)
    diff = _json_diff(ref, got, 2e-6, "accuracy")  # the figures are written to 1e-6 mm
    if diff:
        c.fail(f"pose.json: {diff}")


def _replan_check(out: Output, c: _Check, tol: float) -> None:
    """plan.json re-derived from spec.yaml, the pose and the layers (bundled templates only)."""
    from .fabrication import resolve
    from .parts import plan_parts
    from .supports import add_supports

    tpl = out.pose.get("templates") or []
    if tpl:
        c.notes.append(f"not re-derived: the build used templates from {', '.join(map(str, tpl))}")
        c.what += " (skipped)"
        return
    layers = out.pose.get("layers") or out.manifest.get("layers")
    if not isinstance(layers, dict):
        c.fail("pose.json: layers: missing, cannot re-derive the plan")
        return
    try:
        fab = resolve(out.mech)
        again = plan_parts(out.mech, _pose_positions(out), layers, fab)
        again = add_supports(again, fab.process)  # the build's supports step
    except (PipelineError, KeyError, ValueError, TypeError) as e:
        c.fail(f"plan.json: cannot be re-derived from spec.yaml and pose.json ({e})")
        return
    # ``source`` is the spec path as given at build time: informative, not geometry. The designed
    # supports are laid out from the pose's exact floats: a re-derivation from pose.json's printed
    # digits may lay out a row differently, so they are compared by the checks instead (over air,
    # contact gaps: ``supports``, ``static``), and every other part must re-derive exactly.
    def links_only(plan: dict) -> dict:
        return dict(plan, parts=[q for q in plan.get("parts", []) if q.get("kind") != "support"],
                    supports=None, source=None)

    diff = _json_diff(links_only(again.to_json()), links_only(out.plan), tol, "")
    if diff:
        c.fail(f"plan.json: {diff}")


def _json_diff(a: Any, b: Any, tol: float, path: str) -> str | None:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return None if abs(a - b) <= tol * max(1.0, abs(a)) else f"{path or '.'}: {b!r} (re-derived {a!r})"
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in b or k not in a:
                return f"{path}.{k}: {'missing' if k not in b else 'not in the re-derived plan'}".lstrip(".")
            r = _json_diff(a[k], b[k], tol, f"{path}.{k}".lstrip("."))
            if r:
                return r
        return None
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return f"{path}: {len(b)} items (re-derived {len(a)})"
        for i, (x, y) in enumerate(zip(a, b)):
            r = _json_diff(x, y, tol, f"{path}[{i}]")
            if r:
                return r
        return None
    return None if a == b else f"{path}: {b!r} (re-derived {a!r})"


def _step_check(out: Output, c: _Check, tol: float) -> None:
    from .cad.step_check import pair_measures, read_step_solids

    f = out.dir / f"{out.name}.step"
    try:
        solids = read_step_solids(f)
    except PipelineError as e:
        c.fail(f"{f.name}: {e}")
        return
    names = [s.name for s in solids]
    plan = {p.name: p for p in out.asm.parts}
    if sorted(names) != sorted(plan):
        c.fail(f"{f.name}: solids {names} are not the plan's parts {list(plan)}")
    by = {s.name: s for s in solids}
    for n, p in plan.items():
        s = by.get(n)
        if s is None:
            continue
        vol, box = _plan_part(p)
        if abs(s.volume - vol) > tol * s.area:
            c.fail(f"{f.name}: {n}: volume {s.volume:.6f} mm^3, the plan's {vol:.6f}")
        db = float(np.abs(np.asarray(s.bbox) - box).max())
        if db > tol * max(1.0, float(np.abs(box).max())):
            c.fail(f"{f.name}: {n}: bounding box off the plan's by {db:.6g} mm")
    from .checks import mesh_requirements

    req, contacts = mesh_requirements(out.asm)  # the same gaps as the mesh check
    touching = {frozenset((k.a, k.b)) if hasattr(k, "a") else frozenset(k) for k in contacts}
    try:
        pairs = pair_measures(solids, tol)
    except CheckError as e:
        c.fail(f"{f.name}: {e}")
        return
    for q in pairs:
        k = frozenset((q["a"], q["b"]))
        q["required"] = 0.0 if k in touching else req.get(k, req["default"])
        q["ok"] = not q["overlap"] and q["min_distance"] >= q["required"] - tol
        if q["overlap"]:
            c.fail(f"{f.name}: {q['a']} and {q['b']} overlap ({q['common_volume']:.6g} mm^3 in common)")
        elif not q["ok"]:
            c.fail(f"{f.name}: {q['a']}-{q['b']} gap {q['min_distance']:.6g} mm < required {q['required']:.6g}")
    c.detail.update(solids=len(solids), pairs=pairs)


def _mesh_file_check(out: Output, rel: str, c: _Check, only: str | None = None) -> None:
    """One mesh deliverable against the plan (see the module docstring)."""
    f = out.dir / rel
    ch = float(out.asm.chord_error)
    plan = {p.name: _plan_part(p) for p in out.asm.parts}
    if only is not None:
        plan = {only: plan[only]}
    try:
        meshes = read_meshes(f, rel)
        measured = [(m.name, *_measure(m, f"{rel}: {m.name or 'mesh'}")) for m in meshes]
    except CheckError as e:
        c.fail(str(e))
        return
    scale = max(1.0, max(float(np.abs(b[1]).max()) for b in plan.values()))
    ltol = ch + LENGTH_TOL * scale

    def compare(label, vol, area, box, pvol, pbox):
        if abs(vol - pvol) > ch * area + LENGTH_TOL * area:
            c.fail(f"{rel}: {label}: volume {vol:.4f} mm^3, the plan's {pvol:.4f} (allowed "
                   f"+-{ch * area:.4f} for chord error {ch} mm)")
        db = float(np.abs(box - pbox).max())
        if db > ltol:
            c.fail(f"{rel}: {label}: bounds off the plan's by {db:.4g} mm (allowed {ltol:.4g})")

    named = {n: (v, a, b) for n, v, a, b in measured if n in plan}
    if only is not None:  # the file of one part: its mesh is that part, whatever the file names it
        if len(measured) != 1:
            c.fail(f"{rel}: {len(measured)} meshes, expected one (part {only})")
            return
        named = {only: measured[0][1:]}
    elif named and set(named) != set(plan):
        c.fail(f"{rel}: meshes named {sorted(named)} are not the plan's parts {sorted(plan)}")
    for n, (v, a, b) in named.items():
        compare(n, v, a, b, plan[n][0], plan[n][1])
    if only is None:
        tv, ta = sum(m[1] for m in measured), sum(m[2] for m in measured)
        box = np.concatenate([np.min([m[3][:3] for m in measured], 0), np.max([m[3][3:] for m in measured], 0)])
        pbox = np.concatenate([np.min([b[1][:3] for b in plan.values()], 0), np.max([b[1][3:] for b in plan.values()], 0)])
        compare("all meshes", tv, ta, box, sum(b[0] for b in plan.values()), pbox)
    c.detail.setdefault("files", {})[rel] = {
        "meshes": len(measured), "per_part": sorted(named) if named else "not named by part: total only"}


def verify_output(out: Output, result: dict, *, mesh_source: str, tol: float = LENGTH_TOL) -> dict:
    """Run every verification on ``out``; add ``verified``, ``failures`` and the verdict to ``result``
    (the clearance checks' dict, whose own verdict is kept as ``clearance``)."""
    n = out.name
    checks = {
        "manifest": _Check("manifest", ["manifest.json"], "every listed file's sha256 and size; every deliverable listed"),
        "pose": _Check("pose", ["pose.json", "spec.yaml", "plan.json"],
                       "joints and link lengths against the spec, plan joints, constraints, objective, accuracy"),
        "plan": _Check("plan", ["plan.json", "spec.yaml", "pose.json"], "plan re-derived from the spec, pose and layers (links exactly; supports by the checks)"),
        "step": _Check("step", [f"{n}.step"], "solids, names, volumes and bounds vs the plan; every pair: "
                       "common volume and minimum distance (OCCT)"),
        "meshes": _Check("meshes", [f"{n}.stl", f"{n}.3mf", f"{n}.glb"] + [f"parts/{p.name}.stl" for p in out.asm.parts],
                         "readable, watertight, volumes and bounds vs the plan within the chord error"),
        "clearance": _Check("clearance", ["plan.json", "spec.yaml"] + ([mesh_source] if mesh_source == "parts/*.stl" else []),
                            "static (exact), swept over the motion, circuit, mesh (manifold3d)"),
    }
    _manifest_check(out, checks["manifest"])
    _pose_check(out, checks["pose"], tol)
    _replan_check(out, checks["plan"], tol)
    _step_check(out, checks["step"], tol)
    for rel in (f"{n}.stl", f"{n}.3mf", f"{n}.glb"):
        _mesh_file_check(out, rel, checks["meshes"])
    for p in out.asm.parts:
        _mesh_file_check(out, f"parts/{p.name}.stl", checks["meshes"], only=p.name)
    cc = checks["clearance"]
    if result.get("verdict") != "pass":
        cc.fail("clearance checks failed" + (f": {', '.join(result.get('offending_pairs') or [])}"
                                             if result.get("offending_pairs") else ""))
    if "mesh" not in result:
        cc.fail(f"mesh clearance check not run: {mesh_source}")
    result["clearance_verdict"] = result.get("verdict")
    result["verified"] = {k: v.to_json() for k, v in checks.items()}
    result["failures"] = [m for v in checks.values() for m in v.failures]
    result["verdict"] = "pass" if not result["failures"] else "fail"
    return result


def summary_lines(result: Mapping) -> list[str]:
    """Text lines: each verification, on what, and its failures."""
    out = []
    for k, v in (result.get("verified") or {}).items():
        out.append(f"  {k}: {'ok' if v['ok'] else 'FAIL'} ({v['what']}; on {', '.join(v['on'])})")
        out += [f"    - {m}" for m in v["failures"]]
        out += [f"    note: {m}" for m in v.get("notes", [])]
    return out


def write_result(out_dir: Path, result: Mapping) -> None:
    """Write ``checks.json`` and keep ``manifest.json`` true for it."""
    from .checks import write_checks
    from .export import manifest

    try:
        write_checks(out_dir, result)
    except OSError as e:
        raise PipelineError(f"{Path(out_dir) / 'checks.json'}: cannot write ({e.strerror or e})", str(out_dir)) from e
    manifest.refresh(out_dir, ["checks.json"])


# ---------------------------------------------------------------------------- pipeline check DIR
class RunResult(dict):
    @property
    def verdict(self) -> str:
        return self["verdict"]

    @property
    def text(self) -> str:
        lines = [f"checks: {self['verdict']}"]
        st = self.get("static", {})
        if st.get("worst"):
            w = st["worst"]
            lines.append(f"  static: {st['pairs_checked']} pairs, worst {w['a']}-{w['b']} gap "
                         f"{w['min_gap']:.4f} mm (required {w['required']:.4f}, {w['component']})")
        sw = self.get("swept", {})
        if sw.get("worst"):
            w = sw["worst"]
            lines.append(f"  swept {sw['range_deg']} deg: worst {w['a']}-{w['b']} gap "
                         f"{w['min_gap']:.4f} mm at {w['at_deg']:.3f} deg (certified >= "
                         f"{w['certified_min_gap']:.4f})")
        elif sw.get("error"):
            lines.append(f"  swept: {sw['error']}")
        if self.get("circuit", {}).get("message"):
            lines.append(f"  circuit: {self['circuit']['message']}")
        if self.get("mesh"):
            lines.append(f"  mesh: {self['mesh']['verdict']}")
        if self.get("offending_pairs"):
            lines.append("  offending pairs: " + ", ".join(self["offending_pairs"]))
        return "\n".join(lines + summary_lines(self))


def run_checks(out_dir: str | Path, *, meshes: bool = True, write: bool = True) -> RunResult:
    """Re-run every check on a built output directory and verify its deliverables
    (:mod:`pipeline.verify`): inputs are the output's own ``manifest.json``, ``pose.json``,
    ``plan.json`` and ``spec.yaml`` (PipelineError, exit 2, when one is unreadable); the meshes of the
    mesh clearance check are ``parts/<part>.stl``. Writes ``checks.json`` (and re-hashes it in the
    manifest) and returns its content."""
    from .checks import check_assembly
    from .kinematics import Linkage

    out = read_output(out_dir)
    ms, mesh_source = part_meshes(out) if meshes else (None, "not requested")
    res = RunResult(check_assembly(out.mech, Linkage.from_mechanism(out.mech), out.asm, meshes=ms))
    res["source"] = {"dir": str(out.dir), "spec": "spec.yaml", "plan": "plan.json", "meshes": mesh_source}
    verify_output(out, res, mesh_source=mesh_source)
    if write:
        write_result(out.dir, res)
    return res
