"""The friction UKF: ``predict`` / ``update`` / ``step`` for online use, ``run`` for whole logs."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lapkit.model.dynamics import VehicleModel
from lapkit.ukf.core import N_MEM, N_PRED_IN, N_STEP_IN, N_UPD_IN, UkfFunctions, build_functions
from lapkit.ukf.settings import (
    MEASUREMENT_NAMES,
    NW,
    NY,
    NZ,
    UKF_INPUT_NAMES,
    UKF_STATE_NAMES,
    UkfError,
    UkfSettings,
)
from lapkit.vehicle.params import VehicleParams


class _Buffered:
    """A CasADi function with one packed input and one packed output, called through its
    buffer interface (≈ 0.5 µs overhead instead of ≈ 20 µs for a numpy call)."""

    def __init__(self, fn) -> None:
        self.arg = np.zeros(fn.size1_in(0))
        self.res = np.zeros(fn.size1_out(0))
        self._buf, self._eval = fn.buffer()
        self._buf.set_arg(0, memoryview(self.arg))
        self._buf.set_res(0, memoryview(self.res))

    def __call__(self) -> np.ndarray:
        self._eval()
        return self.res


def _vector(values: Any, names: tuple[str, ...], what: str) -> np.ndarray:
    """A float vector from a mapping (by name) or a sequence (in ``names`` order)."""
    if isinstance(values, Mapping):
        missing = [n for n in names if n not in values]
        if missing:
            raise UkfError(f"{what}: missing {', '.join(missing)}")
        return np.array([float(values[n]) for n in names])
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.size != len(names):
        raise UkfError(f"{what}: needs {len(names)} values ({', '.join(names)}), got {arr.size}")
    return arr


@dataclass(frozen=True)
class UkfEstimates:
    """Filter output over a log: one row per log sample (row 0 is the initial state)."""

    t_s: np.ndarray
    #: Posterior means, (N, 5), columns :data:`UKF_STATE_NAMES`.
    state: np.ndarray
    #: Posterior standard deviations (sqrt of the covariance diagonal), (N, 5).
    std: np.ndarray
    #: Auxiliary load-transfer state dF_z used by the prediction, N.
    dfz_n: np.ndarray
    #: Number of measurement channels used at each sample (0 = update skipped), (N,).
    n_used: np.ndarray
    #: Samples where a non-finite result forced the fallback (state held, covariance repaired).
    n_fallbacks: int = 0
    extra: dict = field(default_factory=dict)

    @property
    def mu_front(self) -> np.ndarray:
        return self.state[:, 3]

    @property
    def mu_rear(self) -> np.ndarray:
        return self.state[:, 4]

    def as_dict(self) -> dict[str, np.ndarray]:
        """Columns by name (states, ``<name>_std``, ``t_s``, ``dfz_n``)."""
        out = {"t_s": self.t_s, "dfz_n": self.dfz_n}
        for i, name in enumerate(UKF_STATE_NAMES):
            out[name] = self.state[:, i]
            out[f"{name}_std"] = self.std[:, i]
        return out


def repair_covariance(P: np.ndarray, floor_rel: float = 1e-12) -> np.ndarray:
    """Nearest symmetric positive-definite matrix by eigenvalue clipping (the slow fallback)."""
    P = 0.5 * (P + P.T)
    if not np.all(np.isfinite(P)):
        raise FloatingPointError("covariance is not finite")
    vals, vecs = np.linalg.eigh(P)
    floor = max(floor_rel * float(np.max(np.abs(vals))), 1e-300)
    vals = np.maximum(vals, floor)
    return (vecs * vals) @ vecs.T


class FrictionUKF:
    """Unscented Kalman filter on ``(r, V, β, μ_f, μ_r)`` (paper section IV).

    Prediction integrates ``VehicleModel.time_derivative`` for every Merwe sigma point (RK4,
    ``ceil(dt / max_substep_s)`` sub-steps, logged inputs held over the step); friction is a
    random walk. An auxiliary load-transfer state ``dF_z`` is integrated with each sigma point
    and advanced to their weighted mean. The update uses the measured ``(r, V, β)``; NaN
    channels are skipped individually.

    >>> ukf = FrictionUKF(load_preset("lc500"))                        # doctest: +SKIP
    >>> ukf.reset(yaw_rate_radps=0.2, speed_mps=30.0, sideslip_rad=0.0, mu_front=0.85,
    ...           mu_rear=0.85)                                        # doctest: +SKIP
    >>> x = ukf.step(inputs, measurement)                              # doctest: +SKIP
    """

    def __init__(
        self, vehicle: VehicleParams | VehicleModel, settings: UkfSettings | None = None
    ) -> None:
        self.model = vehicle if isinstance(vehicle, VehicleModel) else VehicleModel(vehicle)
        self.settings = settings if settings is not None else UkfSettings()
        self._functions: dict[int, tuple[UkfFunctions, _Buffered, _Buffered, _Buffered]] = {}
        self._q = np.asarray(self.settings.process_noise_psd, dtype=float)
        self._r_var = np.asarray(self.settings.measurement_variance, dtype=float)
        tyres = self.model.vehicle.tyres
        self._mem = np.zeros(N_MEM)
        self.n_fallbacks = 0
        self.reset(0.0, 1.0, 0.0, float(tyres.mu_front), float(tyres.mu_rear))

    def retune(self, process_noise_psd=None, initial_friction_variance=None) -> None:
        """Change Q and/or the initial friction variance (inputs of the compiled step: no
        rebuild). Used by :func:`lapkit.ukf.tune.tune`."""
        changes = {}
        if process_noise_psd is not None:
            changes["process_noise_psd"] = tuple(float(v) for v in process_noise_psd)
        if initial_friction_variance is not None:
            changes["initial_friction_variance"] = float(initial_friction_variance)
        self.settings = dataclasses.replace(self.settings, **changes)
        self._q = np.asarray(self.settings.process_noise_psd, dtype=float)

    # -- state ------------------------------------------------------------------------------
    def reset(
        self,
        yaw_rate_radps: float,
        speed_mps: float,
        sideslip_rad: float,
        mu_front: float,
        mu_rear: float,
        *,
        dfz_n: float = 0.0,
        friction_variance: float | None = None,
    ) -> None:
        """Start from measured ``(r, V, β)`` and a friction guess; covariance diag(R, σ², σ²)."""
        var = (
            self.settings.initial_friction_variance
            if friction_variance is None
            else float(friction_variance)
        )
        x = np.array([yaw_rate_radps, speed_mps, sideslip_rad, mu_front, mu_rear], dtype=float)
        if not np.all(np.isfinite(x)) or not (var > 0 and math.isfinite(var)):
            raise UkfError(f"reset: initial state must be finite, got {x.tolist()}, var={var}")
        lo, hi = self.settings.friction_bounds
        x[3:] = np.clip(x[3:], lo, hi)
        self._mem[:NZ] = x
        self._mem[NZ : NZ + NZ * NZ] = np.diag(np.r_[self._r_var, var, var]).ravel(order="F")
        self._mem[N_MEM - 1] = float(dfz_n)

    @property
    def x(self) -> np.ndarray:
        """Posterior (or prior, after ``predict``) mean, copy, order :data:`UKF_STATE_NAMES`."""
        return self._mem[:NZ].copy()

    @property
    def P(self) -> np.ndarray:
        """Covariance, (5, 5), copy."""
        return self._mem[NZ : NZ + NZ * NZ].reshape(NZ, NZ, order="F").copy()

    @property
    def dfz_n(self) -> float:
        """Auxiliary load-transfer state, N (front to rear)."""
        return float(self._mem[N_MEM - 1])

    @property
    def mu_front(self) -> float:
        return float(self._mem[3])

    @property
    def mu_rear(self) -> float:
        return float(self._mem[4])

    # -- functions --------------------------------------------------------------------------
    def n_substeps(self, dt: float) -> int:
        """RK4 sub-steps used for a step of ``dt`` seconds."""
        return max(1, math.ceil(dt / self.settings.max_substep_s - 1e-9))

    def functions(self, dt: float) -> UkfFunctions:
        """The CasADi functions used for a step of ``dt`` (built once per sub-step count)."""
        return self._entry(dt)[0]

    def _entry(self, dt: float):
        n = self.n_substeps(dt)
        if n not in self._functions:
            fns = build_functions(self.model, self.settings, n)
            self._functions[n] = (
                fns,
                _Buffered(fns.predict),
                _Buffered(fns.update),
                _Buffered(fns.step),
            )
        return self._functions[n]

    def _dt(self, dt: float | None) -> float:
        dt = self.settings.dt_s if dt is None else float(dt)
        if not (dt > 0 and math.isfinite(dt)):
            raise UkfError(f"step length must be finite and > 0 s, got {dt!r}")
        return dt

    @staticmethod
    def _measurement(measurement: Any) -> tuple[np.ndarray, np.ndarray]:
        if measurement is None:
            return np.zeros(NY), np.zeros(NY)
        if isinstance(measurement, Mapping):
            z = np.array([float(measurement.get(n, np.nan)) for n in MEASUREMENT_NAMES])
        else:
            z = _vector(measurement, MEASUREMENT_NAMES, "measurement")
        mask = np.isfinite(z).astype(float)
        return np.where(mask > 0, z, 0.0), mask

    def _accept(self, out: np.ndarray, n_mem: int) -> bool:
        total = float(out[:n_mem].sum())
        if total - total == 0.0:  # every entry finite (NaN/inf propagate into the sum)
            return True
        self.n_fallbacks += 1
        return False

    # -- filter -----------------------------------------------------------------------------
    def _inputs(self, inputs: Any, inputs_end: Any) -> np.ndarray:
        w = _vector(inputs, UKF_INPUT_NAMES, "inputs")
        if inputs_end is not None and self.settings.input_hold == "mean":
            w = 0.5 * (w + _vector(inputs_end, UKF_INPUT_NAMES, "inputs_end"))
        return w

    def predict(
        self, inputs: Any, dt: float | None = None, *, inputs_end: Any = None
    ) -> np.ndarray:
        """Propagate over ``dt`` (default 1/rate) with logged ``inputs`` (:data:`UKF_INPUT_NAMES`,
        mapping or sequence) at the start of the step; with ``inputs_end`` (the sample at its
        end) and ``settings.input_hold == "mean"`` the step uses their mean. Returns the prior
        mean."""
        dt = self._dt(dt)
        w = self._inputs(inputs, inputs_end)
        _, pred, _, _ = self._entry(dt)
        a = pred.arg
        a[:N_MEM] = self._mem
        a[N_MEM : N_MEM + NW] = w
        a[N_MEM + NW] = dt
        a[N_MEM + NW + 1 : N_PRED_IN] = self._q
        out = pred()
        if self._accept(out, N_MEM):
            self._mem[:] = out
        else:
            self._fallback_predict(dt)
        return self.x

    def update(self, measurement: Any) -> np.ndarray:
        """Correct with measured ``(r, V, β)`` (mapping or sequence); NaN or missing channels are
        skipped, ``None`` skips the update. Returns the posterior mean."""
        z, mask = self._measurement(measurement)
        if not mask.any():
            return self.x
        _, _, upd, _ = self._entry(self.settings.dt_s)
        b = upd.arg
        b[: NZ + NZ * NZ] = self._mem[: NZ + NZ * NZ]
        k = NZ + NZ * NZ
        b[k : k + NY], b[k + NY : k + 2 * NY], b[k + 2 * NY : N_UPD_IN] = self._r_var, z, mask
        out = upd()
        if self._accept(out, NZ + NZ * NZ):
            self._mem[: NZ + NZ * NZ] = out
        else:
            self._repair()
        return self.x

    def step(
        self, inputs: Any, measurement: Any, dt: float | None = None, *, inputs_end: Any = None
    ) -> np.ndarray:
        """``predict(inputs, dt, inputs_end=...)`` then ``update(measurement)`` in one call."""
        dt = self._dt(dt)
        w = self._inputs(inputs, inputs_end)
        z, mask = self._measurement(measurement)
        self._step_packed(w, dt, z, mask)
        return self.x

    def _step_packed(self, w: np.ndarray, dt: float, z: np.ndarray, mask: np.ndarray) -> None:
        _, _, _, stp = self._entry(dt)
        a = stp.arg
        a[:N_MEM] = self._mem
        a[N_MEM : N_MEM + NW] = w
        a[N_MEM + NW] = dt
        a[N_MEM + NW + 1 : N_PRED_IN] = self._q
        a[N_PRED_IN : N_PRED_IN + NY] = self._r_var
        a[N_PRED_IN + NY : N_PRED_IN + 2 * NY] = z
        a[N_PRED_IN + 2 * NY : N_STEP_IN] = mask
        out = stp()
        if self._accept(out, N_MEM):
            self._mem[:] = out
            return
        self._fallback(w, dt, z, mask)

    def _fallback(self, w: np.ndarray, dt: float, z: np.ndarray, mask: np.ndarray) -> None:
        # Repair the covariance, redo predict and update separately; a part that is still not
        # finite is skipped (the state is held) instead of poisoning the filter.
        self._repair()
        self.predict(w, dt)
        self.update(np.where(mask > 0, z, np.nan))

    def _fallback_predict(self, dt: float) -> None:
        """Hold the mean, add the process noise and repair the covariance."""
        P = self.P + np.diag(self._q * dt)
        self._mem[NZ : NZ + NZ * NZ] = self._safe(P).ravel(order="F")

    def _repair(self) -> None:
        self._mem[NZ : NZ + NZ * NZ] = self._safe(self.P).ravel(order="F")

    def _safe(self, P: np.ndarray) -> np.ndarray:
        try:
            return repair_covariance(P, self.settings.cholesky_floor)
        except (FloatingPointError, np.linalg.LinAlgError):
            var = self.settings.initial_friction_variance
            return np.diag(np.r_[self._r_var, var, var])

    # -- whole logs -------------------------------------------------------------------------
    def run(
        self,
        log: Mapping[str, Any],
        *,
        mu_front0: float | None = None,
        mu_rear0: float | None = None,
        friction_variance: float | None = None,
        dfz0_n: float = 0.0,
    ) -> UkfEstimates:
        """Filter a whole log (columns ``t_s``, :data:`UKF_INPUT_NAMES`,
        :data:`MEASUREMENT_NAMES`; NaN = missing). Sample 0 initialises ``(r, V, β)``; sample k
        is predicted from k−1 (inputs: ``settings.input_hold``), then updated with its
        measurement."""
        t, W, Z = log_arrays(log)
        tyres = self.model.vehicle.tyres
        z0 = Z[0]
        if not np.all(np.isfinite(z0)):
            raise UkfError("run: the first sample needs finite yaw rate, speed and sideslip")
        self.reset(
            z0[0],
            z0[1],
            z0[2],
            tyres.mu_front if mu_front0 is None else mu_front0,
            tyres.mu_rear if mu_rear0 is None else mu_rear0,
            dfz_n=dfz0_n,
            friction_variance=friction_variance,
        )
        n = t.size
        masks = np.isfinite(Z)
        dts = np.diff(t)
        Ws = 0.5 * (W[:-1] + W[1:]) if self.settings.input_hold == "mean" else W[:-1]
        # Everything but the filter memory, per step, in the packed layout of the fused step.
        rest = np.column_stack(
            [
                Ws,
                dts,
                np.broadcast_to(self._q, (n - 1, NZ)),
                np.broadcast_to(self._r_var, (n - 1, NY)),
                np.where(masks, Z, 0.0)[1:],
                masks[1:].astype(float),
            ]
        )
        mem = np.empty((n, N_MEM))
        mem[0] = self._mem
        fallbacks0 = self.n_fallbacks
        current = None
        for k in range(1, n):
            n_sub = self.n_substeps(dts[k - 1])
            if n_sub != current:
                stp, current = self._entry(dts[k - 1])[3], n_sub
                arg, res, ev = stp.arg, stp.res, stp._eval
            arg[:N_MEM] = self._mem
            arg[N_MEM:] = rest[k - 1]
            ev()
            total = float(res.sum())
            if total - total == 0.0:  # all finite
                self._mem[:] = res
            else:
                self.n_fallbacks += 1
                r = rest[k - 1]
                self._fallback(r[:NW], float(r[NW]), r[NW + 1 + NZ + NY :][:NY], r[-NY:])
            mem[k] = self._mem
        diag = np.arange(NZ) * (NZ + 1) + NZ
        n_used = masks.sum(axis=1)
        n_used[0] = NY
        return UkfEstimates(
            t,
            mem[:, :NZ].copy(),
            np.sqrt(np.maximum(mem[:, diag], 0.0)),
            mem[:, N_MEM - 1].copy(),
            n_used,
            self.n_fallbacks - fallbacks0,
        )


def log_arrays(log: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t (N,), inputs (N, 12), measurements (N, 3))`` from a log mapping, checked."""
    needed = ("t_s", *UKF_INPUT_NAMES, *MEASUREMENT_NAMES)
    missing = [k for k in needed if k not in log]
    if missing:
        raise UkfError(f"log: missing column(s) {', '.join(missing)}")
    t = np.asarray(log["t_s"], dtype=float).reshape(-1)
    if t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise UkfError("log: 't_s' must be finite, strictly increasing, with >= 2 samples")
    W = np.column_stack([np.asarray(log[k], dtype=float).reshape(-1) for k in UKF_INPUT_NAMES])
    Z = np.column_stack([np.asarray(log[k], dtype=float).reshape(-1) for k in MEASUREMENT_NAMES])
    if W.shape[0] != t.size or Z.shape[0] != t.size:
        raise UkfError("log: every column must have as many samples as 't_s'")
    if not np.all(np.isfinite(W)):
        bad = [UKF_INPUT_NAMES[j] for j in range(NW) if not np.all(np.isfinite(W[:, j]))]
        raise UkfError(f"log: input column(s) {', '.join(bad)} contain NaN/inf")
    return t, W, Z
