"""A :class:`~lapkit.report.content.Report` as one self-contained HTML file (figures inline
as base64 PNG, tables as HTML tables, no network fetch) and as an A4 multi-page PDF
(matplotlib's PdfPages: a page per table group and per figure, each with its title)."""

from __future__ import annotations

import base64
import io
from pathlib import Path

from lapkit.report.content import Report
from lapkit.report.figures.style import A4_LANDSCAPE_IN, FigureItem
from lapkit.report.tables import Table

HTML_DPI = 90  #: PNG resolution of the HTML's figures (A4 landscape → 1052 × 744 px)
ROWS_PER_PAGE = 24  #: table rows on one PDF page before the table continues on the next


def _png(figure, dpi: int) -> tuple[str, int, int]:
    buf = io.BytesIO()
    figure.savefig(buf, format="png", dpi=dpi)
    w, h = (round(v * dpi) for v in figure.get_size_inches())
    return base64.b64encode(buf.getvalue()).decode("ascii"), w, h


def html_text(report: Report) -> str:
    """The report's HTML page."""
    from jinja2 import Environment, PackageLoader, select_autoescape

    env = Environment(loader=PackageLoader("lapkit.report", "templates"),
                      autoescape=select_autoescape(["html", "j2"]))
    sections = []
    for section in report.sections:
        items = []
        for item in section.items:
            if isinstance(item, Table):
                items.append({"kind": "table", "table": item})
            elif isinstance(item, FigureItem):
                png, w, h = _png(item.figure, HTML_DPI)
                items.append({"kind": "figure", "figure": item, "png": png, "width": w,
                              "height": h})
            else:
                items.append({"kind": "note", "text": str(item)})
        sections.append({"title": section.title, "key": section.key, "parts": items})
    view = {"title": report.title, "subtitle": report.subtitle, "inputs": report.inputs,
            "sections": sections}
    return env.get_template("report.html.j2").render(report=view)


def pdf_page_titles(report: Report) -> list[str]:
    """The PDF's page titles, in order (what :func:`write_pdf` puts at the top of each)."""
    return [title for title, _ in _pdf_pages(report)]


def _pdf_pages(report: Report) -> list[tuple[str, object]]:
    pages: list[tuple[str, object]] = [(report.title, None)]
    for section in report.sections:
        tables = [i for i in section.items if isinstance(i, Table)]
        notes = [i for i in section.items if isinstance(i, str)]
        rows = [(t, chunk) for t in tables
                for chunk in range(0, max(len(t.rows), 1), ROWS_PER_PAGE)]
        if tables or (notes and not any(isinstance(i, FigureItem) for i in section.items)):
            pages.append((f"{section.title}: tables" if any(
                isinstance(i, FigureItem) for i in section.items) else section.title,
                ("tables", rows, notes)))
        for item in section.items:
            if isinstance(item, FigureItem):
                pages.append((item.title, item))
    return pages


def _table_page(title: str, rows, notes: list[str]):
    from matplotlib.figure import Figure

    fig = Figure(figsize=A4_LANDSCAPE_IN)
    fig.suptitle(title, fontsize=14, x=0.03, ha="left")
    y = 0.90
    for table, start in rows:
        chunk = table.text_rows()[start:start + ROWS_PER_PAGE]
        label = table.title + (f" (rows {start + 1}–{start + len(chunk)})" if start else "")
        fig.text(0.03, y, label, fontsize=11, weight="bold", va="top")
        height = 0.032 * (len(chunk) + 1)
        ax = fig.add_axes((0.03, y - 0.025 - height, 0.94, height))
        ax.axis("off")
        if chunk:
            t = ax.table(cellText=chunk, colLabels=table.columns, loc="upper left",
                         cellLoc="right", colLoc="right")
            t.auto_set_font_size(False)
            t.set_fontsize(8)
            t.auto_set_column_width(list(range(len(table.columns))))
        y -= height + 0.07
        if table.note:
            fig.text(0.03, y + 0.035, table.note, fontsize=8, style="italic", va="top",
                     wrap=True)
            y -= 0.03
    for text in notes:
        fig.text(0.03, y, text, fontsize=9, style="italic", va="top", wrap=True)
        y -= 0.05
    return fig


def _title_page(report: Report):
    from matplotlib.figure import Figure

    fig = Figure(figsize=A4_LANDSCAPE_IN)
    fig.text(0.06, 0.85, report.title, fontsize=22, weight="bold")
    fig.text(0.06, 0.80, report.subtitle, fontsize=12, color="0.3")
    y = 0.70
    for name, value in report.inputs:
        fig.text(0.06, y, name, fontsize=10, weight="bold")
        fig.text(0.30, y, value, fontsize=10)
        y -= 0.04
    fig.text(0.06, max(y - 0.04, 0.05), "Contents: " + " · ".join(
        s.title for s in report.sections), fontsize=10, color="0.3", wrap=True)
    return fig


def write_pdf(report: Report, path: Path) -> int:
    """Write the PDF to ``path``; returns the number of pages."""
    from matplotlib.backends.backend_pdf import PdfPages

    pages = _pdf_pages(report)
    with PdfPages(path, metadata={"Title": report.title, "Creator": "lapkit"}) as pdf:
        for title, content in pages:
            if content is None:
                fig = _title_page(report)
            elif isinstance(content, FigureItem):
                fig = content.figure
                fig.suptitle(title, fontsize=14, x=0.01, ha="left")
            else:
                _, rows, notes = content
                fig = _table_page(title, rows, notes)
            pdf.savefig(fig)
            if isinstance(content, FigureItem):
                fig.suptitle("")
    return len(pages)


def write_html(report: Report, path: Path) -> None:
    Path(path).write_text(html_text(report), encoding="utf-8")
