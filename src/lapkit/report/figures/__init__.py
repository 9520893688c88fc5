"""The report's figures, each a function of the loaded runs returning a FigureItem."""

from lapkit.report.figures.along_s import (
    friction_along_s,
    inputs_along_s,
    states_along_s,
    time_delta_along_s,
)
from lapkit.report.figures.gg import gg_diagram
from lapkit.report.figures.maps import track_maps
from lapkit.report.figures.solves import solve_times
from lapkit.report.figures.style import FigureItem

__all__ = ["FigureItem", "friction_along_s", "gg_diagram", "inputs_along_s", "solve_times",
           "states_along_s", "time_delta_along_s", "track_maps"]
