"""Shared CLI output helpers: JSON for scripts, rich tables for people."""

from __future__ import annotations

import json
from typing import Any

from rich.console import Console
from rich.table import Table

from lapkit.fileio import jsonable

console = Console()


def print_json(data: dict[str, Any]) -> None:
    """One JSON object on stdout (NaN/inf become null)."""
    print(json.dumps(jsonable(data), indent=2, sort_keys=False))


def key_value_table(title: str, rows: list[tuple[str, str]]) -> Table:
    """A two-column table."""
    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column("quantity", style="bold")
    table.add_column("value", justify="right")
    for key, value in rows:
        table.add_row(key, value)
    return table
