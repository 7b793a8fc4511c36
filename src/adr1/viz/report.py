"""A small, dependency-free HTML report: sections of text, tables and figures in one ``index.html``.

The report is one self-contained file (inline CSS, no scripts, no external fonts) with a
header (title and ``meta`` such as seed, command, date, elapsed time), a box of ``warnings``
when there are any, a table of contents and nested sections. Figures (PNG, GIF, JPEG) are
*embedded* as ``data:`` URIs, so the page opens anywhere on its own (copied, mailed, attached);
a figure inside the report's folder also names its file there. Every piece of text is
HTML-escaped (:func:`html.escape`), so captions and cell values are shown literally.

Build a report from :class:`Section` objects holding :class:`Table` and :class:`Figure`
objects and write it with :func:`write_html_report`. Tables are :class:`adr1.table.Table`
objects (re-exported here), the same that render result tables as Markdown for ``docs/``.
"""

from __future__ import annotations

import base64
import html
import os
import re
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from adr1.io.atomic import atomic_write_bytes
from adr1.table import NOT_AVAILABLE, Cell, Column, Table, rows_from_results

IMAGE_SUFFIXES = (".png", ".gif", ".jpg", ".jpeg")
_MIME = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}
FIGURE_MAX_WIDTH_PX = 760
"""The widest a figure is shown (it shrinks with the page)."""
_RESERVED_IDS = frozenset({"top", "contents"})
__all__ = ["NOT_AVAILABLE", "Cell", "Column", "Figure", "Section", "Table", "render_html", "rows_from_results", "write_html_report"]


@dataclass
class Figure:
    """A picture file (PNG, GIF or JPEG) and its caption.

    ``path`` is absolute or relative to the report's folder.
    """

    path: Path
    caption: str

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        if self.path.suffix.lower() not in IMAGE_SUFFIXES:
            raise ValueError(
                f"figure {self.path}: the report shows {', '.join(IMAGE_SUFFIXES)} files, "
                f"not {self.path.suffix or 'files without a suffix'}"
            )


@dataclass
class Section:
    """A titled part of a report: ``text`` (plain text; blank lines separate paragraphs, a
    single newline breaks a line), then its ``tables``, its ``figures`` (in a grid) and its
    ``subsections``."""

    title: str
    text: str = ""
    tables: list[Table] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    subsections: list[Section] = field(default_factory=list)


# --------------------------------------------------------------------------- rendering


def _image_size(path: Path) -> tuple[int, int] | None:
    """``(width, height)`` in pixels from a PNG or GIF header (``None`` for JPEG); errors name the file."""
    with path.open("rb") as f:
        head = f.read(26)
    suffix = path.suffix.lower()
    if suffix == ".png":
        if head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
            raise ValueError(f"figure {path}: not a PNG file")
        return struct.unpack(">II", head[16:24])
    if suffix == ".gif":
        if head[:6] not in (b"GIF87a", b"GIF89a"):
            raise ValueError(f"figure {path}: not a GIF file")
        return struct.unpack("<HH", head[6:10])
    if head[:3] != b"\xff\xd8\xff":
        raise ValueError(f"figure {path}: not a JPEG file")
    return None


def _figure_source(figure: Figure, folder: Path) -> tuple[str, tuple[int, int] | None, str | None]:
    """The figure as a ``data:`` URI, its pixel size, and its path relative to the report folder (``None`` outside it)."""
    path = (figure.path if figure.path.is_absolute() else folder / figure.path).resolve()
    if not path.is_file():
        raise FileNotFoundError(f"figure {figure.path}: no such file ({path}) for the report in {folder}")
    size = _image_size(path)
    try:
        relative: str | None = path.relative_to(folder.resolve()).as_posix()
    except ValueError:
        relative = None
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f"data:{_MIME[path.suffix.lower()]};base64,{data}", size, relative


class _Anchors:
    """Unique ``id`` values from titles: ``results``, ``results-2``, ..."""

    def __init__(self) -> None:
        self.used: set[str] = set(_RESERVED_IDS)

    def make(self, title: str) -> str:
        base = re.sub(r"[^a-z0-9]+", "-", title.lower()).strip("-") or "section"
        anchor, n = base, 1
        while anchor in self.used:
            n += 1
            anchor = f"{base}-{n}"
        self.used.add(anchor)
        return anchor


def _esc(text: object) -> str:
    return html.escape(str(text), quote=True)


def _paragraphs(text: str) -> str:
    blocks = [b.strip() for b in re.split(r"\n\s*\n", text.strip())] if text.strip() else []
    return "".join("<p>" + "<br>\n".join(_esc(line) for line in b.splitlines()) + "</p>\n" for b in blocks)


