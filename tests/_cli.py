"""Calling lapkit's console entry point in the test process."""

from __future__ import annotations

import contextlib
import io
import sys


def run_main(*args) -> tuple[int, str]:
    """``lapkit ARGS...`` through :func:`lapkit.cli.main` in this process (fast for refusals
    that come before any work): ``(exit code, stderr)``."""
    from lapkit.cli import main

    err = io.StringIO()
    argv = sys.argv
    sys.argv = ["lapkit", *map(str, args)]
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            main()
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    finally:
        sys.argv = argv
    return code, err.getvalue()
