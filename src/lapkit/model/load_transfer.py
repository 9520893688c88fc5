"""First-order longitudinal load transfer (paper Eq. wt_model)."""

from __future__ import annotations

import casadi as ca


def net_longitudinal_tyre_force(fx_front, fy_front, fx_rear, steer):
    """Tyre forces along the body x axis, ``F_xr + F_xf cos δ − F_yf sin δ``, N.

    The paper adds ``F_gx`` here. lapkit does not: gravity (like the d'Alembert inertia force)
    acts at the CG and has no pitch moment about it, so only forces at the contact patches move
    load between the axles (docs/model.md, "Load transfer").
    """
    return fx_rear + fx_front * ca.cos(steer) - fy_front * ca.sin(steer)


def load_transfer_rate(dfz, fx_net, k_1ps, cg_height_m, wheelbase_m, enabled=1.0):
    """``d(dF_z)/dt = −k (dF_z − enabled · h/L · F_xnet)``, N/s.

    ``dF_z`` is the load moved from the front to the rear axle. ``enabled`` (0 or 1, may be a
    parameter) switches load transfer off, as in the paper's static-brake-ratio comparison.
    """
    return -k_1ps * (dfz - enabled * cg_height_m / wheelbase_m * fx_net)
