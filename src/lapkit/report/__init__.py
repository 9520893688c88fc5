"""``lapkit report``: HTML and PDF reports of sessions, their replays and a reference.

``load_runs`` pairs the inputs, ``build_report`` makes the content (tables and matplotlib
figures), ``write_report`` writes one self-contained HTML page and an A4 PDF.
"""

from lapkit.report.content import Report, Section, build_report
from lapkit.report.inputs import ReplayOutputs, ReportRun, load_reference, load_runs
from lapkit.report.output import check_report_outputs, write_report

__all__ = ["ReplayOutputs", "Report", "ReportRun", "Section", "build_report",
           "check_report_outputs", "load_reference", "load_runs", "write_report"]
