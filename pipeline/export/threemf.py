"""``<name>.3mf``: one named object per part, as placed on the plate (3MF core spec, mm, colours as
base materials). Written directly (zip + XML, deterministic) to avoid extra dependencies."""
from __future__ import annotations

import io
import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .files import FileSet

__all__ = ["write", "threemf_bytes"]

_CONTENT_TYPES = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
    '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
    '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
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


def threemf_bytes(objects: list[tuple[str, tuple, np.ndarray, np.ndarray]], title: str) -> bytes:
    """objects: (name, rgba, vertices, faces)."""
    out = io.StringIO()
    out.write('<?xml version="1.0" encoding="UTF-8"?>\n')
    out.write('<model unit="millimeter" xml:lang="en-US" '
              'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">')
    out.write(f'<metadata name="Title">{title}</metadata>')
    out.write('<resources><basematerials id="1">')
    for name, rgba, _, _ in objects:
        out.write(f"<base name={quoteattr(name)} displaycolor=\"{_hex(rgba)}\"/>")
    out.write("</basematerials>")
    for k, (name, _, v, f) in enumerate(objects):
        out.write(f'<object id="{k + 2}" type="model" name={quoteattr(name)} pid="1" pindex="{k}">')
        out.write("<mesh><vertices>")
        out.write("".join(f'<vertex x="{x:.6f}" y="{y:.6f}" z="{z:.6f}"/>' for x, y, z in v))
        out.write("</vertices><triangles>")
        out.write("".join(f'<triangle v1="{a}" v2="{b}" v3="{c}"/>' for a, b, c in f))
        out.write("</triangles></mesh></object>")
    out.write("</resources><build>")
    for k in range(len(objects)):
        out.write(f'<item objectid="{k + 2}"/>')
    out.write("</build></model>")
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=6) as z:
        for arc, text in (("[Content_Types].xml", _CONTENT_TYPES), ("_rels/.rels", _RELS),
                          ("3D/3dmodel.model", out.getvalue())):
            info = zipfile.ZipInfo(arc, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, text)
    return buf.getvalue()


def write(assembly, solids, meshes, files: FileSet, name: str) -> list[Path]:
    objs = [(p.name, p.color, *meshes[p.name]) for p in assembly.parts]
    return [files.write_bytes(f"{name}.3mf", threemf_bytes(objs, name))]
