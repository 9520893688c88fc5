"""Shared fixtures."""

from __future__ import annotations

import pytest

from lapkit.vehicle import load_preset


@pytest.fixture(scope="session")
def lc500():
    """The shipped LC 500 preset."""
    return load_preset("lc500")


@pytest.fixture(scope="session")
def lc500_no_resistance(lc500):
    """LC 500 without drag and rolling resistance: the paper's model exactly."""
    return lc500.replace(resistance__drag_area_m2=0.0, resistance__rolling_resistance=0.0)
