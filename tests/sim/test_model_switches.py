"""The controller's model switches of the paper's comparisons, from the command line and the
library: a static brake ratio (with load transfer off), no τ_bb, no load transfer, and the
per-axle initial friction."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lapkit.sim.loop import SimSettings, simulate_closed_loop
from tests._cli import run_main
from tests._mcap import lapkit_rows

pytestmark = pytest.mark.slow  # four short closed loops through T1's braking (≈ 30 s)

#: T1's braking zone of Thunderhill West
ZONE = {"s0_m": 240.0, "distance_m": 80.0}


def _brake_ratio(result) -> np.ndarray:
    """Front over rear brake torque of the plant's actuators where the car brakes hard."""
    s = result.samples
    front = -(s["brake_torque_fl_nm"] + s["brake_torque_fr_nm"])
    rear = -(s["brake_torque_rl_nm"] + s["brake_torque_rr_nm"])
    braking = front + rear > 2000.0
    assert braking.sum() >= 20
    return front[braking] / rear[braking]


@pytest.fixture(scope="module")
def runs(thw_reference):
    track, vehicle, _, reference = thw_reference
    out = {}
    for name, switches in (("dynamic", {}),
                           ("static", {"load_transfer": False, "static_brake_ratio": 1.0}),
                           ("no_tau_bb", {"tau_bb": False})):
        # measured with the converged controller (docs/simulator.md)
        out[name] = simulate_closed_loop(vehicle, track, reference,
                                         SimSettings(**ZONE, **switches, solver="ipopt-warm"))
    return out


def test_a_static_brake_ratio_holds_and_the_dynamic_one_moves(runs):
    static, dynamic = _brake_ratio(runs["static"]), _brake_ratio(runs["dynamic"])
    # measured: 1.00000 median, 1.0006 at p90; the dynamic balance 1.0 to 1.6
    np.testing.assert_allclose(static, 1.0, atol=0.01)
    assert np.percentile(dynamic, 90) > 1.1


def test_without_tau_bb_the_controller_brakes_differently(runs):
    a = runs["no_tau_bb"].samples["brake_torque_fl_nm"]
    b = runs["dynamic"].samples["brake_torque_fl_nm"]
    n = min(a.size, b.size)
    assert np.max(np.abs(a[:n] - b[:n])) > 100.0  # N m: the model change reaches the car
    assert runs["no_tau_bb"].meta["settings"]["tau_bb"] is False


def test_the_switches_from_the_command_line(tmp_path):
    out = tmp_path / "run.mcap"
    code, err = run_main("simulate", "--distance", 20, "--mu-init-front", 1.003,
                         "--mu-init-rear", 1.04, "--no-tau-bb", "--no-load-transfer",
                         "--solver", "ipopt-warm", "-o", out)
    assert code == 0, err
    first = lapkit_rows(out, "/lapkit/controller")[0]
    # the paper's initial guesses reach the first solve (7 significant digits in the log)
    assert (first["mu_front_used"], first["mu_rear_used"]) == pytest.approx((1.003, 1.04))
    settings = json.loads(out.with_name("run.mcap.summary.json").read_text())["meta"]["settings"]
    assert (settings["tau_bb"], settings["load_transfer"]) == (False, False)
    code, err = run_main("simulate", "--distance", 20, "--static-brake-ratio", 0.01, "-o",
                         tmp_path / "x.mcap")
    assert code == 2 and "--static-brake-ratio" in err  # click's range check, before any work
