"""Offline tuning of the UKF (paper section IV-A): process noise and initial friction variance.

Cost of one candidate ``(Q, σ²)`` over a dataset of runs (paper Eq. tuning):

1. run the UKF over each run from its own initial friction guess;
2. from every sample i, predict ``(r, V, β)`` open loop over ``horizon_s`` with the model,
   started at the measured state, the UKF's ``dF_z`` and held friction ``μ̂_i`` (the "open-loop
   predictions parameterised by its estimates"), with the logged inputs;
3. ``J = Σ_runs [ mean_i Σ_ch ((y_pred − y_meas)/σ_ch)² / 3
   + w_μ mean_i Σ_axle (μ̂ − μ_true)² / (2 s_μ²) ]`` — prediction errors normalised by the
   measurement noise σ_ch, friction errors by ``friction_scale`` s_μ (0.01 counts as 1).

``scipy.optimize.minimize(method="L-BFGS-B")`` over ``log(Q_diag, σ²)`` within bounds, with a
forward-difference gradient whose ``(1 + n_params) × n_runs`` evaluations run in parallel
processes; each job is deterministic and the sum is taken in a fixed order, so the result does
not depend on the number of workers.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize

from lapkit.model.dynamics import VehicleModel
from lapkit.ukf.estimator import FrictionUKF, log_arrays
from lapkit.ukf.settings import NZ, UkfError, UkfSettings
from lapkit.vehicle.params import VehicleParams


@dataclass(frozen=True)
class TuningRun:
    """One dataset entry: a log, the believed true friction, and the filter's initial guess."""

    log: Mapping[str, Any]
    #: Believed truth, scalar or one value per sample.
    mu_front_true: Any
    mu_rear_true: Any
    mu_front0: float
    mu_rear0: float


@dataclass(frozen=True)
class TuneSettings:
    """Bounds and options of :func:`tune`."""

    #: Bounds of the Q spectral densities of (r, V, β, μ_f, μ_r) (units of UkfSettings).
    q_bounds: tuple[tuple[float, float], ...] = (
        (1e-6, 1e-1),
        (1e-5, 1.0),
        (1e-8, 1e-2),
        (1e-8, 1e-3),
        (1e-8, 1e-3),
    )
    #: Bounds of the initial friction variance, -².
    variance_bounds: tuple[float, float] = (1e-4, 0.1)
    #: Open-loop prediction horizon, s.
    horizon_s: float = 0.25
    #: Weight w_μ and scale s_μ of the friction term, -, -.
    friction_weight: float = 1.0
    friction_scale: float = 0.01
    #: L-BFGS-B iterations and forward-difference step in log space.
    maxiter: int = 15
    fd_step: float = 0.05
    #: Worker processes (None: os.cpu_count(); 1: in this process).
    workers: int | None = None


@dataclass
class TuneResult:
    """Outcome of :func:`tune`."""

    settings: UkfSettings
    cost_initial: float
    cost: float
    n_evaluations: int
    success: bool
    message: str
    history: list[float] = field(default_factory=list)


def settings_with(settings: UkfSettings, theta: np.ndarray) -> UkfSettings:
    """``settings`` with ``Q`` and ``σ²`` from ``theta = log([q_1..q_5, σ²])``."""
    values = np.exp(np.asarray(theta, dtype=float))
    return dataclasses.replace(
        settings,
        process_noise_psd=tuple(float(v) for v in values[:NZ]),
        initial_friction_variance=float(values[NZ]),
    )


