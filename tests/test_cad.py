"""CAD and exports: valid B-rep, exact clearances, empty cavities, write-then-reread of every file."""
from __future__ import annotations

import hashlib
import json
import math
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from pipeline import fabrication
from pipeline.errors import CheckError
from pipeline.layers import plan_layers
from pipeline.parts import plan_parts

from test_parts import fourbar, ternary

from pipeline.cad import (
    brep_common_volume,
    brep_distance,
    brep_volume,
    build_solids,
    import_step_parts,
    is_valid,
    tessellate,
)
from pipeline.cad.mesh import to_manifold  # noqa: E402
from pipeline.export import WRITERS, write_all  # noqa: E402

NS = "{http://schemas.microsoft.com/3dmanufacturing/core/2015/02}"


def _build(spec, out: Path | None = None, **kw):
    mech, pos = fourbar(spec, **kw)
    fab = fabrication.resolve(mech)
    asm = plan_parts(mech, pos, plan_layers(mech, pos, fab), fab)
    solids = build_solids(asm)
    man = None
    if out is not None:
        man = write_all(asm, solids, out, mech.name, {"pose.json": {"crank_deg": 60.0}})
    return mech, fab, asm, solids, man


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """FDM four-bar with axial clearance above the radial one (so the overall gap is radial)."""
    out = tmp_path_factory.mktemp("fourbar")
    spec = {"process": "fdm", "link": {"template": "bar", "width": 10, "thickness": 4},
            "joint": {"kind": "pin", "pin_d": 5.0, "radial_clearance": 0.3, "axial_clearance": 0.5}}
    mech, fab, asm, solids, man = _build(spec, out)
    meshes = {k: to_manifold(*tessellate(s, asm.chord_error)) for k, s in solids.items()}
    return dict(mech=mech, fab=fab, asm=asm, solids=solids, man=man, out=out, meshes=meshes)


@pytest.fixture(scope="module")
def sdm(tmp_path_factory):
    out = tmp_path_factory.mktemp("sdm")
    spec = {"process": "sdm", "link": {"width": 12, "thickness": 5},
            "joint": {"kind": "insert", "shaft_d": 3.0, "bushing_od": 6.0, "bushing_len": 3.0}}
    mech, fab, asm, solids, man = _build(spec, out)
    return dict(mech=mech, fab=fab, asm=asm, solids=solids, man=man, out=out)


# --------------------------------------------------------------------------------------------------
# B-rep
# --------------------------------------------------------------------------------------------------
def test_every_solid_is_valid_and_owns_its_shape(built):
    solids = built["solids"]
    assert list(solids) == [p.name for p in built["asm"].parts]
    vals = list(solids.values())
    for i in range(len(vals)):
        for j in range(i + 1, len(vals)):
            assert not vals[i].wrapped.IsPartner(vals[j].wrapped)  # no shared TShape
    for name, s in solids.items():
        assert is_valid(s), name
        assert s.label == name and s.color is not None
        assert brep_volume(s) == pytest.approx(built["asm"].part(name).volume(), rel=1e-9)


def test_bar_link_volume_is_analytic(built):
    r, t, L = 5.0, 4.0, 20.0
    rb = 2.5 + 0.3
    want = (math.pi * r * r + 2 * r * L - 2 * math.pi * rb * rb) * t
    assert brep_volume(built["solids"]["crank"]) == pytest.approx(want, rel=1e-9)
    # the same on the reread mesh, within the chord error: polygons inscribed in the circles
    mesh = built["meshes"]["crank"]
    assert mesh.volume() == pytest.approx(want, rel=0.01)


def test_pin_bore_gap_is_the_radial_clearance_on_the_brep(built):
    asm, solids = built["asm"], built["solids"]
    for cp in asm.clearance_pairs:
        want = built["fab"].joints[cp.joint].params.radial_clearance
        assert cp.radial == pytest.approx(want, abs=1e-12)
        # axial 0.5 > radial 0.3: the closest approach of pin owner and bored link is the radial gap
        assert brep_distance(solids[cp.a], solids[cp.b]) == pytest.approx(want, abs=1e-9)
        assert cp.axial == 0.6 and cp.axial_designed == 0.5  # up to three 0.2 mm layers


