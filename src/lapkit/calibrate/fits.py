"""What a calibration states about one parameter: its value, how well the data know it, and
which data said so."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Segment:
    """A stretch of one session used by a fit: the session's label and its t_s bounds, s."""

    session: str
    t_from_s: float
    t_to_s: float


@dataclass
class ParameterFit:
    """One fitted parameter.

    ``key`` is its place in the vehicle TOML (``"load_transfer.k_1ps"``); ``identified``
    False means the data bound it but do not determine it: ``value`` is then None and
    ``bound`` (with ``bound_kind`` "lower" or "upper") says what the data support.
    """

    key: str
    value: float | None
    unit: str
    prior: float
    interval_95: tuple[float, float] | None = None
    residual_rms: float = math.nan
    samples: int = 0
    segments: list[Segment] = field(default_factory=list)
    note: str = ""
    identified: bool = True
    bound: float | None = None
    bound_kind: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"value": self.value, "unit": self.unit, "prior": self.prior,
                "interval_95": list(self.interval_95) if self.interval_95 else None,
                "residual_rms": self.residual_rms, "samples": self.samples,
                "segments": [vars(s) for s in self.segments], "note": self.note,
                "identified": self.identified, "bound": self.bound,
                "bound_kind": self.bound_kind or None}


def interval_from_jacobian(jac, residuals, index: int, dof: int) -> float:
    """Half-width of the 95 % interval of parameter ``index`` of a least-squares fit: 1.96
    standard errors from the Gauss–Newton covariance σ²(JᵀJ)⁻¹, σ² = RSS / dof."""
    import numpy as np

    sigma2 = float(np.sum(np.square(residuals))) / max(dof, 1)
    cov = np.linalg.pinv(jac.T @ jac) * sigma2
    return 1.96 * math.sqrt(max(cov[index, index], 0.0))
