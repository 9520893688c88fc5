"""Settings and names of the friction UKF (paper section IV)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from lapkit.errors import LapkitError

#: Filter state, in order: yaw rate (rad/s), speed (m/s), sideslip (rad), front and rear friction.
UKF_STATE_NAMES: tuple[str, ...] = (
    "yaw_rate_radps",
    "speed_mps",
    "sideslip_rad",
    "mu_front",
    "mu_rear",
)
#: Measured channels, in order (the first three filter states).
MEASUREMENT_NAMES: tuple[str, ...] = UKF_STATE_NAMES[:3]
#: Logged inputs of one prediction step, in order. Held constant over the step (zero-order hold).
UKF_INPUT_NAMES: tuple[str, ...] = (
    "rear_wheel_speed_radps",  # ω_r, measured rear wheel speed, rad/s
    "e_m",  # lateral offset from the track projection, m (positive left)
    "dphi_rad",  # course error from the track projection, rad
    "steer_rad",  # δ roadwheel angle, rad (positive left)
    "drive_torque_nm",  # τ drive torque at the rear axle, N m (>= 0 driving)
    "brake_torque_front_nm",  # τ_brake,f, N m (<= 0)
    "brake_torque_rear_nm",  # τ_brake,r, N m (<= 0)
    "curvature_1pm",  # κ at the current s, 1/m (positive left)
    "grade_rad",  # θ at s, rad (positive downhill)
    "bank_rad",  # ψ at s, rad (positive right edge lower)
    "dgrade_1pm",  # dθ/ds at s, 1/m
    "ay_ff_mps2",  # feed-forward lateral acceleration of the brake split, m/s^2
)
NZ = len(UKF_STATE_NAMES)
NY = len(MEASUREMENT_NAMES)
NW = len(UKF_INPUT_NAMES)


class UkfError(LapkitError):
    """Invalid UKF settings, inputs or logs."""


@dataclass(frozen=True)
class UkfSettings:
    """Tuning and numerics of :class:`~lapkit.ukf.FrictionUKF`.

    Process noise is given as continuous-time spectral densities: the filter adds
    ``Q = diag(process_noise_psd) · dt`` per step, so a tuning stays valid at any step length.
    """

    #: Q spectral densities of (r, V, β, μ_f, μ_r): (rad/s)²/s, (m/s)²/s, rad²/s, 1/s, 1/s.
    process_noise_psd: tuple[float, float, float, float, float] = (
        6.0e-4,
        2.5e-3,
        2.5e-5,
        6.0e-6,
        6.0e-6,
    )
    #: Measurement noise standard deviations of (r, V, β): rad/s, m/s, rad; R = diag(std²).
    measurement_std: tuple[float, float, float] = (0.005, 0.05, 0.002)
    #: Initial variance of each friction estimate, -² (σ = 0.1 by default).
    initial_friction_variance: float = 0.01
    #: Merwe scaled sigma points: spread α, prior-knowledge β (2 = Gaussian), secondary κ, -.
    alpha: float = 0.5
    beta: float = 2.0
    kappa: float = 0.0
    #: Physical range of the friction coefficients, -: posterior means are clipped to it and
    #: sigma points are clamped to it when the tyre model is evaluated.
    friction_bounds: tuple[float, float] = (0.3, 1.6)
    #: Nominal UKF rate, Hz (paper: 62.5); the default step of ``predict``/``step`` is 1/rate.
    rate_hz: float = 62.5
    #: Longest RK4 sub-step, s; a step of length dt uses ceil(dt / max_substep_s) sub-steps
    #: (one at 62.5 Hz: its error is < 1e-3 of the process noise per step, docs/ukf.md).
    max_substep_s: float = 0.02
    #: Relative pivot floor of the Cholesky factorisation (modified Cholesky), -.
    cholesky_floor: float = 1.0e-12
    #: Inputs over a step: "mean" of the samples logged at its two ends (default; a
    #: first-order hold to second order, causal because the end sample arrives with the
    #: measurement), or "zoh" (the start sample only).
    input_hold: str = "mean"
    #: Compile the fused step to C with CasADi's "shell" JIT (needs a C compiler; ~1-2 s
    #: build, ~4x faster step). False: CasADi's SX virtual machine.
    jit: bool = False
    #: Model switches (paper comparisons): brake yaw moment τ_bb, longitudinal load transfer.
    tau_bb_on: bool = True
    load_transfer_on: bool = True

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> UkfError:
            return UkfError(f"UkfSettings.{name} {why}")

        if len(self.process_noise_psd) != NZ:
            raise bad("process_noise_psd", f"needs {NZ} values, got {len(self.process_noise_psd)}")
        if len(self.measurement_std) != NY:
            raise bad("measurement_std", f"needs {NY} values, got {len(self.measurement_std)}")
        for name in ("process_noise_psd", "measurement_std"):
            values = getattr(self, name)
            if not all(math.isfinite(v) and v > 0 for v in values):
                raise bad(name, f"must be finite and > 0, got {tuple(values)}")
        for name in ("initial_friction_variance", "alpha", "rate_hz", "max_substep_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise bad(name, f"must be finite and > 0, got {value!r}")
        if not (math.isfinite(self.beta) and math.isfinite(self.kappa)):
            raise bad("beta/kappa", "must be finite")
        if self.alpha**2 * (NZ + self.kappa) <= 0:
            raise bad("kappa", f"gives n + λ <= 0 (alpha={self.alpha}, kappa={self.kappa})")
        lo, hi = self.friction_bounds
        if not (0 < lo < hi and math.isfinite(hi)):
            raise bad("friction_bounds", f"must be 0 < low < high, got {self.friction_bounds}")
        if self.input_hold not in ("mean", "zoh"):
            raise bad("input_hold", f"must be 'mean' or 'zoh', got {self.input_hold!r}")
        if not (0 <= self.cholesky_floor < 1e-3):
            raise bad("cholesky_floor", f"must be in [0, 1e-3), got {self.cholesky_floor!r}")

    @property
    def dt_s(self) -> float:
        """Nominal step, s."""
        return 1.0 / self.rate_hz

    @property
    def measurement_variance(self) -> tuple[float, float, float]:
        """Diagonal of R, in the units of ``measurement_std`` squared."""
        return tuple(s * s for s in self.measurement_std)  # type: ignore[return-value]

    def merwe_weights(self) -> tuple[float, list[float], list[float]]:
        """``(n + λ, Wm, Wc)`` of the Merwe scaled sigma points (2n + 1 weights)."""
        n = NZ
        lam = self.alpha**2 * (n + self.kappa) - n
        c = 0.5 / (n + lam)
        wm = [lam / (n + lam)] + [c] * (2 * n)
        wc = [lam / (n + lam) + 1.0 - self.alpha**2 + self.beta] + [c] * (2 * n)
        return n + lam, wm, wc
