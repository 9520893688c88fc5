"""The one road sampler: (track, reference, s) -> road quantities and the model's parameters.

The model's parameter vector (``lapkit.model.PARAM_NAMES``: friction, the road's curvature,
grade, bank and grade rate at ``s``, the lateral feed-forward acceleration of the reference,
the two switches) is assembled here and nowhere else, by name through ``IP``.

Lookups are linear interpolation in dense tables (one ``searchsorted``/index computation for
all columns), ~50× cheaper than the track's cubic splines or ``Reference.at`` per call:

* the track on a uniform grid of ``step_m`` (0.25 m): the linear interpolation of the spline
  is off by at most ``step_m² max|f''| / 8`` (curvature on Thunderhill West: ≈ 2e-6 1/m);
* the reference on its own grid (it *is* linear between its nodes, so this is exact), each
  column tabled when first asked for; ``t_s`` is continued across laps as in
  ``Reference.at``.

A closed track wraps ``s`` periodically, an open one clips it to ``[0, length_m]``; the
reference is periodic (a lap).
"""

from __future__ import annotations

import numpy as np

from lapkit.model import INPUT_NAMES, IP, NP, STATE_NAMES


class RoadSampler:
    """(track, reference, s) -> road quantities and the model's parameter vector, by name."""

    FIELDS = ("curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm", "width_left_m",
              "width_right_m")

    def __init__(self, track, reference=None, *, step_m: float = 0.25) -> None:
        self.track, self.reference_result = track, reference
        self.length_m = float(track.length_m)
        self.closed = bool(track.closed)
        n = max(int(np.ceil(self.length_m / step_m)), 1)
        self.step_m = self.length_m / n
        #: grid 0 … L inclusive (a closed lap's last row is its first: the spline is periodic)
        self._s = np.linspace(0.0, self.length_m, n + 1)
        self._road = np.column_stack(track.at(self._s, *self.FIELDS))
        if self.closed:
            self._road[-1] = self._road[0]
        self._col = {name: j for j, name in enumerate(self.FIELDS)}
        self._ref_tables: dict[str, np.ndarray] = {}
        self._ref_stack: dict[tuple[str, ...], np.ndarray] = {}
        if reference is not None:
            self._ref_L = float(reference.length_m)
            self._ref_s = np.append(reference.s_m, self._ref_L)
            self._ref_lap_s = float(reference.lap_time_s)

    # -- the track ---------------------------------------------------------------------------
    def _track_weights(self, s) -> tuple[np.ndarray, np.ndarray]:
        s = np.atleast_1d(np.asarray(s, dtype=float))
        L = self.length_m
        sw = np.mod(s, L) if self.closed else np.clip(s, 0.0, L)
        t = sw / self.step_m
        i = np.minimum(t.astype(np.intp), len(self._s) - 2)
        return i, (t - i)[:, None]

    def track_at(self, s, *fields: str) -> np.ndarray:
        """(n, len(fields)) of :attr:`FIELDS` at ``s`` (all of them without ``fields``)."""
        i, f = self._track_weights(s)
        cols = [self._col[name] for name in (fields or self.FIELDS)]
        lo, hi = self._road[i][:, cols], self._road[i + 1][:, cols]
        return lo + f * (hi - lo)

    def grid_rows(self, first: int, count: int, *fields: str) -> np.ndarray:
        """(count, len(fields)) rows ``first … first + count − 1`` of the track table, the
        values at ``s = i · step_m`` (periodic for a closed track, clipped for an open one);
        linear interpolation between them is :meth:`track_at`."""
        i = np.arange(first, first + count)
        n = len(self._s) - 1
        i = np.mod(i, n) if self.closed else np.clip(i, 0, n)
        return self._road[i][:, [self._col[name] for name in (fields or self.FIELDS)]]

    def road(self, s) -> dict[str, np.ndarray]:
        """:attr:`FIELDS` and ``ay_ff_mps2`` (the reference's ``ay_mps2``, 0 without one)
        at ``s`` (scalar or array), each an array of ``s``'s length."""
        vals = self.track_at(s)
        out = {name: vals[:, j] for j, name in enumerate(self.FIELDS)}
        out["ay_ff_mps2"] = self.ay_ff(s)
        return out

    def ay_ff(self, s) -> np.ndarray:
        """The feed-forward lateral acceleration at ``s``: the reference's ``ay_mps2`` (0
        without a reference)."""
        if self.reference_result is None:
            return np.zeros(np.atleast_1d(np.asarray(s, dtype=float)).shape)
        return self.reference(s, "ay_mps2")[:, 0]

    # -- the reference -----------------------------------------------------------------------
    def _ref_table(self, name: str) -> np.ndarray:
        tab = self._ref_tables.get(name)
        if tab is None:
            table = self.reference_result.table
            if name not in table:
                raise KeyError(f"reference has no column '{name}'")
            values = table[name].to_numpy(dtype=float)
            # periodic: the row at s = L is the lap's first (t_s: the lap time)
            tab = np.append(values, self._ref_lap_s if name == "t_s" else values[0])
            self._ref_tables[name] = tab
        return tab

    def reference(self, s, *columns: str) -> np.ndarray:
        """(n, len(columns)) of the reference's columns at ``s``, linear and periodic, as
        ``Reference.at`` (``t_s`` continued across laps)."""
        if self.reference_result is None:
            raise ValueError("RoadSampler built without a reference")
        s = np.atleast_1d(np.asarray(s, dtype=float))
        L = self._ref_L
        laps = np.floor(s / L)
        sw = s - laps * L
        grid = self._ref_s
        i = np.clip(np.searchsorted(grid, sw, side="right") - 1, 0, len(grid) - 2)
        f = (sw - grid[i]) / (grid[i + 1] - grid[i])
        tab = self._ref_stack.get(columns)
        if tab is None:  # the columns side by side, one gather for all of them
            tab = np.column_stack([self._ref_table(name) for name in columns])
            self._ref_stack[columns] = tab
        lo = tab[i]
        out = lo + f[:, None] * (tab[i + 1] - lo)
        if "t_s" in columns:
            out[:, columns.index("t_s")] += laps * self._ref_lap_s
        return out

    def states_at(self, s) -> np.ndarray:
        """The reference's model states (n, NX) at ``s``."""
        return self.reference(s, *STATE_NAMES)

    def inputs_at(self, s) -> np.ndarray:
        """The reference's model inputs (n, NU) at ``s``."""
        return self.reference(s, *INPUT_NAMES)

    # -- the model's parameter vector -----------------------------------------------------------
    def model_parameters(self, s, *, mu_front, mu_rear, tau_bb_on: float = 1.0,
                         load_transfer_on: float = 1.0) -> np.ndarray:
        """(n, NP): the model's parameters at ``s``, filled by name (``IP``)."""
        road = self.road(s)
        n = len(road["curvature_1pm"])
        p = np.full((n, NP), np.nan)  # a parameter not named here stays visible
        p[:, IP["mu_front"]] = mu_front
        p[:, IP["mu_rear"]] = mu_rear
        for name in ("curvature_1pm", "grade_rad", "bank_rad", "dgrade_1pm", "ay_ff_mps2"):
            p[:, IP[name]] = road[name]
        p[:, IP["tau_bb_on"]] = tau_bb_on
        p[:, IP["load_transfer_on"]] = load_transfer_on
        return p
