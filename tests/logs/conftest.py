"""The console entry point run in this process, for the CLI's exit codes and one-line errors."""

from __future__ import annotations

import contextlib
import io
import sys

import pytest


def run_main(*args) -> tuple[int, str, str]:
    """``lapkit ARGS`` through :func:`lapkit.cli.main`: ``(exit code, stdout, stderr)``."""
    from lapkit.cli import main

    out, err = io.StringIO(), io.StringIO()
    argv = sys.argv
    sys.argv = ["lapkit", *map(str, args)]
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            main()
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    finally:
        sys.argv = argv
    return code, out.getvalue(), err.getvalue()


@pytest.fixture
def cli():
    return run_main
