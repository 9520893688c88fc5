"""``calibrate``: sessions → the fitted parameters (k, tyres per axle), each with how well the
data know it. Which parts run is a :class:`Part` set; a part that the data cannot support
says why instead of a number."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from lapkit.calibrate import load_transfer as lt
from lapkit.calibrate import signals, tyres
from lapkit.calibrate.fits import ParameterFit


class Part(enum.Enum):
    K = "k"
    TYRES = "tyres"
    UKF = "ukf"


#: sections of the vehicle file a fit may override (the UKF's noise is not the car's)
VEHICLE_SECTIONS = ("load_transfer", "tyres")


@dataclass
class CalibrationResult:
    base: str  #: the vehicle refined (preset name or file)
    vehicle: object
    fits: list[ParameterFit] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)  #: part → why not fitted
    pitch: list = field(default_factory=list)  #: PitchData used, for the figures
    curves: dict[str, dict] = field(default_factory=dict)  #: axle → fitted curve data
    sessions: list[str] = field(default_factory=list)
    ukf: object | None = None  #: the TuneResult when the UKF's noise was tuned

    @property
    def fitted(self) -> list[ParameterFit]:
        """The fits that go into the vehicle file (identified, of a vehicle section)."""
        return [f for f in self.fits if f.identified
                and f.key.split(".", 1)[0] in VEHICLE_SECTIONS]


def drag_free_ax(table, vehicle):
    """The filtered a_x without aerodynamic drag, m/s²: drag acts on the body, not at the
    contact patches, so it moves no load between the axles (docs/calibration.md)."""
    r, m = vehicle.resistance, vehicle.chassis.mass_kg
    ax = table["ax_filt_mps2"].to_numpy(float)
    v = table["speed_mps"].to_numpy(float)
    drag = 0.5 * r.air_density_kgpm3 * r.drag_area_m2 * v**2 / m

    def at(rows):
        return ax[rows] + drag[rows]
    return at


def calibrate(sessions: list[tuple[str, object]], vehicle, *, base: str,
              parts: set[Part] | None = None, ukf_workers: int | None = None
              ) -> CalibrationResult:
    """Fit ``parts`` (default k and tyres) from ``sessions`` (``(label, Session)`` pairs);
    the UKF's noise last, with the friction the tyre fit found."""
    parts = parts or {Part.K, Part.TYRES}
    out = CalibrationResult(base=base, vehicle=vehicle, sessions=[s for s, _ in sessions])
    k = vehicle.load_transfer.k_1ps
    if Part.K in parts:
        data = []
        for label, session in sessions:
            ax_free = drag_free_ax(session.table, vehicle)
            for d in signals.pitch_data(label, session):
                rows = np.searchsorted(session.table["t_s"].to_numpy(float), d.t_s)
                data.append(lt.PitchData(d.session, d.t_s, ax_free(rows), d.pitch_rad,
                                         d.weight))
        if not data:
            out.skipped["k"] = ("no pitch channel (pitch_rad) in "
                                + ", ".join(out.sessions) + ": k not fitted")
        else:
            try:
                k_fit, g_fit = lt.fit_load_transfer(data, k)
            except ValueError as err:
                out.skipped["k"] = f"k not fitted: {err}"
            else:
                out.fits += [k_fit, g_fit]
                out.pitch = data
                k = k_fit.value
    if Part.TYRES in parts:
        fronts, rears, seconds = [], [], 0.0
        for label, session in sessions:
            f, r, sec = tyres.axle_data(label, session, vehicle, k,
                                        drag_free_ax(session.table, vehicle))
            seconds += sec
            if f.fz_n.size:
                fronts.append(f)
            if r.fz_n.size:
                rears.append(r)
        if seconds < tyres.CORNERING_MIN_S or not fronts or not rears:
            out.skipped["tyres"] = (
                f"tyres not fitted: the sessions corner at |a_y| > "
                f"{tyres.CORNERING_MPS2 / lt.G_MPS2:.1f} g for {seconds:.1f} s "
                f"(needs {tyres.CORNERING_MIN_S:.0f} s with CAN steering)")
        else:
            t = vehicle.tyres
            for front, parts_, c0, mu0 in ((True, fronts, t.cornering_stiffness_front_npr,
                                            t.mu_front),
                                           (False, rears, t.cornering_stiffness_rear_npr,
                                            t.mu_rear)):
                c_fit, mu_fit, curve = tyres.fit_axle(front, tyres.merge(parts_), c0, mu0)
                out.fits += [c_fit, mu_fit]
                out.curves["front" if front else "rear"] = curve
    if Part.UKF in parts:
        _tune_ukf(out, sessions, vehicle, k, ukf_workers)
    return out


def _tune_ukf(out: CalibrationResult, sessions, vehicle, k: float, workers) -> None:
    from lapkit.calibrate import ukf_noise

    mu = {f.key: f.value for f in out.fits if f.identified}
    mu_f = mu.get("tyres.mu_front", vehicle.tyres.mu_front)
    mu_r = mu.get("tyres.mu_rear", vehicle.tyres.mu_rear)
    runs, segments = [], []
    for label, session in sessions:
        r, s = ukf_noise.tuning_runs([(label, session)], vehicle, k,
                                     drag_free_ax(session.table, vehicle), mu_f, mu_r)
        runs += r
        segments += s
    if not runs:
        out.skipped["ukf"] = (f"UKF noise not tuned: no stretch of {ukf_noise.MIN_RUN_S:.0f} s "
                              "with a track, valid navigation and CAN feedback")
        return
    fits, res = ukf_noise.fit_ukf_noise(runs, segments, vehicle, workers=workers)
    out.fits += fits
    out.ukf = res
