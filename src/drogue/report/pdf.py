"""The report as PDF pages, every one A4 landscape: the summary first, then every figure with its title and
caption on its own page, then every table, as many pages as it needs (a wide one in groups of columns, its
first column on each; one with long text as records), nothing cut.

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

from drogue.report.tables import ReportTable, header_words, summary_display

if TYPE_CHECKING:
    from drogue.report.tables import Report, ReportFigure, ReportTable

PAGE_IN = (11.69, 8.27)  # A4 landscape, inches
MARGIN_IN = 0.35
#: The longest text a table's cell holds on a PDF page; a table with longer goes on record pages.
TEXT_CELL_CHARS = 40
#: The smallest type a table page is set in, pt: a table wider than that splits into groups of columns.
MIN_TABLE_PT = 6.5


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
            for page in record_pages(t) if t.records or _long_text(t) else _table_pages(t):
                pdf.savefig(page)
    return buffer.getvalue()


@contextlib.contextmanager
def figure_page(f: ReportFigure) -> Iterator[tuple[Figure, Text, Text]]:
    """The figure laid out as its PDF page for a while: an A4 landscape page, its title in a band above the figure
    and its caption in a band below, the figure laid out again inside what is left, so that neither overlaps its
    own title, axes or legend. Yields (figure, title, caption); the figure is as it was afterwards."""
    figure = f.figure
    width_in, height_in = figure.get_size_inches()
    page_w, page_h = PAGE_IN
    caption = textwrap.wrap(f.caption, width=int((page_w - 2 * MARGIN_IN) * 72 / (0.56 * 7.5)))  # 7.5 pt sans: about 0.56 em a character
    top_in, bottom_in = MARGIN_IN + 0.35, MARGIN_IN + 0.16 * len(caption)
    figure.set_size_inches(page_w, page_h)
    rect = (MARGIN_IN / page_w, bottom_in / page_h, 1 - 2 * MARGIN_IN / page_w, 1 - (top_in + bottom_in) / page_h)
    figure.set_layout_engine("constrained", rect=rect)
    title = figure.text(MARGIN_IN / page_w, 1 - MARGIN_IN / page_h, f.title, fontsize=11, fontweight="bold", va="top")
    text = figure.text(MARGIN_IN / page_w, (bottom_in - 0.1) / page_h, "\n".join(caption), fontsize=7.5, va="top", linespacing=1.35)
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
    if report.flight:
        lines.append((report.flight, {"size": 10}))
    if report.headline:
        lines.append(("Headline", {"weight": "bold", "size": 10.5}))
        for sentence in report.headline:
            lines += [(text, {"size": 8.5}) for text in textwrap.wrap(sentence, 130, subsequent_indent="  ")]
    if report.summary is not None:
        lines.append(("Summary", {"weight": "bold", "size": 10.5}))
        for note in report.notes[1:]:
            lines += [(text, {}) for text in textwrap.wrap(note, width, initial_indent="- ", subsequent_indent="  ")]

        shown = ReportTable("summary", report.summary.title, summary_display(report.summary))
        rows = _table_lines(shown)
        size = min(7.5, (PAGE_IN[0] - 2 * MARGIN_IN) * 72 / (0.602 * max(len(r) for r in rows)))  # the widest row fits
        lines += [(text, {"family": "monospace", "size": size}) for text in rows]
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


def _table_lines(table: ReportTable) -> list[str]:
    """A small table as monospace lines (headers in words, wrapped between them; numbers to 4 significant
    digits), for a text page."""
    frame = table.frame
    cells = {c: [("" if not np.isfinite(v) else f"{v:.4g}") if isinstance(v, float) else str(v) for v in frame[c]] for c in frame.columns}
    headers = [_wrap(header_words(str(c)), max([10] + [len(v) for v in cells[c]])) for c in frame.columns]
    widths = [max([len(line) for line in h] + [len(v) for v in cells[c]]) for c, h in zip(frame.columns, headers)]
    depth = max((len(h) for h in headers), default=1)
    out = ["  ".join((h[level] if level < len(h) else "").rjust(w) for h, w in zip(headers, widths)) for level in range(depth)]
    return out + ["  ".join(cells[c][i].rjust(w) for c, w in zip(frame.columns, widths)) for i in range(len(frame))]


def record_pages(table: ReportTable) -> list[Figure]:
    """A table of records (the provenance) as ``field: value`` blocks, long values wrapped, nothing cut."""
    width = 140
    lines: list[tuple[str, dict]] = [(table.title, {"weight": "bold", "size": 11})]
    if table.caption:
        lines += [(text, {}) for text in textwrap.wrap(table.caption, width)]
    columns = [header_words(str(c)) for c in table.frame.columns]
    key_width = max(len(c) for c in columns) + 2
    for row in table.frame.itertuples(index=False):
        lines.append(("", {}))
        for name, value in zip(columns, row):
            value = "" if isinstance(value, float) and not np.isfinite(value) else str(value)
            wrapped = textwrap.wrap(value, width - key_width, break_long_words=True, break_on_hyphens=False) or [""]
            lines.append((f"{name + ':':<{key_width}}{wrapped[0]}", {"family": "monospace"}))
            lines += [(" " * key_width + more, {"family": "monospace"}) for more in wrapped[1:]]
    return _text_pages(lines)


def _long_text(table: ReportTable, width: int = TEXT_CELL_CHARS) -> bool:
    """Whether a table holds text longer than a cell shows (it goes on record pages, whole)."""
    return any(isinstance(v, str) and len(v) > width for c in table.frame.columns for v in table.frame[c])


def _wrap(header: str, width: int) -> list[str]:
    """A column header in lines of about ``width`` characters, broken between words only."""
    return textwrap.wrap(header, width=max(width, 4), break_long_words=False, break_on_hyphens=False) or [""]


def _table_pages(table: ReportTable, rows_per_page: int = 40) -> list[Figure]:
    """A table as PDF pages: one monospace line of text per row (a text object per cell would take 10x longer to
    draw), headers in words, the ``highlight`` columns' minimum and maximum cells shaded. A table too wide for
    the page at :data:`MIN_TABLE_PT` goes in groups of columns, each with the first column again."""
    frame = table.frame
    if not len(frame.columns):
        return _text_pages([(table.title, {"weight": "bold", "size": 11}), (table.caption, {}), ("(none)", {})])
    cells = {c: [("" if not np.isfinite(v) else f"{v:.4g}") if isinstance(v, float) else str(v) for v in frame[c]] for c in frame.columns}
    headers = {c: _wrap(header_words(str(c)), max([12] + [len(v) for v in cells[c]])) for c in frame.columns}
    widths = {c: max([len(line) for line in headers[c]] + [len(v) for v in cells[c]]) for c in frame.columns}
    fits = int((PAGE_IN[0] - 2 * MARGIN_IN) * 72 / (0.602 * MIN_TABLE_PT))  # characters across the page at the smallest type
    groups, group = [], []
    for column in frame.columns:
        if group and sum(widths[c] + 2 for c in [*group, column]) > fits:
            groups.append(group)
            group = [frame.columns[0]] if column != frame.columns[0] else []
        group.append(column)
    groups.append(group)
    pages = []
    for k, columns in enumerate(groups):
        part = f", columns {k + 1} of {len(groups)}" if len(groups) > 1 else ""
        for start in range(0, max(len(frame), 1), rows_per_page):
            stop = min(start + rows_per_page, len(frame))
            rows = f"rows {start + 1}-{stop} of {len(frame)}" if len(frame) > rows_per_page else ""
            more = f" ({', '.join(x for x in (rows, part.removeprefix(', ')) if x)})" if rows or part else ""
            pages.append(_table_page(table, columns, cells, headers, widths, range(start, stop), table.title + more))
    return pages


def _table_page(table: ReportTable, columns: list, cells: dict, headers: dict, widths: dict, rows: range, title: str) -> Figure:
    """One page of a table: the ``columns`` of the ``rows``, the highlighted extremes shaded."""
    from matplotlib.patches import Rectangle  # matplotlib's PDF parts at first use: only the PDF needs them

    frame = table.frame
    page_w, page_h = PAGE_IN
    gap = 2
    line_chars = sum(widths[c] for c in columns) + gap * max(len(columns) - 1, 0)
    size = min(8.0, (page_w - 2 * MARGIN_IN) * 72 / (0.602 * max(line_chars, 1)))  # DejaVu Sans Mono: 0.602 em per character
    char_w = 0.602 * size / 72 / page_w  # in figure fractions
    line_h = 1.35 * size / 72 / page_h
    offsets = np.concatenate([[0], np.cumsum(np.array([widths[c] for c in columns]) + gap)[:-1]])
    extremes = {}
    for column in table.highlight:
        if column in columns and frame[column].notna().any():
            values = frame[column].to_numpy(dtype=float)
            extremes[column] = (np.nanmin(values), np.nanmax(values))
    fig = Figure(figsize=PAGE_IN)
    x0 = MARGIN_IN / page_w
    fig.text(x0, 1 - MARGIN_IN / page_h, title, fontsize=11, weight="bold", va="top")
    y = 1 - (MARGIN_IN + 0.3) / page_h
    if table.caption:
        caption = textwrap.wrap(table.caption, width=int((page_w - 2 * MARGIN_IN) * 72 / (0.56 * 7.5)))
        fig.text(x0, y, "\n".join(caption), fontsize=7.5, va="top", linespacing=1.35)
        y -= (0.16 * len(caption) + 0.15) / page_h
    for level in range(max(len(headers[c]) for c in columns)):
        line = (" " * gap).join(headers[c][level].rjust(widths[c]) if level < len(headers[c]) else " " * widths[c] for c in columns)
        fig.text(x0, y, line, family="monospace", fontsize=size, weight="bold", va="top")
        y -= line_h
    for i in rows:
        for j, column in enumerate(columns):
            if column in extremes and frame[column].iloc[i] in extremes[column]:
                colour = "#fff176" if frame[column].iloc[i] == extremes[column][0] else "#a5d6a7"
                corner = (x0 + offsets[j] * char_w, y - line_h * 0.95)
                box = Rectangle(corner, widths[column] * char_w, line_h, transform=fig.transFigure, color=colour)
                fig.patches.append(box)
        fig.text(x0, y, (" " * gap).join(cells[c][i].rjust(widths[c]) for c in columns), family="monospace", fontsize=size, va="top")
        y -= line_h
    return fig
