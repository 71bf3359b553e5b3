"""The reports' document model (sections of paragraphs, tables of cells with machine-readable numbers,
images, bullet lists) and its two renderings, a self-contained HTML page and Markdown, so that the two
cannot disagree. Used by the build report (:mod:`pipeline.report`) and the sweep report
(:mod:`pipeline.sweep.report`)."""
from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import jsonio

__all__ = ["Cell", "Table", "Image", "Section", "Document", "to_html", "to_markdown"]


@dataclass
class Cell:
    text: str
    key: str | None = None
    value: Any = None
    href: str | None = None


@dataclass
class Table:
    headers: list[str]
    rows: list[list[Cell]]
    caption: str = ""


@dataclass
class Image:
    file: str
    alt: str
    caption: str = ""


@dataclass
class Section:
    id: str
    title: str
    blocks: list = field(default_factory=list)  # str (paragraph) | Table | Image | list[str] (bullets)


@dataclass
class Document:
    title: str
    sections: list[Section]
    numbers: dict

    def section(self, sid: str) -> Section:
        return next(s for s in self.sections if s.id == sid)


_CSS = """body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}h1{font-size:1.6em}h2{font-size:1.25em;border-bottom:1px solid #ccc;
padding-bottom:.2em;margin-top:1.8em}table{border-collapse:collapse;margin:.6em 0;font-size:.9em}
td,th{border:1px solid #ddd;padding:.25em .6em;text-align:left;vertical-align:top}th{background:#f4f4f4}
td[data-key]{font-variant-numeric:tabular-nums;text-align:right}caption{caption-side:bottom;font-size:.85em;
color:#555;text-align:left;padding-top:.3em}img{max-width:100%;height:auto;border:1px solid #eee}
nav a{margin-right:.8em}"""


def _html_cell(c: Cell, tag: str = "td") -> str:
    attrs = ""
    if c.key is not None:
        attrs = f' data-key="{html.escape(c.key)}" data-value="{html.escape(repr(c.value))}"'
    body = html.escape(c.text)
    if c.href:
        body = f'<a href="{html.escape(c.href)}">{body}</a>'
    return f"<{tag}{attrs}>{body}</{tag}>"


def to_html(doc: Document, img_dir: Path) -> str:
    out = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
           f"<title>{html.escape(doc.title)}</title>", f"<style>{_CSS}</style></head><body>",
           f"<h1>{html.escape(doc.title)}</h1>",
           "<nav>" + "".join(f'<a href="#{s.id}">{html.escape(s.title.split(" (")[0])}</a>' for s in doc.sections) + "</nav>"]
    for s in doc.sections:
        out.append(f'<section id="{s.id}"><h2>{html.escape(s.title)}</h2>')
        for b in s.blocks:
            if isinstance(b, str):
                if b:
                    out.append(f"<p>{html.escape(b)}</p>")
            elif isinstance(b, Table):
                out.append("<table>")
                if b.caption:
                    out.append(f"<caption>{html.escape(b.caption)}</caption>")
                if any(b.headers):
                    out.append("<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in b.headers) + "</tr>")
                for r in b.rows:
                    out.append("<tr>" + "".join(_html_cell(c) for c in r) + "</tr>")
                out.append("</table>")
            elif isinstance(b, Image):
                p = img_dir / b.file
                if p.exists():
                    data = base64.b64encode(p.read_bytes()).decode()
                    out.append(f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(b.alt)}" '
                               f'data-file="{html.escape(b.file)}">'
                               + (f"<figcaption>{html.escape(b.caption)}</figcaption>" if b.caption else "") + "</figure>")
            elif isinstance(b, list):
                out.append("<ul>" + "".join(f"<li>{html.escape(x)}</li>" for x in b) + "</ul>")
        out.append("</section>")
    nums = jsonio.dumps(doc.numbers, indent=1, allow_nan=False, default=str).replace("</", "<\\/")
    out.append(f'<script type="application/json" id="numbers">{nums}</script>')
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def _md_escape(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


def to_markdown(doc: Document) -> str:
    out = [f"# {doc.title}", ""]
    out.append(" · ".join(f"[{s.title.split(' (')[0]}](#{s.id})" for s in doc.sections))
    out.append("")
    for s in doc.sections:
        out += [f'<a id="{s.id}"></a>', "", f"## {s.title}", ""]
        for b in s.blocks:
            if isinstance(b, str):
                if b:
                    out += [b, ""]
            elif isinstance(b, Table):
                hdr = [h or " " for h in b.headers]
                out.append("| " + " | ".join(_md_escape(h) for h in hdr) + " |")
                out.append("|" + "|".join("---" for _ in hdr) + "|")
                for r in b.rows:
                    cells = [f"[{_md_escape(c.text)}]({c.href})" if c.href else _md_escape(c.text) for c in r]
                    out.append("| " + " | ".join(cells) + " |")
                if b.caption:
                    out += ["", f"*{b.caption}*"]
                out.append("")
            elif isinstance(b, Image):
                out += [f"![{b.alt}]({b.file})", ""]
            elif isinstance(b, list):
                out += [f"- {x}" for x in b] + [""]
    out += ["## Numbers (machine-readable)", "", "```json",
            jsonio.dumps(doc.numbers, indent=1, allow_nan=False, default=str), "```", ""]
    return "\n".join(out)
