"""STEP writing with OCCT's XDE writer: one assembly, a named, coloured component per part, millimetres.

Reproducible: the same solids give the same bytes. The header's time stamp is fixed, and the
presentation blocks (one ``MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION`` per part, with
its styled items and colours), which OCCT's ``STEPCAFControl_Writer`` registers by iterating a map
keyed by shape pointers (an order that changes from run to run), are put in a fixed order and
renumbered (:func:`canonical_presentation`).
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Sequence

__all__ = ["write_step", "canonical_presentation", "STEP_TIMESTAMP", "STEP_SCHEMA"]

STEP_TIMESTAMP = "2000-01-01T00:00:00"
"""The header's FILE_NAME time stamp (fixed, so two writes of one assembly are byte-identical)."""

STEP_SCHEMA = 1
"""OCCT's ``write.step.schema``: 1 = AP214CD (``AUTOMOTIVE_DESIGN``), OCCT's default; 5 would be AP242."""


def _document(solids: Sequence[Any], label: str):
    """An XCAF document: an assembly ``label`` whose components are the solids, each named (on the
    instance and on the referred shape, so STEP PRODUCT names are the part names) and coloured (on the
    referred shape only, which readers that ignore per-instance styles also see)."""
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDataStd import TDataStd_Name
    from OCP.TDF import TDF_Label
    from OCP.TDocStd import TDocStd_Document
    from OCP.XCAFApp import XCAFApp_Application
    from OCP.XCAFDoc import XCAFDoc_ColorType, XCAFDoc_DocumentTool, XCAFDoc_ShapeTool

    doc = TDocStd_Document(TCollection_ExtendedString("XmlOcaf"))
    app = XCAFApp_Application.GetApplication_s()
    app.NewDocument(TCollection_ExtendedString("MDTV-XCAF"), doc)
    app.InitDocument(doc)
    XCAFDoc_DocumentTool.SetLengthUnit_s(doc, 0.001)  # millimetres
    shapes = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    colours = XCAFDoc_DocumentTool.ColorTool_s(doc.Main())
    shapes.SetAutoNaming_s(False)
    asm = shapes.NewShape()
    TDataStd_Name.Set_s(asm, TCollection_ExtendedString(label))
    for s in solids:
        comp = shapes.AddComponent(asm, s.wrapped, False)
        ref = TDF_Label()
        XCAFDoc_ShapeTool.GetReferredShape_s(comp, ref)
        for lab in (comp, ref):
            if s.label:
                TDataStd_Name.Set_s(lab, TCollection_ExtendedString(s.label))
        if s.color is not None:  # on the part itself: a plain STYLED_ITEM, no per-instance override
            colours.SetColor(ref, s.color.wrapped, XCAFDoc_ColorType.XCAFDoc_ColorGen)
    shapes.UpdateAssemblies()
    return doc


_ENTITY = re.compile(r"#(\d+)\s*=\s*((?:[^;']|'(?:[^']|'')*')*);")
_STRING_OR_REF = re.compile(r"'(?:[^']|'')*'|#(\d+)")


def _refs(body: str) -> list[int]:
    return [int(m.group(1)) for m in _STRING_OR_REF.finditer(body) if m.group(1)]


