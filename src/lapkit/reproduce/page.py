"""The reproduction page: one table of every finding beside the paper's number, then a
section per experiment (where it ran, its findings, its figures), as HTML (through
``lapkit report``'s writer) and Markdown (figures as PNG files beside it)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lapkit import __version__
from lapkit.report.content import Report, Section
from lapkit.report.figures.style import FigureItem
from lapkit.report.tables import Table
from lapkit.reproduce.metrics import Finding
from lapkit.reproduce.specs import TITLES, ExperimentId

COLUMNS = ["experiment", "quantity", "paper", "lapkit", "unit", "same sign", "ratio", "note"]
FORMATS = ["", "", "", ".3g", "", "", ".2f", ""]


@dataclass
class ExperimentPage:
    """One experiment's part of the page."""

    experiment: ExperimentId
    setup: list[str]  #: where and how it ran (sentences)
    findings: list[Finding]
    figures: list[FigureItem] = field(default_factory=list)


def _paper_cell(f: Finding) -> str | float | None:
    if f.paper is None:
        return None
    if f.sign_only:
        return "> 0" if f.paper > 0 else "< 0"
    return f"{f.paper:.3g}"


def _sign_cell(f: Finding) -> str:
    s = f.same_sign
    return "" if s is None else ("yes" if s else "no")


def findings_table(findings: list[Finding], title: str, key: str) -> Table:
    rows = [[f.experiment, f.quantity, _paper_cell(f), f.lapkit, f.unit,
             _sign_cell(f), f.ratio, f.note] for f in findings]
    return Table(title, COLUMNS, rows, FORMATS, key=key,
                 note="same sign: for a difference between two controllers, whether lapkit's "
                      "has the paper's sign. ratio: lapkit / paper.")


def build_page(parts: list[ExperimentPage], *, title: str, notes: list[str]) -> Report:
    everything = [f for p in parts for f in p.findings]
    summary = Section("Summary", "summary",
                      [*notes, findings_table(everything, "lapkit beside the paper", "all")])
    sections = [summary]
    for p in parts:
        e = p.experiment.value
        items = [*p.setup, findings_table(p.findings, f"{e} findings", e.lower()), *p.figures]
        sections.append(Section(f"{e}: {TITLES[p.experiment]}", e.lower(), items))
    return Report(title=title, subtitle=f"lapkit {__version__}",
                  inputs=[("experiments", ", ".join(p.experiment.value for p in parts))],
                  sections=sections)


def _md_cell(table: Table, i: int, j: int) -> str:
    text = table.cell_text(i, j)
    return text.replace("|", "\\|")


def markdown_text(report: Report, figure_dir: str) -> tuple[str, dict[str, FigureItem]]:
    """The page as Markdown; figures are referenced as ``figure_dir/KEY.png`` (returned to
    be written beside it)."""
    lines = [f"# {report.title}", "", report.subtitle, ""]
    figures: dict[str, FigureItem] = {}
    for section in report.sections:
        lines += [f"## {section.title}", ""]
        for item in section.items:
            if isinstance(item, Table):
                lines += [f"**{item.title}**", "", "| " + " | ".join(item.columns) + " |",
                          "|" + "---|" * len(item.columns)]
                for i, row in enumerate(item.rows):
                    cells = [_md_cell(item, i, j) for j in range(len(item.columns))]
                    sign = COLUMNS.index("same sign")
                    if row[sign] == "no":
                        cells[sign] = "**no**"
                    lines.append("| " + " | ".join(cells) + " |")
                lines += ["", f"*{item.note}*" if item.note else "", ""]
            elif isinstance(item, FigureItem):
                name = f"{figure_dir}/{item.key}.png"
                figures[name] = item
                lines += [f"![{item.title}]({name})", "", f"*{item.caption}*", ""]
            else:
                lines += [str(item), ""]
    return "\n".join(lines).rstrip() + "\n", figures


def write_markdown(report: Report, path: Path, *, force: bool) -> list[Path]:
    """``path`` (.md) and its figures in ``<stem>_figures/``, each written atomically."""
    from lapkit.fileio import atomic_path

    folder = f"{path.stem}_figures"
    text, figures = markdown_text(report, folder)
    written = []
    (path.parent / folder).mkdir(parents=True, exist_ok=True)
    for name, item in figures.items():
        target = path.parent / name
        with atomic_path(target, force=True) as tmp:
            item.figure.savefig(tmp, format="png", dpi=80)
        written.append(target)
    with atomic_path(path, force=force) as tmp:
        tmp.write_text(text)
    return [path, *written]
