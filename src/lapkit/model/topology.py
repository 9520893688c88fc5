"""Road topology: normal loads and gravity components (paper section II-C).

Signs (docs/model.md §1): grade ``θ`` positive downhill, bank ``ψ`` positive with the right
edge lower, curvature ``κ`` positive to the left; ``dθ/ds`` positive over a crest.

Each function takes CasADi expressions (the optimisers, the UKF) or numpy arrays and floats
(the simulator, replay): the same formula serves both.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

_SYMBOLIC = (ca.SX, ca.MX, ca.DM)


def _math(*args):
    """``casadi`` for symbolic arguments, else ``numpy`` (elementwise over arrays)."""
    return ca if any(isinstance(a, _SYMBOLIC) for a in args) else np


def vertical_acceleration(kappa, grade, bank, dgrade_ds, sdot):
    """``A_v = (−dθ/ds cos ψ − κ sin ψ cos θ) ṡ²`` (paper Eq. A_v), m/s².

    Negative over a crest (the car goes light), positive in a corner banked into the turn.
    """
    m = _math(kappa, grade, bank, dgrade_ds, sdot)
    return (-dgrade_ds * m.cos(bank) - kappa * m.sin(bank) * m.cos(grade)) * sdot**2


def static_axle_loads(mass_kg, a_m, b_m, g, grade, bank, a_v):
    """Front and rear normal loads from topology, ``(F_zf,topo, F_zr,topo)``, N."""
    m = _math(grade, bank, a_v)
    wheelbase = a_m + b_m
    total = mass_kg * (g * m.cos(grade) * m.cos(bank) + a_v)
    return b_m / wheelbase * total, a_m / wheelbase * total


def gravity_forces(mass_kg, g, grade, bank):
    """Gravity along the road frame, ``(F_gx, F_gy)``, N.

    ``F_gx = m g sin θ`` (positive downhill) and ``F_gy = −m g cos θ sin ψ`` (towards the lower
    edge), the road-frame components of ``(0, 0, −m g)``.
    """
    m = _math(grade, bank)
    return mass_kg * g * m.sin(grade), -mass_kg * g * m.cos(grade) * m.sin(bank)