def _as_series(value: Any, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    return np.full(n, float(arr)) if arr.ndim == 0 else arr.reshape(-1)


def run_cost(ukf: FrictionUKF, run: TuningRun, tune_settings: TuneSettings) -> float:
    """The cost of one run with the filter's current settings (see the module docstring)."""
    t, W, Z = log_arrays(run.log)
    est = ukf.run(run.log, mu_front0=run.mu_front0, mu_rear0=run.mu_rear0)
    n = t.size
    dts = np.diff(t)
    horizon = max(1, round(tune_settings.horizon_s / float(np.median(dts))))
    m = n - horizon
    if m < 1:
        raise UkfError(f"tune: a run has {n} samples, fewer than the horizon ({horizon})")
    Ws = 0.5 * (W[:-1] + W[1:]) if ukf.settings.input_hold == "mean" else W[:-1]
    rk4 = ukf.functions(float(np.median(dts))).rk4.map(m)
    y = np.vstack([Z[:m].T, est.dfz_n[:m]])
    mu = est.state[:m, 3:5].T
    for j in range(horizon):
        y = np.asarray(rk4(y, mu, Ws[j : j + m].T, dts[j : j + m][None, :]))
    sigma = np.asarray(ukf.settings.measurement_std)
    err = (y[:3].T - Z[horizon:]) / sigma
    j_y = float(np.nanmean(np.sum(err**2, axis=1))) / 3.0
    if not math.isfinite(j_y):
        return 1e12  # a diverged prediction: a large, finite cost keeps L-BFGS-B going
    mu_f, mu_r = _as_series(run.mu_front_true, n), _as_series(run.mu_rear_true, n)
    j_mu = float(np.mean((est.mu_front - mu_f) ** 2 + (est.mu_rear - mu_r) ** 2)) / 2.0
    return j_y + tune_settings.friction_weight * j_mu / tune_settings.friction_scale**2


# -- worker-process context -----------------------------------------------------------------
_CONTEXT: dict[str, Any] = {}


def _init_worker(vehicle, settings, runs, tune_settings) -> None:
    _CONTEXT.update(vehicle=vehicle, settings=settings, runs=runs, tune=tune_settings, filters={})


def _job(args: tuple[int, tuple[float, ...]]) -> float:
    index, theta = args
    settings = settings_with(_CONTEXT["settings"], np.asarray(theta))
    filters = _CONTEXT["filters"]
    if "ukf" not in filters:
        filters["ukf"] = FrictionUKF(_CONTEXT["vehicle"], settings)
    ukf = filters["ukf"]
    # Q and σ² are inputs of the compiled step, so one filter serves every candidate.
    ukf.retune(settings.process_noise_psd, settings.initial_friction_variance)
    return run_cost(ukf, _CONTEXT["runs"][index], _CONTEXT["tune"])


class _Evaluator:
    """Evaluates ``Σ_runs cost`` for many parameter vectors at once, in order."""

    def __init__(self, vehicle, settings, runs, tune_settings) -> None:
        self.n_runs = len(runs)
        self.n_evaluations = 0
        args = (vehicle, settings, list(runs), tune_settings)
        workers = tune_settings.workers
        self.pool = None
        if workers is None or workers > 1:
            ctx = multiprocessing.get_context("spawn")
            self.pool = ProcessPoolExecutor(
                max_workers=workers, mp_context=ctx, initializer=_init_worker, initargs=args
            )
        else:
            _init_worker(*args)

    def costs(self, thetas: Sequence[np.ndarray]) -> list[float]:
        jobs = [(i, tuple(float(v) for v in th)) for th in thetas for i in range(self.n_runs)]
        self.n_evaluations += len(thetas)
        pool = self.pool
        values = [_job(j) for j in jobs] if pool is None else list(pool.map(_job, jobs))
        out = []
        for k in range(len(thetas)):
            total = 0.0
            for v in values[k * self.n_runs : (k + 1) * self.n_runs]:
                total += v
            out.append(total)
        return out

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown()


def _vehicle_params(vehicle: VehicleParams | VehicleModel) -> VehicleParams:
    return vehicle.vehicle if isinstance(vehicle, VehicleModel) else vehicle


def tuning_cost(
    vehicle: VehicleParams | VehicleModel,
    runs: Sequence[TuningRun],
    settings: UkfSettings | None = None,
    tune_settings: TuneSettings | None = None,
) -> float:
    """The tuning cost of ``settings`` over ``runs`` (no optimisation)."""
    settings = settings or UkfSettings()
    tune_settings = tune_settings or TuneSettings()
    theta = np.log(np.r_[settings.process_noise_psd, settings.initial_friction_variance])
    ev = _Evaluator(_vehicle_params(vehicle), settings, runs, tune_settings)
    try:
        return ev.costs([theta])[0]
    finally:
        ev.close()


def tune(
    vehicle: VehicleParams | VehicleModel,
    runs: Sequence[TuningRun],
    settings: UkfSettings | None = None,
    tune_settings: TuneSettings | None = None,
) -> TuneResult:
    """Choose ``process_noise_psd`` and ``initial_friction_variance`` by L-BFGS-B (log space)
    starting from ``settings``; returns the tuned settings and the cost before and after."""
    if not runs:
        raise UkfError("tune: the dataset is empty")
    settings = settings or UkfSettings()
    ts = tune_settings or TuneSettings()
    if len(ts.q_bounds) != NZ:
        raise UkfError(f"tune: q_bounds needs {NZ} (low, high) pairs")
    bounds = [(math.log(lo), math.log(hi)) for lo, hi in (*ts.q_bounds, ts.variance_bounds)]
    theta0 = np.log(np.r_[settings.process_noise_psd, settings.initial_friction_variance])
    theta0 = np.clip(theta0, [b[0] for b in bounds], [b[1] for b in bounds])
    ev = _Evaluator(_vehicle_params(vehicle), settings, runs, ts)
    history: list[float] = []

    def fun(theta):
        # Forward differences, stepping inwards at an upper bound.
        steps = [
            ts.fd_step if theta[i] + ts.fd_step <= bounds[i][1] else -ts.fd_step
            for i in range(theta.size)
        ]
        points = [theta] + [theta + steps[i] * np.eye(theta.size)[i] for i in range(theta.size)]
        values = ev.costs(points)
        history.append(values[0])
        grad = np.array([(values[i + 1] - values[0]) / steps[i] for i in range(theta.size)])
        return values[0], grad

    try:
        res = minimize(
            fun, theta0, jac=True, method="L-BFGS-B", bounds=bounds, options={"maxiter": ts.maxiter}
        )
    finally:
        ev.close()
    return TuneResult(
        settings_with(settings, res.x),
        float(history[0]),
        float(res.fun),
        ev.n_evaluations,
        bool(res.success),
        str(res.message),
        history,
    )