def test_axial_gap_is_exact_when_it_governs():
    spec = {"joint": {"radial_clearance": 0.5, "axial_clearance": 0.25}}
    _, _, asm, solids, _ = _build(spec)
    for cp in asm.clearance_pairs:  # 0.25 mm designed, two 0.2 mm layers as built
        assert cp.axial == 0.4 and cp.axial_designed == 0.25
        assert brep_distance(solids[cp.a], solids[cp.b]) == pytest.approx(0.4, abs=1e-9)


def test_mesh_gap_within_chord_error(built):
    asm, meshes = built["asm"], built["meshes"]
    ce = asm.chord_error
    assert ce <= 0.1 * min(0.3, 0.5) + 1e-15
    for cp in asm.clearance_pairs:
        gap = meshes[cp.a].min_gap(meshes[cp.b], 2.0)
        assert cp.radial - ce - 1e-5 <= gap <= cp.radial + 1e-5, (cp, gap)
        assert (meshes[cp.a] ^ meshes[cp.b]).volume() == pytest.approx(0.0, abs=1e-9)


def test_joint_cavity_is_empty_and_the_pin_inside(built):
    import manifold3d as m3d

    asm, meshes, ce = built["asm"], built["meshes"], built["asm"].chord_error
    for cp in asm.clearance_pairs:
        z0, z1 = asm.layer_z[cp.b]
        # the bore cylinder, shrunk by the chord error (the mesh bore is inscribed in the circle)
        n = 256
        cav = m3d.Manifold.cylinder(z1 - z0, cp.bore_r - ce, cp.bore_r - ce, n).translate(
            (cp.center[0], cp.center[1], z0))
        assert cav.status() == m3d.Error.NoError and not cav.is_empty()
        assert (meshes[cp.b] ^ cav).volume() == pytest.approx(0.0, abs=1e-9)  # empty of link b
        pin = (meshes[cp.a] ^ cav).volume()  # owner's pin fills its column through the cavity
        want = math.pi * cp.pin_r**2 * (z1 - z0)
        assert pin == pytest.approx(want, rel=2 * ce / cp.pin_r)
        # and the pin is wholly within the bore: nothing of the owner lies in the bore's wall ring
        ring = m3d.Manifold.cylinder(z1 - z0, cp.bore_r + 1.0, cp.bore_r + 1.0, n).translate(
            (cp.center[0], cp.center[1], z0)) - m3d.Manifold.cylinder(
            z1 - z0, cp.pin_r + ce, cp.pin_r + ce, n).translate((cp.center[0], cp.center[1], z0))
        assert (meshes[cp.a] ^ ring).volume() == pytest.approx(0.0, abs=1e-9)


def test_joint_cavity_exact_on_brep(built):
    from build123d import Cylinder, Pos

    asm, solids = built["asm"], built["solids"]
    for cp in asm.clearance_pairs:
        z0, z1 = asm.layer_z[cp.b]
        cav = Pos(cp.center[0], cp.center[1], 0.5 * (z0 + z1)) * Cylinder(cp.bore_r, z1 - z0)
        assert brep_common_volume(solids[cp.b], cav) == pytest.approx(0.0, abs=1e-9)
        got = brep_common_volume(solids[cp.a], cav)
        assert got == pytest.approx(math.pi * cp.pin_r**2 * (z1 - z0), rel=1e-9)


def test_tessellate_is_checked():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    f = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3]])  # one face missing: open
    with pytest.raises(CheckError, match="not manifold"):
        to_manifold(v, f, "broken")
    with pytest.raises(CheckError, match="chord error"):
        tessellate(build_solids_one(), 0.0)


def build_solids_one():
    from build123d import Box

    return Box(1, 1, 1).solid()


@pytest.mark.xfail(strict=True, reason="build123d 0.13: .moved() copies share one TShape and STEP "
                   "re-imports them under one name; build_solids builds each part from scratch")
