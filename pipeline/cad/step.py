"""STEP writing with OCCT's XDE writer: one assembly, a named, coloured component per part, millimetres.

Reproducible: the same solids give the same bytes. The header's time stamp is fixed, and the
presentation blocks (one ``MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION`` per part, with
its styled items and colours), which OCCT's ``STEPCAFControl_Writer`` registers by iterating a map
keyed by shape pointers (an order that changes from run to run), are put back in part order before
the file is written.
"""
from __future__ import annotations

from typing import Any, Sequence

__all__ = ["write_step", "STEP_TIMESTAMP", "STEP_SCHEMA"]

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


def _presentation_in_part_order(model) -> None:
    """Re-add the model's presentation blocks in a fixed order: everything before the first
    presentation representation as it was (deterministic), then each presentation representation
    with what it references, sorted by the model numbers of its context and of its styled items' targets."""
    from OCP.StepVisual import StepVisual_MechanicalDesignGeometricPresentationRepresentation as MDGPR

    n = model.NbEntities()
    ents = [model.Value(i) for i in range(1, n + 1)]
    pres = [(i, e) for i, e in enumerate(ents) if e.IsKind(MDGPR.get_type_descriptor_s())]
    if len(pres) < 2:
        return
    first = min(i for i, _ in pres)

    number = {e: i + 1 for i, e in enumerate(ents)}  # OCP keeps one Python object per entity

    def key(e):
        items = [e.ItemsValue(k) for k in range(1, e.NbItems() + 1)]
        return (number.get(e.ContextOfItems(), 0),
                [number.get(it.Item(), 0) if hasattr(it, "Item") else 0 for it in items])

    order = sorted((e for _, e in pres), key=key)
    model.ClearEntities()
    for e in ents[:first]:
        model.AddEntity(e)
    for e in order:
        model.AddWithRefs(e)
    if model.NbEntities() != n:
        raise RuntimeError(f"STEP: re-ordering the presentation changed the entity count ({n} -> "
                           f"{model.NbEntities()})")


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
    _presentation_in_part_order(writer.Writer().Model())
    if writer.Write(str(path)) != IFSelect_ReturnStatus.IFSelect_RetDone:
        raise RuntimeError(f"STEP: writing {path} failed")
