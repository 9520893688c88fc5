"""Where on lapkit's track each of the paper's experiments happens.

The paper names Thunderhill West's turns 3 and 7 of the full 2-mile circuit; lapkit ships the
2016 short configuration with its own turn numbers (:mod:`lapkit.ingest.turns`). So a zone is
chosen by what the paper says the turn is, measured on the reference lap:

* a **braking zone** runs from the reference's last speed maximum before a deceleration
  (``a_x`` below −2 m/s²) to the speed minimum after it (the apex);
* the paper's turn 3 (E1, E2) is "approached at about 40 m/s, slowing to about 25 m/s at
  the apex" (Sec. VI-A); its turn 7 (E4) "approached at about 36 m/s before braking to about
  13 m/s" (Sec. VI-C). Each is matched to the braking zone whose entry and apex speeds are
  nearest to those (sum of the absolute differences, m/s). E1 and E2 are about heavy
  braking ("does not utilize the imposed limit of maximum braking force"), so turn 3 is
  sought only among the zones whose reference peak deceleration is at least
  ``HEAVY_FRACTION`` of the lap's largest.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

#: the paper's descriptions of its turns 3 and 7: (entry speed, apex speed), m/s
PAPER_TURN3_SPEEDS_MPS = (40.0, 25.0)
PAPER_TURN7_SPEEDS_MPS = (36.0, 13.0)
#: a reference deceleration below this starts a braking zone, m/s²
BRAKING_MPS2 = -2.0
#: a heavy braking zone reaches this fraction of the lap's peak deceleration
HEAVY_FRACTION = 0.85


@dataclass(frozen=True)
class BrakingZone:
    """One braking zone of the reference lap (arc lengths in m on the lap, speeds in m/s)."""

    entry_m: float  #: the speed maximum before the braking
    apex_m: float  #: the speed minimum after it
    entry_speed_mps: float
    apex_speed_mps: float
    peak_decel_g: float  #: the reference's largest deceleration in the zone, g
    grade_rad: float  #: mean road grade over the zone (+ downhill, docs/model.md)
    turn: str  #: lapkit's name of the turn nearest the apex (T1…)
    turn_radius_m: float  #: 1/|curvature| at the apex

    def describe(self) -> str:
        return (f"{self.turn} (R {self.turn_radius_m:.0f} m): braking from s = "
                f"{self.entry_m:.0f} m at {self.entry_speed_mps:.1f} m/s to "
                f"{self.apex_speed_mps:.1f} m/s at s = {self.apex_m:.0f} m, peak "
                f"{self.peak_decel_g:.2f} g, "
                f"{'downhill' if self.grade_rad > 0 else 'uphill'} "
                f"{abs(np.degrees(self.grade_rad)):.1f}°")

    def to_dict(self) -> dict:
        return asdict(self)


def braking_zones(reference, track) -> list[BrakingZone]:
    """Every braking zone of ``reference`` (a :class:`lapkit.reference.Reference`) on
    ``track``, in driving order."""
    from lapkit.ingest.turns import TURNS

    s = reference.s_m
    v = reference.table["speed_mps"].to_numpy()
    ax = reference.table["ax_mps2"].to_numpy()
    g = 9.81
    braking = ax < BRAKING_MPS2
    starts = np.flatnonzero(braking & ~np.roll(braking, 1))
    turns = TURNS.get(track.name, {}).get("turns", {})
    zones = []
    for i0 in starts:
        i1 = i0
        while braking[(i1 + 1) % s.size] and i1 - i0 < s.size:
            i1 += 1
        entry = i0
        while v[(entry - 1) % s.size] > v[entry % s.size]:
            entry -= 1
        apex = i1
        while v[(apex + 1) % s.size] < v[apex % s.size]:
            apex += 1
        idx = np.arange(entry, apex + 1) % s.size
        apex_s = float(s[apex % s.size])
        name = min(turns, key=lambda t: _ring_distance(turns[t], apex_s, reference.length_m),
                   default="—")
        kappa = float(np.asarray(track.at([apex_s], "curvature_1pm")).ravel()[0])
        zones.append(BrakingZone(
            entry_m=float(s[entry % s.size]), apex_m=apex_s,
            entry_speed_mps=float(v[entry % s.size]), apex_speed_mps=float(v[apex % s.size]),
            peak_decel_g=float(-ax[idx].min() / g),
            grade_rad=float(np.mean(track.at(s[idx], "grade_rad"))),
            turn=name, turn_radius_m=1.0 / max(abs(kappa), 1e-6)))
    unique = {(z.entry_m, z.apex_m): z for z in zones}  # two dips of a_x, one zone
    return sorted(unique.values(), key=lambda z: z.entry_m)


def closest_zone(zones: list[BrakingZone], speeds_mps: tuple[float, float], *,
                 heavy: bool = False) -> BrakingZone:
    """The zone whose (entry, apex) speeds are nearest ``speeds_mps`` (L1 distance);
    ``heavy``: among those reaching ``HEAVY_FRACTION`` of the lap's peak deceleration."""
    entry, apex = speeds_mps
    if heavy:
        peak = max(z.peak_decel_g for z in zones)
        zones = [z for z in zones if z.peak_decel_g >= HEAVY_FRACTION * peak]
    return min(zones, key=lambda z: abs(z.entry_speed_mps - entry)
               + abs(z.apex_speed_mps - apex))


def _ring_distance(a: float, b: float, length: float) -> float:
    d = abs(a - b) % length
    return min(d, length - d)
