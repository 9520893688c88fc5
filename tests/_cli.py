"""Calling lapkit's console entry point in the test process."""

from __future__ import annotations

import contextlib
import io
import sys


def run_main_output(*args) -> tuple[int, str, str]:
    """``lapkit ARGS...`` through :func:`lapkit.cli.main` in this process (fast for refusals
    that come before any work): ``(exit code, stdout, stderr)``."""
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


def run_main(*args) -> tuple[int, str]:
    """As :func:`run_main_output`, without stdout: ``(exit code, stderr)``."""
    code, _, err = run_main_output(*args)
    return code, err
