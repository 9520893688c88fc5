"""Benchmark: time per step of lapkit's FrictionUKF vs filterpy's UnscentedKalmanFilter.

Same problem for both: the LC 500 on a simulated Thunderhill West lap (cornering at 0.85 g),
62.5 Hz, the same settings and data. filterpy gets the fastest model we can give it: lapkit's
own compiled CasADi RK4 step (the one inside the fused UKF step), called per sigma point
through CasADi's buffer interface, so the ratio measures the filter, not a slow model.

    .venv/bin/python bench/ukf.py            # table
    .venv/bin/python bench/ukf.py --json     # one JSON object
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import shutil
import time

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from lapkit.track import load_track
from lapkit.ukf import FrictionUKF, UkfSettings, log_arrays
from lapkit.ukf.synthetic import simulate
from lapkit.vehicle import load_preset


def _filterpy(ukf: FrictionUKF, settings: UkfSettings, dt: float):
    rk4 = ukf.functions(dt).rk4
    buf, ev = rk4.buffer()
    y, mu, w, dtv, out = np.zeros(4), np.zeros(2), np.zeros(12), np.array([dt]), np.zeros(4)
    for i, a in enumerate((y, mu, w, dtv)):
        buf.set_arg(i, memoryview(a))
    buf.set_res(0, memoryview(out))
    # keep the buffer and every array it points to alive as long as fx exists
    state = {"dfz": 0.0, "dfz_sigma": [], "keep": (buf, y, mu, w, dtv, out)}

    def fx(s, _dt):
        y[0:3] = s[0:3]
        y[3] = state["dfz"]
        mu[:] = s[3:5]
        ev()
        state["dfz_sigma"].append(out[3])
        return np.r_[out[0:3], s[3:5]]

    points = MerweScaledSigmaPoints(
        5, alpha=settings.alpha, beta=settings.beta, kappa=settings.kappa
    )
    peer = UnscentedKalmanFilter(dim_x=5, dim_z=3, dt=dt, hx=lambda s: s[0:3], fx=fx, points=points)
    peer.Q = np.diag(settings.process_noise_psd) * dt
    peer.R = np.diag(settings.measurement_variance)
    return peer, w, state


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--steps", type=int, default=3000, help="steps timed per filter")
    args = ap.parse_args(argv)

    vehicle = load_preset("lc500")
    settings = UkfSettings()
    run = simulate(
        vehicle,
        duration_s=args.steps / 62.5 + 1.0,
        track=load_track("thunderhill_west"),
        mu_front=0.94,
        mu_rear=0.98,
        seed=1,
    )
    t, W, Z = log_arrays(run.log)
    dt = float(t[1] - t[0])
    Wm = 0.5 * (W[:-1] + W[1:])
    n = min(args.steps, len(t) - 1)

    ukf = FrictionUKF(vehicle, settings)
    ukf.reset(*Z[0], 0.85, 0.85)
    ukf.step(Wm[0], Z[1], dt)  # build and warm up
    ukf.reset(*Z[0], 0.85, 0.85)
    ours = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter_ns()
        ukf.step(Wm[k], Z[k + 1], dt)
        ours[k] = time.perf_counter_ns() - t0

    peer, w_buf, state = _filterpy(ukf, settings, dt)
    peer.x = np.r_[Z[0], 0.85, 0.85]
    peer.P = np.diag(np.r_[settings.measurement_variance, [settings.initial_friction_variance] * 2])
    theirs = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter_ns()
        w_buf[:] = Wm[k]
        state["dfz_sigma"] = []
        peer.predict()
        state["dfz"] = float(np.dot(peer.Wm, state["dfz_sigma"]))
        peer.update(Z[k + 1])
        theirs[k] = time.perf_counter_ns() - t0
    agree = float(np.max(np.abs(ukf.x - peer.x)))

    jit = None
    if shutil.which("gcc") or shutil.which("cc"):
        ukfj = FrictionUKF(vehicle, dataclasses.replace(settings, jit=True))
        ukfj.reset(*Z[0], 0.85, 0.85)
        ukfj.step(Wm[0], Z[1], dt)
        ukfj.reset(*Z[0], 0.85, 0.85)
        tj = np.empty(n)
        for k in range(n):
            t0 = time.perf_counter_ns()
            ukfj.step(Wm[k], Z[k + 1], dt)
            tj[k] = time.perf_counter_ns() - t0
        jit = float(np.median(tj)) / 1e3

    ukf2 = FrictionUKF(vehicle, settings)
    log = {k: v[: n + 1] for k, v in run.log.items()}
    ukf2.run(log)
    t0 = time.perf_counter()
    ukf2.run(log, mu_front0=0.85, mu_rear0=0.85)
    batch = (time.perf_counter() - t0) / n * 1e6

    result = {
        "steps": n,
        "dt_s": dt,
        "rk4_substeps": ukf.n_substeps(dt),
        "lapkit_step_median_us": float(np.median(ours)) / 1e3,
        "lapkit_step_p90_us": float(np.percentile(ours, 90)) / 1e3,
        "lapkit_run_per_step_us": batch,
        "lapkit_step_jit_median_us": jit,
        "filterpy_step_median_us": float(np.median(theirs)) / 1e3,
        "filterpy_step_p90_us": float(np.percentile(theirs, 90)) / 1e3,
        "speedup": float(np.median(theirs) / np.median(ours)),
        "final_state_max_abs_diff": agree,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(f"UKF step, LC 500, {n} steps at {1 / dt:g} Hz, RK4 x{result['rk4_substeps']}")
        print(f"{'filter':<34}{'median us':>10}{'p90 us':>10}")
        print(
            f"{'lapkit FrictionUKF.step':<34}{result['lapkit_step_median_us']:>10.1f}"
            f"{result['lapkit_step_p90_us']:>10.1f}"
        )
        print(f"{'lapkit FrictionUKF.run (per step)':<34}{batch:>10.1f}{'':>10}")
        if jit is not None:
            print(f"{'lapkit FrictionUKF.step, jit=True':<34}{jit:>10.1f}{'':>10}")
        print(
            f"{'filterpy UnscentedKalmanFilter':<34}{result['filterpy_step_median_us']:>10.1f}"
            f"{result['filterpy_step_p90_us']:>10.1f}"
        )
        print(
            f"ratio filterpy / lapkit: {result['speedup']:.1f}x   "
            f"(final states agree to {agree:.1e})"
        )
    return result


if __name__ == "__main__":
    main()
