"""A session table as the stepping loop's source (:mod:`lapkit.stepping`): open loop.

The log gives the measured state at the replay instants and the UKF's signals at its own
instants (linear interpolation between the 100 Hz rows); the controller's commands are
recorded, not applied — the log, not the plan, moves the car.
"""

from __future__ import annotations

import math

import numpy as np

from lapkit.replay.adapter import LoggedSignals


class LogSource:
    """Replays ``signals`` from ``t = 0`` to ``t_end_s``; plans at ``instants`` (rows)."""

    drives = False

    def __init__(self, signals: LoggedSignals, vehicle, road, *,
                 instants: np.ndarray, t_end_s: float, rate_hz: float,
                 ukf_rate_hz: float = 62.5) -> None:
        self.sig, self.vehicle, self.road = signals, vehicle, road
        self.t_end_s = t_end_s
        self.rate_hz = rate_hz
        self._wanted = {round(signals.t_s[i] * rate_hz) for i in instants}
        self.ukf_rate_hz = ukf_rate_hz
        self.feed = signals.ukf_feed(np.arange(0, math.floor(t_end_s * ukf_rate_hz) + 1)
                                     / ukf_rate_hz, road)
        self._s_now = np.fmax.accumulate(np.nan_to_num(signals.s_m, nan=-np.inf))

    def _row(self, t_s: float) -> int:
        return self.sig.row_at(t_s)

    def s_m(self, t_s: float) -> float:
        """The logged arc length at ``t_s`` (the last valid one across a gap)."""
        return float(self._s_now[self._row(t_s)])

    def ukf_start(self):
        valid = np.flatnonzero(self.sig.valid)
        if valid.size == 0:
            return None
        i = int(valid[0])
        dfz = float(self.road.reference(self.sig.s_m[i], "dfz_n")[0, 0]) \
            if self.road.reference_result is not None else 0.0
        return (float(self.sig.yaw_rate_radps[i]), float(self.sig.speed_mps[i]),
                float(self.sig.sideslip_rad[i]), dfz)

    def plan_wanted(self, t_s: float) -> bool:
        return round(t_s * self.rate_hz) in self._wanted

    def nmpc_state(self, t_s: float, dfz_n: float):
        i = self._row(t_s)
        return self.sig.measured_state(i), str(self.sig.reason[i])

    def ukf_signals(self, t_s: float, dfz_n: float):
        k = round(t_s * self.ukf_rate_hz)
        feed = self.feed
        if k >= feed.t_s.size or not feed.valid[k]:
            return None
        return feed.inputs(k, self.vehicle, dfz_n=dfz_n), feed.measurement(k)

    def low_level_inputs(self, t_s: float):
        i = self._row(t_s)
        omega = 0.5 * (self.sig.omega_rl_radps[i] + self.sig.omega_rr_radps[i])
        if not np.isfinite(omega):
            omega = self.sig.speed_mps[i] / self.vehicle.tyres.radius_m
        gear = self.sig.gear[i]
        return float(omega), (int(gear) if np.isfinite(gear) and gear >= 1 else None)

    def apply(self, t_s: float, command: dict) -> None:
        """Open loop: the car did what the log says."""

    def advance(self, t_s: float, stack) -> bool:
        return t_s < self.t_end_s - 1e-9