def _table_html(table: Table) -> str:
    best = {table.columns.index(c): table.best_rows(c) for c in table.highlight or {}}
    parts = ['<div class="table-wrap"><table>\n']
    if table.caption:
        parts.append(f"<caption>{_esc(table.caption)}</caption>\n")
    head = []
    for c, name in enumerate(table.columns):
        mark = ""
        if c in best:
            mark = ' <span class="dir">' + ("↑" if table.highlight[name] == "higher" else "↓") + "</span>"  # type: ignore[index]
        head.append(f"<th>{_esc(name)}{mark}</th>")
    parts.append("<thead><tr>" + "".join(head) + "</tr></thead>\n<tbody>\n")
    for row, shown in zip(table.rows, table.shown_rows()):
        cells = []
        for cell, (shown_text, bold) in zip(row, shown):
            text = f"<strong>{_esc(shown_text)}</strong>" if bold else _esc(shown_text)
            numeric = isinstance(cell, (int, float)) and not isinstance(cell, bool)
            cells.append(f'<td class="num">{text}</td>' if numeric or cell is None else f"<td>{text}</td>")
        parts.append("<tr>" + "".join(cells) + "</tr>\n")
    parts.append("</tbody></table></div>\n")
    if best:
        parts.append('<p class="note">Bold: the best value of a column (↑ higher is better, ↓ lower is better).</p>\n')
    return "".join(parts)


def _figure_html(figure: Figure, folder: Path) -> str:
    src, size, relative = _figure_source(figure, folder)
    dims = f' width="{size[0]}" height="{size[1]}"' if size else ""
    caption = _esc(figure.caption)
    where = f' <span class="file">({_esc(relative)})</span>' if relative else ""
    return f'<figure><img src="{src}" alt="{caption}"{dims}><figcaption>{caption}{where}</figcaption></figure>\n'


def _warnings_html(warnings: Sequence[str]) -> str:
    if not warnings:
        return ""
    items = "".join(f"<li>{_esc(w)}</li>" for w in warnings)
    return f'<div class="warnings" role="alert"><strong>Warnings ({len(warnings)})</strong><ul>{items}</ul></div>\n'


def _section_html(section: Section, level: int, anchor: str, anchors: dict[int, str], folder: Path) -> str:
    h = min(level, 6)
    parts = [
        f'<section id="{anchor}">\n<h{h}>{_esc(section.title)} <a class="anchor" href="#{anchor}">#</a></h{h}>\n',
        _paragraphs(section.text),
    ]
    parts.extend(_table_html(t) for t in section.tables)
    if section.figures:
        parts.append('<div class="figures">\n' + "".join(_figure_html(f, folder) for f in section.figures) + "</div>\n")
    parts.extend(_section_html(sub, level + 1, anchors[id(sub)], anchors, folder) for sub in section.subsections)
    parts.append("</section>\n")
    return "".join(parts)


def _assign_anchors(sections: Sequence[Section], maker: _Anchors, out: dict[int, str]) -> None:
    for s in sections:
        if not isinstance(s, Section):
            raise TypeError(f"report sections must be Section objects, got {type(s).__name__}")
        for items, kind in ((s.tables, Table), (s.figures, Figure)):
            bad = [type(i).__name__ for i in items if not isinstance(i, kind)]
            if bad:
                raise TypeError(f"section {s.title!r}: {kind.__name__.lower()}s must be {kind.__name__} objects, got {bad}")
        if id(s) in out:
            raise ValueError(f"section {s.title!r} appears twice in the report")
        out[id(s)] = maker.make(s.title)
        _assign_anchors(s.subsections, maker, out)


def _toc_html(sections: Sequence[Section], anchors: dict[int, str]) -> str:
    if not sections:
        return ""
    items = [f'<li><a href="#{anchors[id(s)]}">{_esc(s.title)}</a>{_toc_html(s.subsections, anchors)}</li>' for s in sections]
    return "<ol>" + "".join(items) + "</ol>"


