"""The report as PDF pages (A4 landscape): the summary first, then every figure with its title and
caption on its own page, then every table, as many pages as it needs.

Plain functions from a :class:`~drogue.report.tables.Report` to bytes; no file I/O.
"""

from __future__ import annotations

import contextlib
import io
import textwrap
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure
from matplotlib.text import Text

from drogue.report.tables import ReportTable, summary_display

if TYPE_CHECKING:
    from drogue.report.tables import Report, ReportFigure, ReportTable

PAGE_IN = (11.69, 8.27)  # A4 landscape, inches
MARGIN_IN = 0.35


def report_pdf(report: Report) -> bytes:
    """The report as PDF bytes."""
    from matplotlib.backends.backend_pdf import PdfPages  # matplotlib's PDF parts at first use: only the PDF needs them

    buffer = io.BytesIO()
    with PdfPages(buffer) as pdf:
        for page in front_pages(report):
            pdf.savefig(page)
        for f in report.figures:
            _save_figure_page(pdf, f)
        for t in report.tables:
            for page in record_pages(t) if t.records else _table_pages(t):
                pdf.savefig(page)
    return buffer.getvalue()


@contextlib.contextmanager
def figure_page(f: ReportFigure) -> Iterator[tuple[Figure, Text, Text]]:
    """The figure laid out as its PDF page for a while: its title in a band above it and its caption in a band
    below, the figure laid out again inside what is left, so that neither overlaps its own title, axes or
    legend. Yields (figure, title, caption); the figure is as it was afterwards."""
    figure = f.figure
    width_in, height_in = figure.get_size_inches()
    caption = textwrap.wrap(f.caption, width=int((width_in - 0.3) * 72 / (0.56 * 7.5)))  # 7.5 pt sans: about 0.56 em a character
    top_in, bottom_in = 0.45, 0.2 + 0.16 * len(caption)
    total = height_in + top_in + bottom_in
    figure.set_size_inches(width_in, total)
    figure.set_layout_engine("constrained", rect=(0, bottom_in / total, 1, height_in / total))
    title = figure.text(0.01, 1 - 0.12 / total, f.title, fontsize=11, fontweight="bold", va="top")
    text = figure.text(0.01, (bottom_in - 0.1) / total, "\n".join(caption), fontsize=7.5, va="top", linespacing=1.35)
    try:
        yield figure, title, text
    finally:
        title.remove()
        text.remove()
        figure.set_layout_engine("none")
        figure.set_size_inches(width_in, height_in)


def _save_figure_page(pdf, f: ReportFigure) -> None:
    with figure_page(f) as (figure, _, _):
        pdf.savefig(figure)


def front_pages(report: Report) -> list[Figure]:
    """The first page(s): the status, the summary's sentences and table, the inputs, the warnings."""
    width = 150  # characters of 7.5 pt monospace across the page
    lines: list[tuple[str, dict]] = [(report.status_line, {"weight": "bold", "color": "#b71c1c" if report.partial else "black", "size": 10.5})]
    lines.append((report.title, {"weight": "bold", "size": 13}))
    if report.summary is not None:
        lines.append(("Summary", {"weight": "bold", "size": 10.5}))
        for note in report.notes[1:]:
            lines += [(text, {}) for text in textwrap.wrap(note, width, initial_indent="- ", subsequent_indent="  ")]

        shown = ReportTable("summary", report.summary.title, summary_display(report.summary))
        lines += [(text, {"family": "monospace"}) for text in _table_lines(shown, width)]
    lines.append(("Inputs (key: what [role], file)", {"weight": "bold", "size": 10.5}))
    for s in report.sources:
        lines += [
            (text, {"family": "monospace"}) for text in textwrap.wrap(f"{s.key}: {s.label} [{s.role}], {s.path}", width, subsequent_indent="    ")
        ]
    if report.diagnosis:
        lines.append(("Diagnosis", {"weight": "bold", "size": 10.5}))
        lines += [(text, {}) for line in report.diagnosis for text in textwrap.wrap(line, width, initial_indent="- ", subsequent_indent="  ")]
    if report.warnings:
        lines.append(("Warnings", {"weight": "bold", "size": 10.5}))
        lines += [(text, {}) for w in report.warnings for text in textwrap.wrap(w, width, initial_indent="- ", subsequent_indent="  ")]
    return _text_pages(lines)


def _text_pages(lines: list[tuple[str, dict]], size: float = 7.5) -> list[Figure]:
    """Lines of text on as many pages as they need, top to bottom, each line's height from its own size."""
    pages, page, y = [], None, 0.0
    for text, style in lines:
        points = style.get("size", size)
        step = 1.45 * points / 72 / PAGE_IN[1]
        gap = 0.6 * step if style.get("weight") == "bold" else 0.0
        if page is None or y - step - gap < MARGIN_IN / PAGE_IN[1]:
            page = Figure(figsize=PAGE_IN)
            pages.append(page)
            y = 1 - MARGIN_IN / PAGE_IN[1]
        y -= step + gap
        page.text(
            MARGIN_IN / PAGE_IN[0],
            y,
            text,
            fontsize=points,
            va="baseline",
            fontweight=style.get("weight", "normal"),
            color=style.get("color", "black"),
            family=style.get("family", "sans-serif"),
        )
    return pages


