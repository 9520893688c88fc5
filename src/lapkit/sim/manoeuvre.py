"""Open-loop calibration manoeuvres on a flat test pad (no NMPC, no UKF in the loop).

- ``steps``: straight-line acceleration and braking steps — full-throttle runs, coasting,
  brake-torque steps of increasing size (front/rear 60/40). They excite the pitch mode
  (longitudinal load transfer, pitch angle, wheel loads) for calibrating ``k``, the brake
  balance and the drive/brake torque-to-force map.
- ``ramp-steer``: constant speed (PI speed control on the drive torque) with the roadwheel
  angle ramped slowly from 0 to ``max_steer_rad`` and back (quasi-steady-state cornering up to
  the limit), both directions — the understeer gradient, cornering stiffnesses and friction.

The pad is flat (κ = θ = ψ = 0), so the plant's curvilinear coordinates are Cartesian:
``x`` east = ``s``, ``y`` north = ``e`` about the track's geodetic origin (the log has real
latitudes/longitudes there). The output has the same form as a closed-loop run.

As in the closed loop, ``vehicle`` is the model the low level (gears, engine envelope) and the
driver's speed control believe and ``plant_vehicle`` the true car the plant simulates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lapkit.errors import ParameterError
from lapkit.sim.friction import FrictionProfile, constant
from lapkit.sim.loop import LowLevel, SimResult, SimSettings, record_sample
from lapkit.sim.plant import PP, PX, CompiledStep, Plant, PlantSettings, describe_vehicles
from lapkit.vehicle.params import VehicleParams

MANOEUVRES = ("steps", "ramp-steer")


@dataclass(frozen=True)
class ManoeuvreSettings:
    kind: str = "steps"
    speed_mps: float = 22.0  #: ramp-steer speed; start speed of the steps
    max_steer_rad: float = 0.075
    ramp_s: float = 25.0  #: duration of each steer ramp (up or down)
    seed: int = 0
    plant_dt_s: float = 0.002
    #: stop after this much simulated time, s (None: the whole schedule)
    duration_s: float | None = None
    #: the plant step as generated C (False: CasADi's interpreted function, ≈ 8× slower per
    #: step but no compile for a plant the cache has not seen)
    compiled: bool = True

    def __post_init__(self) -> None:
        if self.kind not in MANOEUVRES:
            raise ParameterError(f"unknown manoeuvre {self.kind!r} (known: "
                                 f"{', '.join(MANOEUVRES)})", source="kind")
        positive = {"duration_s": self.duration_s, "speed_mps": self.speed_mps,
                    "ramp_s": self.ramp_s, "plant_dt_s": self.plant_dt_s}
        for name, value in positive.items():
            if value is not None and not value > 0:  # NaN too
                raise ParameterError(f"must be > 0, got {value}", source=name)


def _steps_schedule():
    """(duration s, mode, drive fraction of max or brake torque front N m)."""
    seq = [(3.0, "coast", 0.0), (4.0, "drive", 1.0), (2.0, "coast", 0.0)]
    for brake in (1500.0, 3000.0, 4500.0):
        seq += [(2.0, "brake", brake), (2.0, "coast", 0.0), (4.0, "drive", 1.0),
                (2.0, "coast", 0.0)]
    seq += [(3.0, "brake", 2500.0), (2.0, "coast", 0.0)]
    return seq


def simulate_manoeuvre(vehicle, settings: ManoeuvreSettings | None = None, *,
                       friction: FrictionProfile | None = None,
                       plant_settings: PlantSettings | None = None,
                       progress=None, plant_vehicle: VehicleParams | None = None) -> SimResult:
    """Run the manoeuvre ``settings.kind`` on the plant of ``plant_vehicle`` (None: of
    ``vehicle``), commanded through ``vehicle``'s low level; ``friction`` defaults to the
    plant's nominal μ_f, μ_r."""
    ms = settings or ManoeuvreSettings()  # checked when made (ManoeuvreSettings.__post_init__)
    ps = plant_settings or PlantSettings(dt_s=ms.plant_dt_s)
    truth = vehicle if plant_vehicle is None else plant_vehicle
    friction = friction or constant(truth.tyres.mu_front, truth.tyres.mu_rear, "nominal")
    plant = Plant(truth, ps)
    step = CompiledStep(plant, compiled=ms.compiled)
    sim_settings = SimSettings(seed=ms.seed, plant_dt_s=ms.plant_dt_s)
    low = LowLevel(vehicle, ps, sim_settings)
    low.lead = False
    dt = ms.plant_dt_s
    v0 = ms.speed_mps if ms.kind == "ramp-steer" else 12.0
    xp = plant.initial_state(v0)
    if ms.kind == "steps":
        schedule = _steps_schedule()
    else:
        schedule = []
        for sign in (1.0, -1.0):
            schedule += [(3.0, "hold", 0.0), (ms.ramp_s, "ramp_up", sign),
                         (3.0, "hold_peak", sign), (ms.ramp_s, "ramp_down", sign)]
        schedule += [(3.0, "hold", 0.0)]
    bounds = np.cumsum([0.0] + [d for d, _, _ in schedule])
    total = bounds[-1] if ms.duration_s is None else min(bounds[-1], ms.duration_s)
    n_ticks = round(total / dt)
    samples: dict[str, list] = {}
    m = vehicle.chassis.mass_kg
    integ = 0.0
    cmd = None
    phase_names = []
    for tick in range(n_ticks + 1):
        t = tick * dt
        k = min(int(np.searchsorted(bounds, t, side="right")) - 1, len(schedule) - 1)
        dur, mode, arg = schedule[k]
        tau_in = (t - bounds[k]) / dur
        V = math.hypot(xp[PX["vx_mps"]], xp[PX["vy_mps"]])
        if tick % 5 == 0:  # 100 Hz driver + low level
            omega_r = 0.5 * (xp[PX["omega_rl_radps"]] + xp[PX["omega_rr_radps"]])
            target = np.zeros(11)
            if ms.kind == "steps":
                if mode == "drive":
                    target[8] = 1e5  # clipped to the engine envelope in the gear
                elif mode == "brake" and V > 3.0:
                    target[9], target[10] = -arg, -arg * 2.0 / 3.0
            else:
                err = ms.speed_mps - V
                integ += err * 0.01
                force = m * (1.5 * err + 0.3 * integ) + 0.5 * 1.2 * 0.69 * V * V + 240.0
                target[8] = max(force, 0.0) * vehicle.tyres.radius_m
                if mode == "ramp_up":
                    target[7] = arg * ms.max_steer_rad * tau_in
                elif mode == "hold_peak":
                    target[7] = arg * ms.max_steer_rad
                elif mode == "ramp_down":
                    target[7] = arg * ms.max_steer_rad * (1.0 - tau_in)
            cmd = low.command(target, np.zeros(4), omega_r, t)
        mu_f, mu_r = friction.at(float(xp[PX["s_m"]]))
        ay = xp[PX["yaw_rate_radps"]] * xp[PX["vx_mps"]]
        p = plant.parameters(mu_front=mu_f, mu_rear=mu_r, ay_ff_mps2=ay,
                             **{k: cmd[k] for k in ("steer_cmd_rad", "drive_torque_cmd_nm",
                                                    "brake_torque_front_cmd_nm",
                                                    "brake_torque_rear_cmd_nm")})
        if tick % 5 == 0:
            record_sample(samples, t, cmd, xp, p)
            phase_names.append(mode)
            if progress is not None and tick % 250 == 0:
                progress({"t_s": t, "end_t_s": total, "speed_mps": V, "phase": mode})
        xp = step(xp, p, dt)
        if not np.all(np.isfinite(xp)):
            raise RuntimeError(f"plant state became non-finite at t = {t:.3f} s")
    out = {k: np.asarray(v) for k, v in samples.items()}
    out.update(plant.output_dict(np.column_stack([out[n] for n in PX]),
                                 np.column_stack([out[n] for n in PP])))
    out["phase"] = np.asarray(phase_names)
    meta = {"manoeuvre": ms.kind, "settings": sim_settings.to_dict(), "friction":
            friction.describe(), "vehicle": vehicle.name, "plant_vehicle": truth.name,
            "vehicles": describe_vehicles(vehicle, truth), "length_m": math.inf, "s0_m": 0.0,
            "completed": True, "budget_s": 0.05, "schedule": [list(x) for x in schedule],
            "duration_s": total}
    return SimResult(out, {}, {}, meta, plant_vehicle=truth)
