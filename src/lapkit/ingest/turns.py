"""Turns and sectors per track, for lap, sector and partial times (:mod:`lapkit.ingest.laps`).

thunderhill_west: turns are the peaks of |curvature| of load_track("thunderhill_west")
(curvature smoothed with a periodic Gaussian, sigma 5 m; peaks with |k| >= 0.012 1/m,
prominence >= 0.006 1/m, at least 60 m apart), numbered T1..T13 in driving order. This is
lapkit's own numbering from geometry; it need not match the circuit's official turn numbers.
Radius at the peak in the comment. Sectors end at the midpoints of the two longest
turn-to-turn straights (T3-T4 and T8-T9) and at the line.
"""

from __future__ import annotations

#: track name -> {"turns": {name: s_m}, "sectors_m": [sector ends, m]}
TURNS: dict[str, dict] = {
    "thunderhill_west": {
        "sectors_m": [791.0, 1887.0],
        "turns": {
            "T1": 325.0,  # left, R 51 m
            "T2": 494.0,  # right, R 19 m
            "T3": 554.0,  # left, R 54 m
            "T4": 1028.0,  # left, R 26 m
            "T5": 1259.0,  # left, R 34 m
            "T6": 1420.0,  # right, R 52 m
            "T7": 1499.0,  # left, R 76 m
            "T8": 1718.0,  # left, R 74 m
            "T9": 2057.0,  # left, R 15 m
            "T10": 2286.0,  # right, R 79 m
            "T11": 2444.0,  # right, R 19 m
            "T12": 2531.0,  # left, R 56 m
            "T13": 2600.0,  # left, R 18 m
        },
    },
}
