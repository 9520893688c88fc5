"""Where a report goes: ``NAME.html`` and, with ``--pdf``, ``NAME.pdf`` beside it; both
checked before any work and written through a temporary file (never half-written)."""

from __future__ import annotations

import contextlib
from pathlib import Path

from lapkit.errors import InputError
from lapkit.fileio import atomic_path, check_writable
from lapkit.report.content import Report
from lapkit.report.render import write_html, write_pdf


def report_paths(path: str | Path, *, pdf: bool) -> dict[str, Path]:
    target = Path(path)
    if target.suffix.lower() != ".html":
        raise InputError("the report output must end in .html (the PDF is written beside "
                         "it with --pdf)", source=target)
    paths = {"html": target}
    if pdf:
        paths["pdf"] = target.with_suffix(".pdf")
    return paths


def check_report_outputs(path: str | Path, *, pdf: bool, force: bool) -> dict[str, Path]:
    """Refuse (before any work) an output that exists without ``force``."""
    paths = report_paths(path, pdf=pdf)
    for p in paths.values():
        check_writable(p, force=force)
    return paths


def write_report(report: Report, path: str | Path, *, pdf: bool = False,
                 force: bool = False) -> dict[str, Path]:
    """Write the HTML (and the PDF), all or nothing: both are rendered to temporary files
    first and renamed into place only when both succeeded. Returns the paths written."""
    paths = check_report_outputs(path, pdf=pdf, force=force)
    with contextlib.ExitStack() as stack:
        tmp_html = stack.enter_context(atomic_path(paths["html"], force=force))
        tmp_pdf = stack.enter_context(atomic_path(paths["pdf"], force=force)) if pdf else None
        write_html(report, tmp_html)
        if tmp_pdf is not None:
            write_pdf(report, tmp_pdf)
    return paths
