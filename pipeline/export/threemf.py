"""``<name>.3mf``: the assembly as ONE object whose mesh holds every part, in place (z = 0 is the bed).

Why one object: PrusaSlicer (and Slic3r, and every slicer derived from them) drops each 3MF object to
the bed and arranges objects apart when it loads them; it reads a ``<components>`` object as one object
per component (``_create_object_instance`` in its ``src/libslic3r/Format/3mf.cpp``), so components do not
keep an assembly either. The parts of ONE object (its volumes) keep their placement. So:

- ``3D/3dmodel.model`` (3MF core): one ``model`` object, one build item (identity transform); each part's
  vertices and triangles are a contiguous block; colours per part as base materials (the object's
  default is the first part's, every other triangle names its part's material with ``pid``/``p1``).
- ``Metadata/Slic3r_PE_model.config`` (PrusaSlicer's project metadata): each part one volume of that
  object, its triangle range ``firstid``/``lastid``, ``name`` and ``volume_type`` ModelPart.
- ``Metadata/Slic3r_PE.config`` (FDM): the print settings the design assumes
  (:meth:`pipeline.slicer.settings.SliceSettings.prusa_config`) as ``; key = value`` lines after a header
  line (PrusaSlicer reads the lines back to front and never reads the first one).

Deterministic bytes: fixed zip dates, entries sorted by name, fixed number formatting.
"""
from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import Mapping
from xml.sax.saxutils import quoteattr

import numpy as np

from .files import FileSet

__all__ = ["write", "threemf_bytes", "MODEL_FILE", "MODEL_CONFIG_FILE", "PRINT_CONFIG_FILE"]

MODEL_FILE = "3D/3dmodel.model"
MODEL_CONFIG_FILE = "Metadata/Slic3r_PE_model.config"
PRINT_CONFIG_FILE = "Metadata/Slic3r_PE.config"
OBJECT_ID = 2
"""The assembly object's id (1 is the base materials)."""

_CONTENT_TYPES = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
    '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
    '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
    '<Default Extension="config" ContentType="text/plain"/>'
    "</Types>"
)
_RELS = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
    '<Relationship Target="/3D/3dmodel.model" Id="rel0" '
    'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>'
    "</Relationships>"
)


def _hex(c) -> str:
    return "#" + "".join(f"{int(round(255 * max(0.0, min(1.0, x)))):02X}" for x in c[:4])


def _model_xml(parts, title: str) -> tuple[str, list[tuple[int, int]]]:
    out = io.StringIO()
    out.write('<?xml version="1.0" encoding="UTF-8"?>\n')
    out.write('<model unit="millimeter" xml:lang="en-US" '
              'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02" '
              'xmlns:slic3rpe="http://schemas.slic3r.org/3mf/2017/06">')
    out.write('<metadata name="slic3rpe:Version3mf">1</metadata>')
    out.write(f"<metadata name=\"Title\">{_text(title)}</metadata>")
    out.write('<resources><basematerials id="1">')
    for name, rgba, _, _ in parts:
        out.write(f"<base name={quoteattr(name)} displaycolor=\"{_hex(rgba)}\"/>")
    out.write("</basematerials>")
    out.write(f'<object id="{OBJECT_ID}" type="model" name={quoteattr(title)} pid="1" pindex="0">')
    out.write("<mesh><vertices>")
    for _, _, v, _ in parts:
        out.write("".join(f'<vertex x="{x:.6f}" y="{y:.6f}" z="{z:.6f}"/>' for x, y, z in np.asarray(v)))
    out.write("</vertices><triangles>")
    ranges, v0, t0 = [], 0, 0
    for k, (_, _, v, f) in enumerate(parts):
        f = np.asarray(f, dtype=np.int64) + v0
        prop = "" if k == 0 else f' pid="1" p1="{k}"'
        out.write("".join(f'<triangle v1="{a}" v2="{b}" v3="{c}"{prop}/>' for a, b, c in f))
        ranges.append((t0, t0 + len(f) - 1))
        v0 += len(v)
        t0 += len(f)
    out.write("</triangles></mesh></object>")
    out.write(f'</resources><build><item objectid="{OBJECT_ID}"/></build></model>')
    return out.getvalue(), ranges


def _text(s: str) -> str:
    return quoteattr(s)[1:-1]


def _model_config(parts, title: str, ranges) -> str:
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<config>",
             f' <object id="{OBJECT_ID}" instances_count="1">',
             f'  <metadata type="object" key="name" value={quoteattr(title)}/>']
    for (name, _, _, _), (first, last) in zip(parts, ranges):
        lines += [f'  <volume firstid="{first}" lastid="{last}">',
                  f'   <metadata type="volume" key="name" value={quoteattr(name)}/>',
                  '   <metadata type="volume" key="volume_type" value="ModelPart"/>',
                  "  </volume>"]
    lines += [" </object>", "</config>", ""]
    return "\n".join(lines)


def _print_config(config: Mapping[str, str], title: str) -> str:
    head = f"; generated by pipeline for PrusaSlicer 2.5+: the print settings {title} was designed for"
    return "\n".join([head] + [f"; {k} = {config[k]}" for k in sorted(config)]) + "\n"


def threemf_bytes(objects: list[tuple[str, tuple, np.ndarray, np.ndarray]], title: str,
                  config: Mapping[str, str] | None = None) -> bytes:
    """objects: (name, rgba, vertices, faces), one per part; config: slicer keys (None: none written)."""
    if not objects:
        raise ValueError("threemf_bytes: no parts")
    model, ranges = _model_xml(objects, title)
    entries = {"[Content_Types].xml": _CONTENT_TYPES, "_rels/.rels": _RELS, MODEL_FILE: model,
               MODEL_CONFIG_FILE: _model_config(objects, title, ranges)}
    if config:
        entries[PRINT_CONFIG_FILE] = _print_config(config, title)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=6) as z:
        for arc in sorted(entries):
            info = zipfile.ZipInfo(arc, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            z.writestr(info, entries[arc])
    return buf.getvalue()


def write(assembly, solids, meshes, files: FileSet, name: str) -> list[Path]:
    from ..slicer.settings import slice_settings

    objs = [(p.name, p.color, *meshes[p.name]) for p in assembly.parts]
    config = slice_settings(assembly).prusa_config() if assembly.process == "fdm" else None
    return [files.write_bytes(f"{name}.3mf", threemf_bytes(objs, name, config))]