def canonical_presentation(text: str) -> str:
    """The same STEP file with its presentation tail in a fixed order.

    OCCT writes the product structure and geometry first (in a deterministic order), then one
    ``MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION`` block per part with the styled items
    and colours it references, in the iteration order of a map keyed by shape pointers. Here those
    blocks are sorted by what they reference in the fixed part (the context, then the styled
    items' targets) and renumbered depth-first from the first block's number; the fixed part is
    kept byte for byte."""
    start = text.index("DATA;")
    end = text.rindex("ENDSEC;")
    ents = {int(m.group(1)): m.group(2) for m in _ENTITY.finditer(text, start, end)}
    pres = sorted(n for n, body in ents.items()
                  if body.lstrip().startswith("MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION"))
    if len(pres) < 2:
        return text
    first = pres[0]
    tail = {n: re.sub(r"\n\s*", "", body) for n, body in ents.items() if n >= first}

    def key(n):
        refs = _refs(tail[n])
        head = [r for r in refs if r < first]
        items = [t for r in refs if r >= first for t in _refs(tail[r]) if t < first]
        return (head, items)

    new: dict[int, int] = {}

    def visit(n):  # depth first, references in the order written
        stack = [n]
        while stack:
            k = stack.pop()
            if k in new or k < first:
                continue
            new[k] = first + len(new)
            stack.extend(reversed([r for r in _refs(tail[k]) if r >= first]))

    for n in sorted(pres, key=key):
        visit(n)
    for n in sorted(tail):  # anything no presentation block references keeps its relative order
        visit(n)

    def renumber(body: str) -> str:
        return _STRING_OR_REF.sub(lambda m: f"#{new[int(m.group(1))]}" if m.group(1) and int(m.group(1)) >= first
                                  else m.group(0), body)

    cut = _ENTITY.search(text, start, end)
    while int(cut.group(1)) != first:
        cut = _ENTITY.search(text, cut.end(), end)
    lines = [f"#{new[n]} = {renumber(body)};" for n, body in sorted(tail.items(), key=lambda kv: new[kv[0]])]
    return text[:cut.start()] + "\n".join(lines) + "\n" + text[end:]


def write_step(solids: Sequence[Any], label: str, path: str) -> None:
    """Write ``solids`` (build123d shapes with ``label`` and ``color``) as one assembly named ``label``."""
    from OCP.APIHeaderSection import APIHeaderSection_MakeHeader
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.Interface import Interface_Static
    from OCP.Message import Message, Message_Gravity
    from OCP.STEPCAFControl import STEPCAFControl_Controller, STEPCAFControl_Writer
    from OCP.STEPControl import STEPControl_Controller, STEPControl_StepModelType
    from OCP.TCollection import TCollection_HAsciiString
    from OCP.XSControl import XSControl_WorkSession

    doc = _document(solids, label)
    for printer in Message.DefaultMessenger_s().Printers():
        printer.SetTraceLevel(Message_Gravity.Message_Fail)
    STEPCAFControl_Controller.Init_s()
    STEPControl_Controller.Init_s()
    Interface_Static.SetCVal_s("write.step.unit", "MM")
    Interface_Static.SetIVal_s("write.step.schema", STEP_SCHEMA)
    Interface_Static.SetIVal_s("write.surfacecurve.mode", 1)
    Interface_Static.SetIVal_s("write.precision.mode", 0)
    writer = STEPCAFControl_Writer(XSControl_WorkSession(), False)
    writer.SetColorMode(True)
    writer.SetNameMode(True)
    writer.SetLayerMode(False)
    model = writer.Writer().Model()
    header = APIHeaderSection_MakeHeader(model)
    if not header.IsDone():
        header = APIHeaderSection_MakeHeader(0)
        header.Apply(model)
    header.SetName(TCollection_HAsciiString(label))
    header.SetTimeStamp(TCollection_HAsciiString(STEP_TIMESTAMP))
    header.SetOriginatingSystem(TCollection_HAsciiString("pipeline (OCCT STEPCAFControl_Writer)"))
    if not writer.Transfer(doc, STEPControl_StepModelType.STEPControl_AsIs):
        raise RuntimeError(f"STEP: transferring {label} failed")
    tmp = Path(path).with_name(Path(path).name + ".occt")
    try:
        if writer.Write(str(tmp)) != IFSelect_ReturnStatus.IFSelect_RetDone:
            raise RuntimeError(f"STEP: writing {path} failed")
        text = tmp.read_text(encoding="latin-1")
    finally:
        tmp.unlink(missing_ok=True)
    Path(path).write_text(canonical_presentation(text), encoding="latin-1")