def test_kernel_quirk_moved_copies_keep_their_names(tmp_path):
    from build123d import Box, Compound, Location, export_step

    a = Box(1, 1, 1).solid()
    a.label = "first"
    b = a.moved(Location((5, 0, 0)))
    b.label = "second"
    export_step(Compound(children=[a, b]), str(tmp_path / "m.step"))
    assert set(import_step_parts(tmp_path / "m.step")) == {"first", "second"}


# --------------------------------------------------------------------------------------------------
# exports, write then reread
# --------------------------------------------------------------------------------------------------
def test_all_files_written(built):
    out, man = built["out"], built["man"]
    names = {p.name for p in built["asm"].parts}
    want = {"fourbar.step", "fourbar.stl", "fourbar.3mf", "fourbar.glb", "plan.json", "pose.json"}
    want |= {f"parts/{n}.stl" for n in names}
    assert set(man["files"]) == want
    assert (out / "manifest.json").is_file()
    assert not list(out.rglob(".*.part"))
    assert set(WRITERS) == {"step", "stl", "parts_stl", "3mf", "glb"}


def test_manifest(built):
    out, man = built["out"], built["man"]
    reread = json.loads((out / "manifest.json").read_text())
    assert reread == man
    for rel, e in man["files"].items():
        assert hashlib.sha256((out / rel).read_bytes()).hexdigest() == e["sha256"]
    assert man["chord_error_mm"] == built["asm"].chord_error
    assert man["spec_hash"] == built["mech"].spec_hash
    assert man["units"] == "mm"
    for pkg in ("build123d", "manifold3d", "trimesh", "numpy"):
        assert man["versions"][pkg]


def test_step_reimports_with_names_and_solids(built):
    got = import_step_parts(built["out"] / "fourbar.step")
    parts = {p.name: p for p in built["asm"].parts}
    assert set(got) == set(parts)
    for name, shape in got.items():
        assert len(shape.solids()) == 1, name
        assert is_valid(shape)
        assert shape.volume == pytest.approx(parts[name].volume(), rel=1e-6)
        assert tuple(shape.color)[:3] == pytest.approx(parts[name].color[:3], abs=1e-3)


def _stl(path):
    import trimesh

    m = trimesh.load(path, file_type="stl", process=False)
    m.merge_vertices()
    return m


def test_stl_parts_watertight_in_place(built):
    out, asm = built["out"], built["asm"]
    total = 0.0
    for p in asm.parts:
        m = _stl(out / "parts" / f"{p.name}.stl")
        assert m.is_watertight and m.is_volume, p.name
        man = to_manifold(m.vertices, m.faces, p.name)
        assert man.volume() == pytest.approx(p.volume(), rel=0.01)
        assert man.volume() == pytest.approx(built["meshes"][p.name].volume(), rel=1e-5)
        lo, hi = m.bounds
        assert lo[2] == pytest.approx(p.z_span[0], abs=1e-5) and hi[2] == pytest.approx(p.z_span[1], abs=1e-5)
        total += man.volume()
    whole = _stl(out / "fourbar.stl")
    assert whole.is_watertight
    assert to_manifold(whole.vertices, whole.faces).volume() == pytest.approx(total, rel=1e-6)
    assert whole.bounds[0][2] == pytest.approx(0.0, abs=1e-6)  # z = 0 is the bed


def _read_3mf(path):
    """name -> (vertices, triangles) of each part: the volumes (triangle ranges) of the one object,
    as PrusaSlicer reads them from Metadata/Slic3r_PE_model.config."""
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("3D/3dmodel.model"))
        config = ET.fromstring(z.read("Metadata/Slic3r_PE_model.config"))
    assert root.get("unit") == "millimeter"
    objs = list(root.iter(f"{NS}object"))
    items = list(root.iter(f"{NS}item"))
    assert len(objs) == 1 and len(items) == 1 and items[0].get("objectid") == objs[0].get("id")
    assert not list(root.iter(f"{NS}components"))
    v = np.array([[float(x.get(a)) for a in "xyz"] for x in objs[0].iter(f"{NS}vertex")])
    f = np.array([[int(t.get(a)) for a in ("v1", "v2", "v3")] for t in objs[0].iter(f"{NS}triangle")])
    (cobj,) = config.iter("object")
    assert cobj.get("id") == objs[0].get("id")
    out, nxt = {}, 0
    for vol in cobj.iter("volume"):
        a, b = int(vol.get("firstid")), int(vol.get("lastid"))
        assert a == nxt and b >= a
        nxt = b + 1
        meta = {m.get("key"): m.get("value") for m in vol.iter("metadata")}
        assert meta["volume_type"] == "ModelPart"
        tri = f[a:b + 1]
        used = np.unique(tri)
        assert used.max() - used.min() + 1 == len(used)  # each part's vertices are one block
        out[meta["name"]] = (v[used.min():used.max() + 1], tri - used.min())
    assert nxt == len(f)
    return out


