"""The single-track model's one rear wheel speed from the two a car measures.

The model (paper Eq. 1) has one lumped rear wheel, ``ω_r``; a car logs ``ω_rl`` and ``ω_rr``.
With per-wheel stiffness proportional to load, the axle's force in the linear range is
``C_axle Σ (F_z,i / F_z,axle) κ_i``: the load-weighted slip ratio, not the mean (which
overstates the force when the light inside wheel slips more, e.g. braking in a corner). So
``ω_r = (1 − w) ω_rl + w ω_rr`` with ``w`` the right wheel's share of the rear axle load:

- rear axle load ``F_z,r = m (g cos θ cos ψ + A_v) a/L + dF_z`` (paper II-C, II-D; ``dF_z``
  from the UKF's or the plan's estimate), floored at 5 % of the weight;
- right-wheel share ``w = 1/2 + λ_r h (m r V − F_gy) / (t_r F_z,r)``, clipped to [0, 1], with
  ``λ_r = 1 − λ_f`` the rear's share of the roll moment (default ``a/L``), the steady lateral
  transfer of the four-wheel plant (docs/simulator.md).

Scalars or numpy arrays (elementwise).
"""

from __future__ import annotations

import numpy as np

from lapkit.model import topology


def rear_wheel_speed(omega_rl, omega_rr, vehicle, *, yaw_rate_radps, speed_mps, dfz_n,
                     curvature_1pm=0.0, grade_rad=0.0, bank_rad=0.0, dgrade_1pm=0.0,
                     roll_front_share: float | None = None):
    """Load-weighted rear wheel speed, rad/s (module docstring). Floats in, float out;
    arrays in, array out."""
    c, g = vehicle.chassis, vehicle.gravity_mps2
    m, h, L = c.mass_kg, c.cg_height_m, c.wheelbase_m
    lam_r = 1.0 - (roll_front_share if roll_front_share is not None
                   else c.cg_to_rear_axle_m / L)
    a_v = topology.vertical_acceleration(curvature_1pm, grade_rad, bank_rad, dgrade_1pm,
                                         speed_mps)
    _, fz_rear = topology.static_axle_loads(m, c.cg_to_front_axle_m, c.cg_to_rear_axle_m, g,
                                            grade_rad, bank_rad, a_v)
    fz_rear = np.maximum(fz_rear + dfz_n, 0.05 * m * g)
    _, f_gy = topology.gravity_forces(m, g, grade_rad, bank_rad)
    d_r = lam_r * h * (m * yaw_rate_radps * speed_mps - f_gy) / c.track_width_rear_m
    w = np.clip(0.5 + d_r / fz_rear, 0.0, 1.0)
    out = (1.0 - w) * omega_rl + w * omega_rr
    return float(out) if np.ndim(out) == 0 else out
