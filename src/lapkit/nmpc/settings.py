"""Settings of the online NMPC (paper section III): horizon, weights, solver."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from lapkit.errors import InputError, ParameterError

#: the NLP solvers a :class:`SolverConfig` may name
METHODS = ("ipopt", "fatrop", "sqp", "rti")


@dataclass(frozen=True)
class NmpcWeights:
    """Cost weights (paper section III-A). Every running term is multiplied by its step
    ``ds_i`` [m], so the weights are per metre of horizon. Units in the comments."""

    track_bound: float = 3000.0  #: w_tb, on the bound violation slack², 1/m³
    sideslip_bound: float = 3000.0  #: w_β, on the sideslip violation slack², 1/(rad² m)
    lateral_error: float = 2e-4  #: w_e, on e², 1/m³ (small: the NMPC may leave the line)
    time: float = 1.0  #: w_t, on dt = ds/ṡ, 1/m (s per metre of horizon)
    slip_angle_front: float = 1e-3  #: w_α, on α_f², 1/(rad² m)
    speed: float = 2e-5  #: w_V, on (V − V_ref)², s²/m³
    brake_torque: float = 2e-10  #: w_τbrake, on (τ_brake − τ_brake,ref)², 1/(N² m³)
    friction: float = 30.0  #: w_F, on the friction-circle excess slack², 1/m
    engine_envelope: float = 1e4  #: on the (τ − τ_max)/3 kN m excess slack², 1/m
    steer_accel: float = 2e-4  #: w_δ̈, on δ̈², s⁴/(rad² m)
    drive_torque_accel: float = 1e-13  #: w_τ̈, on τ̈², s⁴/(N² m³)
    brake_rate: float = 1e-13  #: w_τ̇, on (τ̇_brake − τ̇_brake,ref)², s²/(N² m³)
    terminal_sideslip: float = 1e-2  #: w_β̇N, on (β̇ + k_β β)² ds_N
    terminal_error: float = 1e-3  #: w_ėN, on (ė + k_e e)² ds_N
    k_sideslip_1ps: float = 5.0  #: k_β, first-order rate of the terminal sideslip, 1/s
    k_error_1ps: float = 1.0  #: k_ė, first-order rate of the terminal lateral error, 1/s
    #: on (τ_bf − r τ_br)² when a static ratio is imposed, 1/(N² m³). Measured through the
    #: E1 zone (docs/reproduce.md): at 1e-7 a ratio of 5 sagged to 3.6 median (2.9 at p5)
    #: once the front saturated; 1e-4 holds 3 and 5 within 0.1 % at the same lap time
    static_brake_ratio: float = 1e-4


@dataclass(frozen=True)
class NmpcSettings:
    """Horizon and formulation switches. Defaults are the paper's."""

    #: spatial steps of the horizon, m: 5 × 3 m then 15 × 7 m = 120 m over 20 intervals
    steps_m: tuple[float, ...] = (3.0,) * 5 + (7.0,) * 15
    mu_limit: float = 0.95  #: fraction of the *estimated* friction the plan may use
    max_sideslip_rad: float = 0.15
    edge_clearance_m: float = 0.2  #: beyond half the body width
    lookahead_s: float = 0.05  #: t_lookahead, s (paper III-B-1)
    tau_bb: bool = True  #: model the yaw moment of the lateral brake split
    load_transfer: bool = True  #: dynamic brake balance with load transfer
    static_brake_ratio: float | None = None  #: with load_transfer=False: τ_f/τ_r = r (slack)
    weights: NmpcWeights = field(default_factory=NmpcWeights)

    def __post_init__(self) -> None:
        if not 0 < self.mu_limit <= 1:
            raise ParameterError(f"must be in (0, 1], got {self.mu_limit}", source="mu_limit")
        if not self.steps_m or not all(ds > 0 for ds in self.steps_m):
            raise ParameterError(f"the horizon's steps must be > 0 m, got {self.steps_m}",
                                 source="steps_m")
        if not self.lookahead_s >= 0:
            raise ParameterError(f"must be >= 0 s, got {self.lookahead_s}",
                                 source="lookahead_s")

    @property
    def horizon_m(self) -> float:
        return float(sum(self.steps_m))

    def margin_m(self, vehicle) -> float:
        """How far inside each track edge the car's centre must stay: half the body width
        plus ``edge_clearance_m``, m."""
        return 0.5 * vehicle.chassis.body_width_m + self.edge_clearance_m

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class SolverConfig:
    """How the NLP is solved. The first preset is the paper's configuration."""

    name: str = "paper"
    #: "ipopt", "fatrop" (structure-exploiting interior point), "sqp" (Gauss-Newton SQP with
    #: HPIPM, iterated to convergence) or "rti" (one such SQP step per call)
    method: str = "ipopt"
    max_iter: int = 50
    tol: float = 1e-6
    compiled: bool = False  #: C code generated and compiled (cached on disk by hash)
    warm_start_dual: bool = False
    #: IPOPT on :attr:`NmpcProblem.compact` (ζ_k = x_{k+1}, u_{k−1} and X_0 substituted
    #: out: the same problem, a third fewer variables and rows)
    compact: bool = False
    #: interior point: the shifted warm start's SDIRK2 stage states solved for its nodes and
    #: inputs and its end node integrated, inside the timed call
    #: (lapkit.nmpc.stage_newton.StageNewton.consistent_warm_start)
    consistent_warm_start: bool = False
    #: RTI: the preparation phase (stage Newton, linearisation) runs after each call at the
    #: predicted next state, so that a call only solves the QP (Nmpc.solve_from)
    split: bool = False
    ipopt_options: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ParameterError(f"unknown method {self.method!r} (known: {', '.join(METHODS)})",
                                 source=f"solver configuration {self.name!r}")
        if not (self.max_iter >= 1 and self.tol > 0):
            raise ParameterError(f"max_iter must be >= 1 and tol > 0, got {self.max_iter}, "
                                 f"{self.tol}", source=f"solver configuration {self.name!r}")

    def to_dict(self) -> dict:
        return asdict(self)


