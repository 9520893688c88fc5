"""Replaying a simulator log with the configuration the simulator ran reproduces the commands
it sent on CAN, and the plans in force behave as the paper's low level (III-C)."""

from __future__ import annotations

import numpy as np
import pytest

from lapkit.plans import PlansInForce


class _Reference:
    """A reference whose every state is 100 and every input 7 (to tell it from plans)."""

    def states_at(self, s):
        return np.full((len(s), 11), 100.0)

    def inputs_at(self, s):
        return np.full((len(s), 4), 7.0)


def test_the_previous_plan_covers_the_lookahead_gap():
    """A new plan starts ~50 ms ahead of the car: before its start the previous plan is in
    force, not the reference (the simulator's low level once fell back to the reference
    there, a 10 ms steering glitch at every activation)."""
    plans = PlansInForce(_Reference())
    s_old = np.array([0.0, 3.0, 6.0])
    plans.push(s_old, np.tile(np.array([1.0, 2.0, 3.0])[:, None], 11), np.ones((2, 4)))
    s_new = np.array([1.5, 4.5, 7.5])
    plans.push(s_new, np.tile(np.array([10.0, 20.0, 30.0])[:, None], 11), 2 * np.ones((2, 4)))
    x = plans.states_at([1.0, 3.0, 7.0, 9.0])[:, 0]
    np.testing.assert_allclose(x, [1.0 + 1.0 / 3.0, 20.0 - 10.0 / 2.0, 20.0 + 10.0 * 2.5 / 3.0,
                                   100.0])
    u = plans.inputs_at([1.0, 1.5, 7.4, 7.6])[:, 0]
    np.testing.assert_allclose(u, [1.0, 2.0, 2.0, 7.0])


@pytest.fixture(scope="module")
def replayed(short_sim_replay, short_sim_run):
    session, _, result, _ = short_sim_replay
    return session, result, short_sim_run[2]


def test_replay_reproduces_the_live_commands(replayed):
    """Measured (200 m, 116 compared solves): steering median 3.7e-4 / p95 1.0e-3 rad, drive
    torque 1.9 / 79 N m (the largest at the start, while the two UKFs settle), docs/replay.md.
    What differs between the live and the replayed controller's inputs: the sensor noise
    (the live loop's draws against the logged OxTS channels' own, σ 0.02 m in e, ~1e-3 rad
    in Δφ), s from the plant against s projected from noisy positions, the UKF's estimate
    (fed the plant's torques live, the logged feedback here), and the CAN encoding (1e-4 rad,
    0.5 N m). The bounds are about three times what those differences produce."""
    _, result, _ = replayed
    ag = result.meta["agreement"]
    assert ag["steer_cmd_rad"]["n"] > 100
    assert ag["steer_cmd_rad"]["median"] < 1.2e-3 and ag["steer_cmd_rad"]["p95"] < 3e-3
    assert ag["drive_torque_cmd_nm"]["median"] < 10.0
    assert ag["drive_torque_cmd_nm"]["p95"] < 250.0
    for axle in ("front", "rear"):  # no braking in the first 200 m: both stay off
        assert ag[f"brake_torque_{axle}_cmd_nm"]["p95"] < 5.0


def test_replay_statistics_match_the_live_solves(replayed):
    """Same controller, same states to noise: the iteration count and success share of the
    replayed solves are those the simulator recorded for its own solves."""
    _, result, sim = replayed
    ov = result.meta["overall"]
    live_iters = np.asarray(sim.solves["iterations"], float)
    assert ov["solves"] == pytest.approx(live_iters.size, abs=2)
    assert ov["iterations_mean"] == pytest.approx(live_iters.mean(), rel=0.15)
    assert ov["failures"] <= np.sum(~sim.solves["success"]) + 2
    # the UKF's estimate, fed the logged signals, follows the live one
    live = sim.samples["mu_front_est"][-1], sim.samples["mu_rear_est"][-1]
    ukf = result.ukf
    assert ukf["mu_front"].iat[-1] == pytest.approx(live[0], abs=0.02)  # measured 0.006
    assert ukf["mu_rear"].iat[-1] == pytest.approx(live[1], abs=0.02)  # measured 0.005