def _table_lines(table: ReportTable, width: int) -> list[str]:
    """A small table as monospace lines (headers wrapped, numbers to 4 significant digits), for a text page."""
    frame = table.frame
    cells = {c: [("" if not np.isfinite(v) else f"{v:.4g}") if isinstance(v, float) else str(v) for v in frame[c]] for c in frame.columns}
    widths = [max([min(len(str(c)), 10)] + [len(v) for v in cells[c]]) for c in frame.columns]
    headers = [_wrap(str(c), w) for c, w in zip(frame.columns, widths)]
    depth = max((len(h) for h in headers), default=1)
    out = ["  ".join((h[level] if level < len(h) else "").rjust(w) for h, w in zip(headers, widths)) for level in range(depth)]
    out += ["  ".join(cells[c][i].rjust(w) for c, w in zip(frame.columns, widths)) for i in range(len(frame))]
    return [line if len(line) <= width * 1.4 else line[: int(width * 1.4) - 1] + "…" for line in out]


def record_pages(table: ReportTable) -> list[Figure]:
    """A table of records (the provenance) as ``field: value`` blocks, long values wrapped, nothing cut."""
    width = 140
    lines: list[tuple[str, dict]] = [(table.title, {"weight": "bold", "size": 11})]
    if table.caption:
        lines += [(text, {}) for text in textwrap.wrap(table.caption, width)]
    columns = list(table.frame.columns)
    key_width = max(len(str(c)) for c in columns) + 2
    for row in table.frame.itertuples(index=False):
        lines.append(("", {}))
        for name, value in zip(columns, row):
            value = "" if isinstance(value, float) and not np.isfinite(value) else str(value)
            wrapped = textwrap.wrap(value, width - key_width, break_long_words=True, break_on_hyphens=False) or [""]
            lines.append((f"{name + ':':<{key_width}}{wrapped[0]}", {"family": "monospace"}))
            lines += [(" " * key_width + more, {"family": "monospace"}) for more in wrapped[1:]]
    return _text_pages(lines)


def _shorten(text: str, width: int) -> str:
    """Text cut to ``width`` characters, the cut marked (a hash, a command line in a PDF cell)."""
    return text if len(text) <= width else text[: width - 1] + "…"


def _wrap(header: str, width: int) -> list[str]:
    """A column header broken into lines of at most ``width`` characters (at spaces where it can)."""
    return textwrap.wrap(header, width=max(width, 4), break_long_words=True) or [""]


def _table_pages(table: ReportTable, rows_per_page: int = 40) -> list[Figure]:
    """A table as PDF pages: one monospace line of text per row (a text object per cell would take
    10x longer to draw), with the ``highlight`` columns' minimum and maximum cells shaded."""
    from matplotlib.patches import Rectangle  # matplotlib's PDF parts at first use: only the PDF needs them

    frame = table.frame
    cells = {
        c: [("" if not np.isfinite(v) else f"{v:.4g}") if isinstance(v, float) else _shorten(str(v), 40) for v in frame[c]] for c in frame.columns
    }
    widths = [max([min(len(str(c)), 12)] + [len(v) for v in cells[c]]) for c in frame.columns]
    headers = [_wrap(str(c), w) for c, w in zip(frame.columns, widths)]
    widths = [max(w, max(len(line) for line in h)) for w, h in zip(widths, headers)]
    depth = max((len(h) for h in headers), default=1)
    gap = 2
    line_chars = sum(widths) + gap * max(len(widths) - 1, 0)
    page_w, page_h, margin = 11.69, 8.27, 0.35  # inches (A4 landscape)
    size = min(8.0, (page_w - 2 * margin) * 72 / (0.602 * max(line_chars, 1)))  # DejaVu Sans Mono: 0.602 em per character
    char_w = 0.602 * size / 72 / page_w  # in figure fractions
    line_h = 1.35 * size / 72 / page_h
    offsets = np.concatenate([[0], np.cumsum(np.array(widths) + gap)[:-1]]) if widths else np.empty(0)
    extremes = {}
    for column in table.highlight:
        if column in frame.columns and frame[column].notna().any():
            values = frame[column].to_numpy(dtype=float)
            extremes[column] = (np.nanmin(values), np.nanmax(values))
    pages = []
    for start in range(0, max(len(frame), 1), rows_per_page):
        stop = min(start + rows_per_page, len(frame))
        fig = Figure(figsize=(page_w, page_h))
        more = f" (rows {start + 1}-{stop} of {len(frame)})" if len(frame) > rows_per_page else ""
        fig.text(margin / page_w, 0.95, table.title + more, fontsize=11, weight="bold")
        if table.caption:
            fig.text(margin / page_w, 0.925, table.caption, fontsize=7.5, wrap=True, va="top")
        y = 0.87
        x0 = margin / page_w
        for level in range(depth):
            line = (" " * gap).join(h[level].rjust(w) if level < len(h) else " " * w for h, w in zip(headers, widths))
            fig.text(x0, y, line, family="monospace", fontsize=size, weight="bold", va="top")
            y -= line_h
        for i in range(start, stop):
            for j, column in enumerate(frame.columns):
                if column in extremes and frame[column].iloc[i] in extremes[column]:
                    colour = "#fff176" if frame[column].iloc[i] == extremes[column][0] else "#a5d6a7"
                    fig.patches.append(
                        Rectangle(
                            (x0 + offsets[j] * char_w, y - line_h * 0.95),
                            widths[j] * char_w,
                            line_h,
                            transform=fig.transFigure,
                            color=colour,
                            zorder=0,
                        )
                    )
            line = (" " * gap).join(cells[c][i].rjust(w) for c, w in zip(frame.columns, widths))
            fig.text(x0, y, line, family="monospace", fontsize=size, va="top")
            y -= line_h
        pages.append(fig)
    return pages
