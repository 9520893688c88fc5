"""The in-process console entry point of tests/logs (exit codes and one-line errors)."""

from __future__ import annotations

import pytest

from tests.logs.conftest import run_main


@pytest.fixture
def cli():
    return run_main
