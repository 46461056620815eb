"""A small report document that renders to Markdown and to one self-contained HTML page.

The report is a list of blocks (headings, paragraphs, tables, figures). Markdown refers to
figures by relative path; the HTML page embeds them as base64 data URIs so that it can be
mailed or archived as a single file (a figure added with ``embed=False``, too large for that, is shown
from its relative path: the page then needs the folder). Both files are written atomically.
"""

from __future__ import annotations

import base64
import html
import mimetypes
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence
from urllib.parse import quote

from sourceseek.io import atomic_write_text, md_cell

__all__ = ["Report"]


@dataclass
class _Heading:
    text: str
    level: int


@dataclass
class _Paragraph:
    text: str


@dataclass
class _Table:
    header: Sequence[str]
    rows: Sequence[Sequence[object]]
    caption: str = ""


@dataclass
class _Markdown:
    """Ready Markdown (headings, bullet lists, paragraphs, pipe tables), e.g. a table file written by
    another command; headings are demoted by ``shift`` levels."""

    text: str
    shift: int = 1


@dataclass
class _Figure:
    path: Path  # relative to the report's folder
    caption: str
    embed: bool = True  # False: the HTML page refers to the file by its relative path (a large GIF)


def _cell(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1e4 else f"{value:.0f}"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return "" if value is None else str(value)


@dataclass
class Report:
    """Blocks of a report; ``write(folder)`` makes ``report.md`` and ``report.html`` there."""

    title: str
    blocks: list = field(default_factory=list)

    def heading(self, text: str, level: int = 2) -> "Report":
        self.blocks.append(_Heading(text, level))
        return self

    def paragraph(self, text: str) -> "Report":
        self.blocks.append(_Paragraph(text))
        return self

    def table(self, header: Sequence[str], rows: Sequence[Sequence[object]], caption: str = "") -> "Report":
        self.blocks.append(_Table(list(header), [list(r) for r in rows], caption))
        return self

    def markdown(self, text: str, *, shift: int = 1) -> "Report":
        """Embed a Markdown document (its headings moved ``shift`` levels down)."""
        self.blocks.append(_Markdown(text, shift))
        return self

    def figure(self, path: str | Path, caption: str, *, embed: bool = True) -> "Report":
        """A figure file (``path`` relative to the report's folder); ``embed=False``: the HTML page shows and links
        it by that relative path instead of a data: URI (a file too large to embed, e.g. a camera GIF), so the
        page then needs the file beside it (it resolves wherever the folder is moved)."""
        self.blocks.append(_Figure(Path(path), caption, embed))
        return self

    # ------------------------------------------------------------------ rendering
    def to_markdown(self) -> str:
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            if isinstance(b, _Heading):
                out += [f"{'#' * b.level} {b.text}", ""]
            elif isinstance(b, _Paragraph):
                out += [b.text, ""]
            elif isinstance(b, _Table):
                if b.caption:
                    out += [f"*{b.caption}*", ""]
                out.append("| " + " | ".join(md_cell(h) for h in b.header) + " |")
                out.append("|" + "|".join("---" for _ in b.header) + "|")
                out += ["| " + " | ".join(md_cell(_cell(c)) for c in row) + " |" for row in b.rows]
                out.append("")
            elif isinstance(b, _Markdown):
                for line in b.text.splitlines():
                    out.append(("#" * b.shift + line) if line.startswith("#") else line)
                out.append("")
            elif isinstance(b, _Figure):
                out += [f"![{b.caption}]({b.path.as_posix()})", "", f"*{b.caption}*", ""]
        return "\n".join(out)

    def to_html(self, folder: Path) -> str:
        parts = [
            "<!DOCTYPE html><html><head><meta charset='utf-8'>",
            f"<title>{html.escape(self.title)}</title>",
            "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.45}"
            "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;"
            "text-align:right}th{background:#eee}img{max-width:100%}figcaption{font-style:italic}"
            ".wide{overflow-x:auto}</style>",
            "</head><body>",
            f"<h1>{html.escape(self.title)}</h1>",
        ]
        for b in self.blocks:
            if isinstance(b, _Heading):
                parts.append(f"<h{b.level}>{html.escape(b.text)}</h{b.level}>")
            elif isinstance(b, _Paragraph):
                parts.append(f"<p>{_inline(b.text)}</p>")
            elif isinstance(b, _Table):
                rows = "".join("<tr>" + "".join(f"<td>{_keep_units(html.escape(_cell(c)))}</td>" for c in row)
                               + "</tr>" for row in b.rows)
                head = "".join(f"<th>{html.escape(h)}</th>" for h in b.header)
                cap = f"<caption>{html.escape(b.caption)}</caption>" if b.caption else ""
                parts.append(_scrolled(f"<table>{cap}<tr>{head}</tr>{rows}</table>"))
            elif isinstance(b, _Markdown):
                parts.append(_markdown_to_html(b.text, b.shift))
            elif isinstance(b, _Figure):
                file = folder / b.path
                if file.is_file() and not b.embed:
                    src = html.escape(quote(b.path.as_posix()))
                    parts.append(
                        f"<figure><a href='{src}'><img src='{src}' alt='{html.escape(b.caption)}'></a>"
                        f"<figcaption>{html.escape(b.caption)}</figcaption></figure>"
                    )
                elif file.is_file():
                    mime = mimetypes.guess_type(file.name)[0] or "application/octet-stream"
                    data = base64.b64encode(file.read_bytes()).decode("ascii")
                    parts.append(
                        f"<figure><img src='data:{mime};base64,{data}' alt='{html.escape(b.caption)}'>"
                        f"<figcaption>{html.escape(b.caption)}</figcaption></figure>"
                    )
                else:
                    parts.append(f"<p><em>missing figure: {html.escape(str(b.path))}</em></p>")
        parts.append("</body></html>")
        return "\n".join(parts)

    def write(self, folder: str | Path) -> tuple[Path, Path]:
        """Write ``report.md`` and ``report.html`` into ``folder``; returns both paths."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        md, page = folder / "report.md", folder / "report.html"
        atomic_write_text(md, self.to_markdown())
        atomic_write_text(page, self.to_html(folder))
        return md, page


_CELL_SEP = re.compile(r"(?<!\\)\|")  # a | not escaped as \| (io.md_cell)


def _row_cells(line: str) -> list[str]:
    """The cells of a pipe-table row; ``\\|`` is a ``|`` inside a cell."""
    s = line.strip()
    s = s[1:] if s.startswith("|") else s
    s = s[:-1] if s.endswith("|") and not s.endswith("\\|") else s
    return [c.strip().replace("\\|", "|") for c in _CELL_SEP.split(s)]


def _scrolled(table: str) -> str:
    """A table in a box that scrolls sideways when it is wider than the page's text column (Table 1's 25 regime
    columns), so that the page itself does not."""
    return f"<div class='wide'>{table}</div>"


_BEFORE_PERCENT = re.compile(r"(?<=[0-9\])]) (?=%)")


def _keep_units(cell_html: str) -> str:
    """A table cell's HTML with a no-break space between a figure and its ``%`` (``2.50 %``, ``[0.00, 60.24] %``),
    so that a narrow column does not wrap the ``%`` onto a line of its own."""
    return _BEFORE_PERCENT.sub("&nbsp;", cell_html)


_CODE = re.compile(r"`([^`]+)`")
_BOLD = re.compile(r"\*\*(?=\S)(.+?)(?<=\S)\*\*")


def _inline(text: str) -> str:
    """Escaped HTML of one line of prose with the inline Markdown our commands write: `` `code` `` and ``**bold**``
    (a code span's text is shown as written)."""
    out, pos = [], 0
    for m in _CODE.finditer(text):
        out += [_bold(text[pos:m.start()]), f"<code>{html.escape(m.group(1))}</code>"]
        pos = m.end()
    out.append(_bold(text[pos:]))
    return "".join(out)


def _bold(text: str) -> str:
    return _BOLD.sub(lambda m: f"<strong>{m.group(1)}</strong>", html.escape(text))


def _markdown_to_html(text: str, shift: int) -> str:
    """The subset of Markdown our commands write: ATX headings, "- " bullets, pipe tables (``\\|`` a ``|`` in a
    cell), paragraphs, and inline `` `code` `` and ``**bold**`` (:func:`_inline`)."""
    out: list[str] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].rstrip()
        if not line.strip():
            i += 1
        elif line.startswith("#"):
            level = min(6, len(line) - len(line.lstrip("#")) + shift)
            out.append(f"<h{level}>{_inline(line.lstrip('#').strip())}</h{level}>")
            i += 1
        elif line.lstrip().startswith("|"):
            rows = []
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                rows.append(_row_cells(lines[i]))
                i += 1
            body = [r for r in rows[1:] if not all(set(c) <= set("-: ") for c in r)]
            head = "".join(f"<th>{_inline(c)}</th>" for c in rows[0])
            trs = "".join("<tr>" + "".join(f"<td>{_keep_units(_inline(c))}</td>" for c in r) + "</tr>" for r in body)
            out.append(_scrolled(f"<table><tr>{head}</tr>{trs}</table>"))
        elif line.lstrip().startswith("- "):
            items = []
            while i < len(lines) and lines[i].lstrip().startswith("- "):
                items.append(f"<li>{_inline(lines[i].lstrip()[2:])}</li>")
                i += 1
            out.append("<ul>" + "".join(items) + "</ul>")
        else:
            para = []
            while i < len(lines) and lines[i].strip() and not lines[i].lstrip().startswith(("#", "|", "- ")):
                para.append(lines[i].strip())
                i += 1
            out.append(f"<p>{_inline(' '.join(para))}</p>")
    return "\n".join(out)