def test_3mf_one_object_whose_volumes_are_the_parts(built):
    objs = _read_3mf(built["out"] / "fourbar.3mf")
    assert list(objs) == [p.name for p in built["asm"].parts]
    for name, (v, f) in objs.items():
        man = to_manifold(v, f, name)
        assert man.volume() == pytest.approx(built["meshes"][name].volume(), rel=1e-5)


def test_3mf_colours_per_part_and_settings(built):
    with zipfile.ZipFile(built["out"] / "fourbar.3mf") as z:
        root = ET.fromstring(z.read("3D/3dmodel.model"))
        cfg = z.read("Metadata/Slic3r_PE.config").decode()
        infos = z.infolist()
    assert [i.filename for i in infos] == sorted(i.filename for i in infos)
    assert all(i.date_time == (1980, 1, 1, 0, 0, 0) for i in infos)
    bases = [b.get("name") for b in root.iter(f"{NS}base")]
    assert bases == [p.name for p in built["asm"].parts]
    # every triangle of part k carries base material k (the object's default is part 0's)
    (obj,) = root.iter(f"{NS}object")
    assert (obj.get("pid"), obj.get("pindex")) == ("1", "0")
    parts = _read_3mf(built["out"] / "fourbar.3mf")
    tris = list(obj.iter(f"{NS}triangle"))
    k0 = 0
    for k, (name, (_, f)) in enumerate(parts.items()):
        got = {t.get("p1", "0") for t in tris[k0:k0 + len(f)]}
        assert got == {str(k)}, name
        k0 += len(f)
    lines = cfg.splitlines()
    assert lines[0].startswith("; ") and " = " not in lines[0]  # a header: PrusaSlicer never reads the first line
    kv = dict(line[2:].split(" = ", 1) for line in lines[1:])
    assert float(kv["layer_height"]) == float(kv["first_layer_height"]) == 0.2
    assert kv["support_material"] == "0" and kv["thick_bridges"] == "0"
    assert float(kv["slice_closing_radius"]) <= 0.25 * built["asm"].clearance


def test_3mf_reads_with_lib3mf(built):
    import lib3mf  # installed with build123d: a missing one fails, it is not skipped

    wrapper = lib3mf.get_wrapper()
    model = wrapper.CreateModel()
    model.QueryReader("3mf").ReadFromFile(str(built["out"] / "fourbar.3mf"))
    it = model.GetMeshObjects()
    names, tris = [], 0
    while it.MoveNext():
        obj = it.GetCurrentMeshObject()
        assert obj.IsManifoldAndOriented()
        names.append(obj.GetName())
        tris += obj.GetTriangleCount()
    assert names == ["fourbar"]
    assert tris == sum(len(f) for _, f in _read_3mf(built["out"] / "fourbar.3mf").values())
    items = model.GetBuildItems()
    n = 0
    while items.MoveNext():
        n += 1
    assert n == 1


def test_glb_rereads(built):
    import trimesh

    scene = trimesh.load(built["out"] / "fourbar.glb")
    assert set(scene.geometry) == {p.name for p in built["asm"].parts}
    for name, g in scene.geometry.items():
        ref = built["meshes"][name].to_mesh()
        assert len(g.faces) == len(ref.tri_verts)
        # geometry kept in bed mm; the root node maps Z-up mm to glTF's Y-up metres
        assert np.allclose(np.sort(g.vertices, axis=0), np.sort(ref.vert_properties[:, :3], axis=0),
                           atol=1e-4)
    dumped = scene.to_geometry()
    assert dumped.bounds[1][1] == pytest.approx(built["asm"].height / 1000, rel=1e-5)  # Y up, m