_WARM_IPOPT = {"warm_start_init_point": "yes", "mu_init": 1e-3,
               "warm_start_bound_push": 1e-6, "warm_start_mult_bound_push": 1e-6,
               "mu_strategy": "monotone"}
#: mu_max = μ₀: the adaptive oracle may not push μ above where the warm start puts it (the
#: cap that halved the reference solve, docs/reference.md). Full lap, ipopt-compact-c: the
#: same median, p99 −21 % and 0 instead of 5 failed solves (docs/nmpc.md)
_ADAPTIVE_IPOPT = {**_WARM_IPOPT, "mu_strategy": "adaptive", "mumps_scaling": 0,
                   "mumps_permuting_scaling": 0, "mu_max": _WARM_IPOPT["mu_init"]}

#: The solver configurations compared by bench/nmpc.py, the paper's first.
PRESETS: dict[str, SolverConfig] = {
    "paper": SolverConfig(),
    "ipopt-warm": SolverConfig(name="ipopt-warm", warm_start_dual=True,
                               ipopt_options=_WARM_IPOPT),
    # the same, the NLP's functions compiled to C (lapkit.codegen, cached by hash)
    "ipopt-warm-c": SolverConfig(name="ipopt-warm-c", warm_start_dual=True, compiled=True,
                                 ipopt_options=_WARM_IPOPT),
    # + adaptive μ (IPOPT's quality-function oracle) from the warm start, MUMPS without its
    # own row/column scaling (the NLP is scaled already)
    "ipopt-adaptive-c": SolverConfig(name="ipopt-adaptive-c", warm_start_dual=True,
                                     compiled=True, ipopt_options=_ADAPTIVE_IPOPT),
    # + the identity rows eliminated (NmpcProblem.compact)
    "ipopt-compact-c": SolverConfig(name="ipopt-compact-c", warm_start_dual=True,
                                    compiled=True, compact=True,
                                    ipopt_options=_ADAPTIVE_IPOPT),
    # + the shifted warm start made consistent (stage states solved, end node integrated)
    # and MUMPS ordering by QAMD (full lap: the iterations −16 %, the median −7 % and
    # −13 % with QAMD, docs/nmpc.md)
    "ipopt-consistent-c": SolverConfig(name="ipopt-consistent-c", warm_start_dual=True,
                                       compiled=True, compact=True,
                                       consistent_warm_start=True,
                                       ipopt_options={**_ADAPTIVE_IPOPT,
                                                      "mumps_pivot_order": 6}),
    "fatrop": SolverConfig(name="fatrop", method="fatrop", ipopt_options={"mu_init": 1e-2}),
    # compiled, and μ₀ = 1e-3 (fatrop's μ is monotone and it takes the primal warm start
    # only; 1e-4 and 1e-5 save 2-5 iterations but fail more often in the T2-T3 section)
    "fatrop-c": SolverConfig(name="fatrop-c", method="fatrop", compiled=True,
                             ipopt_options={"mu_init": 1e-3}),
    # SQP on the condensed problem, HPIPM on the stages, the convexified exact Hessian,
    # compiled (lapkit.nmpc.rti): iterated to convergence, or one step per call (RTI)
    "sqp-gn-hpipm": SolverConfig(name="sqp-gn-hpipm", method="sqp", max_iter=50, tol=1e-6,
                                 compiled=True),
    "rti-hpipm": SolverConfig(name="rti-hpipm", method="rti", max_iter=50, compiled=True,
                              split=True),
    # the same step, linearised inside the call once the new state is known
    "rti-hpipm-nosplit": SolverConfig(name="rti-hpipm-nosplit", method="rti", max_iter=50,
                                      compiled=True),
    "tight": SolverConfig(name="tight", max_iter=500, tol=1e-9),
}


def solver_config(config: SolverConfig | str) -> SolverConfig:
    """``config`` itself, or the preset of that name (an unknown name is an
    :class:`~lapkit.errors.InputError` listing the presets)."""
    if isinstance(config, SolverConfig):
        return config
    try:
        return PRESETS[config]
    except (KeyError, TypeError):
        raise InputError(f"unknown solver configuration {config!r} (known: "
                         f"{', '.join(PRESETS)})") from None
