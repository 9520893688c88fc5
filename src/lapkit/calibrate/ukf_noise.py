"""The UKF's process noise and initial friction variance from sessions (paper IV-A): the
stretches of the logs become the tuning dataset of :func:`lapkit.ukf.tune.tune` (L-BFGS-B
over the open-loop prediction error and the friction error).

A real car's log has no true friction: the friction the filter should find is the
calibration's own (the tyre fit per axle where identified, else the base vehicle's); the
runs start the filter from the base vehicle's friction scaled by 0.85, 1 and 1.15 in turn,
so that the tuning also pays for slow convergence from a wrong guess (docs/calibration.md).
"""

from __future__ import annotations

import math

import numpy as np

from lapkit.calibrate.fits import ParameterFit, Segment
from lapkit.calibrate.load_transfer import lagged
from lapkit.calibrate.signals import stretches

#: a tuning run: a valid stretch cut into pieces of at most this long, s
CHUNK_S = 30.0
#: stretches shorter than this are not used (the filter needs to converge), s
MIN_RUN_S = 8.0
#: the runs' initial friction guesses, factors of the base vehicle's (cycled over the runs):
#: a filter tuned only from a good guess learns a tiny initial variance and then converges
#: slowly from a wrong one (measured: 8.0 s against 6.3 s to within 0.05 from μ = 0.85)
INITIAL_GUESS_FACTORS = (0.85, 1.0, 1.15)
PSD_NAMES = ("yaw_rate", "speed", "sideslip", "mu_front", "mu_rear")


def tuning_runs(sessions, vehicle, k_1ps: float, drag_free, mu_front: float,
                mu_rear: float):
    """``(TuningRun list, Segment list)`` from sessions with a track and CAN."""
    from lapkit.model.wheel_speed import rear_wheel_speed
    from lapkit.replay.adapter import signals_from_session
    from lapkit.road import RoadSampler
    from lapkit.ukf.settings import MEASUREMENT_NAMES, UKF_INPUT_NAMES
    from lapkit.ukf.tune import TuningRun

    runs, segments = [], []
    c = vehicle.chassis
    for label, session in sessions:
        if getattr(session.track, "flat", False):
            continue
        sig = signals_from_session(session, source=label)
        if not sig.has_can:
            continue
        t = sig.t_s
        dt = float(np.median(np.diff(t)))
        fb = np.column_stack([sig.feedback[k] for k in ("steer_rad", "drive_torque_nm",
                                                        "brake_torque_front_nm",
                                                        "brake_torque_rear_nm")])
        ok = sig.valid & np.all(np.isfinite(fb), axis=1) & np.isfinite(sig.omega_rl_radps) \
            & np.isfinite(sig.omega_rr_radps)
        road = RoadSampler(session.track)
        ax_all = drag_free(np.arange(len(t)))
        for rows in stretches(ok, t):
            n_chunk = max(1, math.ceil((t[rows[-1]] - t[rows[0]]) / CHUNK_S))
            for part in np.array_split(rows, n_chunk):
                if t[part[-1]] - t[part[0]] < MIN_RUN_S:
                    continue
                feed = sig.ukf_feed(t[part], road)
                col = feed.columns
                dfz = c.cg_height_m / c.wheelbase_m * c.mass_kg * lagged(ax_all[part], k_1ps,
                                                                        dt)
                log = {"t_s": t[part] - t[part[0]]}
                for name in (*UKF_INPUT_NAMES, *MEASUREMENT_NAMES):
                    if name != "rear_wheel_speed_radps":
                        log[name] = np.asarray(col[name], float)
                log["rear_wheel_speed_radps"] = rear_wheel_speed(
                    col["omega_rl_radps"], col["omega_rr_radps"], vehicle,
                    yaw_rate_radps=col["yaw_rate_radps"], speed_mps=col["speed_mps"],
                    dfz_n=dfz, curvature_1pm=col["curvature_1pm"], grade_rad=col["grade_rad"],
                    bank_rad=col["bank_rad"], dgrade_1pm=col["dgrade_1pm"])
                start = INITIAL_GUESS_FACTORS[len(runs) % len(INITIAL_GUESS_FACTORS)]
                runs.append(TuningRun(log, mu_front, mu_rear, start * vehicle.tyres.mu_front,
                                      start * vehicle.tyres.mu_rear))
                segments.append(Segment(label, float(t[part[0]]), float(t[part[-1]])))
    return runs, segments


def fit_ukf_noise(runs, segments, vehicle, *, maxiter: int = 8, workers: int | None = None,
                  friction_weight: float = 1.0) -> tuple[list[ParameterFit], object]:
    """Tune the filter over the runs; one ParameterFit per noise figure (no intervals: the
    cost is not a likelihood) and the :class:`~lapkit.ukf.tune.TuneResult`."""
    from lapkit.sim.loop import PLANT_TUNED_UKF_PSD, PLANT_TUNED_UKF_VARIANCE
    from lapkit.ukf.settings import UkfSettings
    from lapkit.ukf.tune import TuneSettings, tune

    # from the noise replay and simulate use today (tuned on the simulator's plant logs)
    start = UkfSettings(process_noise_psd=tuple(PLANT_TUNED_UKF_PSD))
    if PLANT_TUNED_UKF_VARIANCE is not None:
        start = UkfSettings(process_noise_psd=tuple(PLANT_TUNED_UKF_PSD),
                            initial_friction_variance=PLANT_TUNED_UKF_VARIANCE)
    res = tune(vehicle, runs, start, TuneSettings(maxiter=maxiter, workers=workers,
                                                    friction_weight=friction_weight))
    n = int(sum(r.log["t_s"].size for r in runs))
    note = (f"L-BFGS-B over {len(runs)} runs: cost {res.cost_initial:.4g} → {res.cost:.4g} "
            f"({res.n_evaluations} evaluations)")
    fits = [ParameterFit(f"ukf.process_noise_psd_{name}", float(v), "PSD", float(p0),
                         None, res.cost, n, segments, note=note)
            for name, v, p0 in zip(PSD_NAMES, res.settings.process_noise_psd,
                                   start.process_noise_psd, strict=True)]
    fits.append(ParameterFit("ukf.initial_friction_variance",
                             float(res.settings.initial_friction_variance), "-²",
                             float(start.initial_friction_variance), None, res.cost, n,
                             segments, note=note))
    return fits, res