def test_failed_export_leaves_nothing(built, tmp_path, monkeypatch):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("previous")

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setitem(WRITERS, "glb", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        write_all(built["asm"], built["solids"], out, "fourbar", {"pose.json": {}})
    assert sorted(p.name for p in out.rglob("*")) == ["keep.txt"]


# --------------------------------------------------------------------------------------------------
# SDM inserts and plates
# --------------------------------------------------------------------------------------------------
def test_sdm_inserts_are_named_solids_in_their_pockets(sdm):
    asm, solids = sdm["asm"], sdm["solids"]
    got = import_step_parts(sdm["out"] / "fourbar.step")
    assert set(got) == {p.name for p in asm.parts}
    assert sum(p.kind == "insert" for p in asm.parts) == 8
    for c in asm.contacts:
        assert brep_distance(solids[c.a], solids[c.b]) == pytest.approx(0.0, abs=1e-9)
        assert brep_common_volume(solids[c.a], solids[c.b]) == pytest.approx(0.0, abs=1e-6)
    for cp in asm.clearance_pairs:
        assert brep_distance(solids[cp.a], solids[cp.b]) == pytest.approx(cp.radial, abs=1e-9)
    for p in asm.parts:
        assert is_valid(solids[p.name])


def test_ternary_plate_builds(tmp_path):
    mech, pos = ternary()
    mech.links["frame"].template = "plate"
    mech.links["frame"].params = {"lightening": True}
    fab = fabrication.resolve(mech)
    asm = plan_parts(mech, pos, plan_layers(mech, pos, fab), fab)
    solids = build_solids(asm)
    for p in asm.parts:
        assert is_valid(solids[p.name])
        assert brep_volume(solids[p.name]) == pytest.approx(p.volume(), rel=1e-9)
    man = write_all(asm, solids, tmp_path, "tri")
    assert "tri.step" in man["files"]


# --------------------------------------------------------------------------------------------------
# registry: every model in models/ goes from spec to files (pose from the kinematics, not optimized)
# --------------------------------------------------------------------------------------------------
MODELS = sorted((Path(__file__).resolve().parent.parent / "models").glob("*.yaml"))


def _some_pose(mech):
    from pipeline.kinematics import Linkage

    lk = Linkage.from_mechanism(mech)
    m = len(lk.inputs)
    for th in np.linspace(0, 2 * np.pi, 25)[:-1]:
        for br in lk.closing_branches:
            sol = lk.solve(np.full((1, m), th), br)
            if sol.ok[0]:
                pos = sol.pos[0]
                off = np.asarray(mech.bed) / 2 - (pos.min(0) + pos.max(0)) / 2
                return {j: tuple(p) for j, p in lk.positions_dict(pos + off).items()}
    pytest.fail(f"{mech.name}: no closing configuration")


@pytest.mark.parametrize("model", MODELS, ids=[m.stem for m in MODELS])
def test_every_model_builds(model, tmp_path):
    from pipeline.spec import load_spec

    from pipeline.parts import rail_axes

    mech = load_spec(model)
    pos = _some_pose(mech)
    pos = {**pos, **rail_axes(mech, pos, 0.0)}  # prismatic joints: each rail's axis on the bed (none otherwise)
    fab = fabrication.resolve(mech)
    asm = plan_parts(mech, pos, plan_layers(mech, pos, fab), fab)
    solids = build_solids(asm)
    man = write_all(asm, solids, tmp_path, mech.name, {"pose.json": {"joints": pos}})
    assert man["spec_hash"] == mech.spec_hash
    assert set(import_step_parts(tmp_path / f"{mech.name}.step")) == {p.name for p in asm.parts}
    for p in asm.parts:
        assert is_valid(solids[p.name])
        assert brep_volume(solids[p.name]) == pytest.approx(p.volume(), rel=1e-9)
    for cp in asm.clearance_pairs:
        d = brep_distance(solids[cp.a], solids[cp.b])
        want = min(v for v in (cp.radial, cp.axial) if v is not None)
        assert d == pytest.approx(want, abs=1e-9)
    assert asm.height <= fab.process.max_height
