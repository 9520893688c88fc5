"""Chassis-layer lateral brake split and the yaw moment it makes (paper section II-E)."""

from __future__ import annotations

import casadi as ca


def lateral_split_fraction(ay_mps2, cg_height_m, track_width_m, g):
    """Share of an axle's brake torque sent to the **right** wheel, clipped to [0, 1].

    ``1/2 + a_y h / (t g)`` with ``a_y`` positive to the left: in a left turn load moves to the
    right (outside) wheels, so they get more brake torque (paper Eq. lateral split).
    """
    share = 0.5 + ay_mps2 * cg_height_m / (track_width_m * g)
    return ca.fmin(ca.fmax(share, 0.0), 1.0)


def wheel_brake_torques(tau_front, tau_rear, ay_mps2, cg_height_m, track_front_m,
                        track_rear_m, g):
    """Per-wheel brake torques ``(fl, fr, rl, rr)``, N m (all <= 0), summing to the axles'."""
    share_f = lateral_split_fraction(ay_mps2, cg_height_m, track_front_m, g)
    share_r = lateral_split_fraction(ay_mps2, cg_height_m, track_rear_m, g)
    return (tau_front * (1.0 - share_f), tau_front * share_f,
            tau_rear * (1.0 - share_r), tau_rear * share_r)


def brake_yaw_moment(tau_front, tau_rear, steer, ay_mps2, cg_height_m, track_front_m,
                     track_rear_m, tyre_radius_m, g):
    """``τ_bb``, the yaw moment of the lateral brake split, N m (paper Eq. τ_bb).

    ``−(τ_fl − τ_fr)/r_w cos δ t_f/2 − (τ_rl − τ_rr)/r_w t_r/2``. A wheel's brake force
    ``τ/r_w`` (<= 0, backwards) at lateral position ``y`` makes the moment ``−y F_x``, so braking
    the right (outside) wheels harder in a left turn gives ``τ_bb < 0``: the moment **opposes**
    the turn, which is why the paper finds the car "prevented from rotating in the direction of
    the turn" when the NMPC does not model it. Away from the clip this is
    ``a_y h (τ_f cos δ + τ_r) / (g r_w)``.
    """
    fl, fr, rl, rr = wheel_brake_torques(tau_front, tau_rear, ay_mps2, cg_height_m,
                                         track_front_m, track_rear_m, g)
    return (-(fl - fr) / tyre_radius_m * ca.cos(steer) * track_front_m / 2.0
            - (rl - rr) / tyre_radius_m * track_rear_m / 2.0)