_CSS = f"""
:root {{ --fg: #1f2328; --muted: #59636e; --line: #d1d9e0; --stripe: #f6f8fa; --accent: #0b5cad; }}
* {{ box-sizing: border-box; }}
body {{ margin: 0; color: var(--fg); background: #fff; font: 16px/1.55 system-ui, -apple-system, "Segoe UI",
  Roboto, "Helvetica Neue", Arial, sans-serif; }}
main {{ max-width: 1180px; margin: 0 auto; padding: 24px 28px 64px; }}
header {{ border-bottom: 2px solid var(--line); margin-bottom: 20px; padding-bottom: 12px; }}
h1 {{ font-size: 1.9rem; margin: 0 0 10px; }}
h2 {{ font-size: 1.45rem; margin: 40px 0 10px; padding-bottom: 4px; border-bottom: 1px solid var(--line); }}
h3 {{ font-size: 1.2rem; margin: 28px 0 8px; }}
h4, h5, h6 {{ font-size: 1.05rem; margin: 22px 0 6px; }}
a {{ color: var(--accent); text-decoration: none; }}
a:hover {{ text-decoration: underline; }}
a.anchor {{ color: var(--line); font-weight: normal; margin-left: 4px; }}
dl.meta {{ display: grid; grid-template-columns: max-content 1fr; gap: 2px 16px; margin: 0; font-size: 0.92rem; }}
dl.meta dt {{ color: var(--muted); }}
dl.meta dd {{ margin: 0; font-family: ui-monospace, SFMono-Regular, Menlo, Consolas, monospace; word-break: break-word; }}
nav.toc {{ background: var(--stripe); border: 1px solid var(--line); border-radius: 6px; padding: 10px 18px;
  margin-bottom: 8px; font-size: 0.95rem; }}
nav.toc h2 {{ font-size: 1rem; margin: 0 0 4px; border: 0; padding: 0; }}
nav.toc ol {{ margin: 0; padding-left: 22px; }}
.table-wrap {{ overflow-x: auto; margin: 12px 0; }}
table {{ border-collapse: collapse; font-size: 0.93rem; font-variant-numeric: tabular-nums; }}
caption {{ caption-side: top; text-align: left; color: var(--muted); padding: 0 0 6px; }}
th, td {{ border: 1px solid var(--line); padding: 5px 11px; text-align: left; white-space: nowrap; }}
th {{ background: #eef1f4; font-weight: 600; }}
td.num {{ text-align: right; }}
tbody tr:nth-child(even) {{ background: var(--stripe); }}
tbody tr:hover {{ background: #e8f0fb; }}
.dir {{ color: var(--muted); font-weight: normal; }}
p.note {{ color: var(--muted); font-size: 0.85rem; margin-top: -4px; }}
.figures {{ display: grid; grid-template-columns: repeat(auto-fill, minmax(min(100%, 420px), 1fr)); gap: 18px;
  align-items: start; margin: 14px 0; }}
figure {{ margin: 0; border: 1px solid var(--line); border-radius: 6px; padding: 8px; background: #fff; }}
figure img {{ display: block; width: 100%; max-width: {FIGURE_MAX_WIDTH_PX}px; height: auto; margin: 0 auto; }}
figcaption {{ color: var(--muted); font-size: 0.88rem; margin-top: 6px; }}
figcaption .file {{ font-family: ui-monospace, SFMono-Regular, Menlo, Consolas, monospace; font-size: 0.8rem; }}
.warnings {{ background: #fff4e5; border: 1px solid #d4a72c; border-left: 6px solid #bf8700; border-radius: 6px;
  padding: 10px 18px; margin: 0 0 16px; }}
.warnings ul {{ margin: 6px 0 0; padding-left: 22px; }}
footer {{ margin-top: 48px; color: var(--muted); font-size: 0.85rem; }}
"""


def render_html(
    title: str, sections: Sequence[Section], folder: Path, meta: Mapping[str, str] | None = None, warnings: Sequence[str] = ()
) -> str:
    """The report's HTML text: figures embedded (paths relative to ``folder``, the report's), ``warnings`` boxed above the contents."""
    anchors: dict[int, str] = {}
    _assign_anchors(sections, _Anchors(), anchors)
    body = "".join(_section_html(s, 2, anchors[id(s)], anchors, folder) for s in sections)
    meta_html = ""
    if meta:
        meta_html = '<dl class="meta">' + "".join(f"<dt>{_esc(k)}</dt><dd>{_esc(v)}</dd>" for k, v in meta.items()) + "</dl>\n"
    toc = f'<nav class="toc" id="contents"><h2>Contents</h2>{_toc_html(sections, anchors)}</nav>\n' if sections else ""
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f'<title>{_esc(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n<main id="top">\n'
        f"<header><h1>{_esc(title)}</h1>\n{meta_html}</header>\n{_warnings_html(warnings)}{toc}{body}"
        '<footer>Written by adr1 · <a href="#top">back to top</a></footer>\n</main>\n</body>\n</html>\n'
    )


def write_html_report(
    path: str | os.PathLike[str],
    title: str,
    sections: Sequence[Section],
    meta: Mapping[str, str] | None = None,
    warnings: Sequence[str] = (),
) -> Path:
    """Write the report to ``path`` (an ``.html`` file, usually ``<folder>/index.html``) atomically; returns it.

    Every figure must already exist (errors name the file); nothing is written if one does not.
    ``warnings`` (plain text, one per item) are shown in a box at the top of the page.
    """
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"report {path}: the file name must end in .html")
    if path.is_dir():
        raise ValueError(f"report {path}: is a folder; give the file, for example {path / 'index.html'}")
    text = render_html(title, sections, path.parent, meta, warnings)
    atomic_write_bytes(path, text.encode("utf-8"))
    return path
