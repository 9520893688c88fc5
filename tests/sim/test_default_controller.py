"""The simulator's controller and timing (issue 17): the default run drives the real-time
iteration, and a plan takes effect a fixed latency after its measurement — one control period
by default — whatever its solve took."""

from __future__ import annotations

import numpy as np
import pytest

from lapkit.errors import InputError, ParameterError
from lapkit.model import IX, NU
from lapkit.nmpc import NmpcSettings
from lapkit.nmpc.controller import PlanResult
from lapkit.road import RoadSampler
from lapkit.sim.loop import SimSettings, simulate_closed_loop
from tests._cli import run_main


class _BuiltError(Exception):
    """Raised by the stand-in Nmpc once it has seen its arguments."""


def test_the_default_simulate_run_drives_the_rti(thw_reference, monkeypatch):
    """``simulate_closed_loop`` with default settings builds the NMPC as the real-time
    iteration (split into preparation and feedback) with a 50 ms lookahead (one period of the
    20 Hz controller)."""
    import lapkit.nmpc

    track, vehicle, _, reference = thw_reference
    seen = {}

    def fake_nmpc(vehicle, track, reference, settings, config):
        seen["config"], seen["settings"] = lapkit.nmpc.solver_config(config), settings
        raise _BuiltError

    monkeypatch.setattr(lapkit.nmpc, "Nmpc", fake_nmpc)
    with pytest.raises(_BuiltError):
        simulate_closed_loop(vehicle, track, reference, SimSettings(distance_m=10.0))
    config = seen["config"]
    assert (config.name, config.method, config.split, config.compiled) == \
        ("rti-hpipm", "rti", True, True)
    assert seen["settings"].lookahead_s == pytest.approx(1.0 / 20.0, abs=1e-15)


def test_the_command_line_default_is_the_rti(tmp_path, monkeypatch):
    """``lapkit simulate`` without ``--solver`` hands the loop the RTI (the reference solve
    and the loop are replaced: nothing is simulated)."""
    import lapkit.reference
    import lapkit.sim.loop

    seen = {}

    def fake_loop(vehicle, track, reference, settings, **kwargs):
        seen["settings"] = settings
        raise InputError("stopped before simulating")

    monkeypatch.setattr(lapkit.reference, "compute_reference", lambda *a, **k: (None, True))
    monkeypatch.setattr(lapkit.sim.loop, "simulate_closed_loop", fake_loop)
    code, err = run_main("simulate", "--distance", "10", "-o", tmp_path / "x.mcap")
    assert code == 2 and "stopped before simulating" in err
    assert seen["settings"].solver == "rti-hpipm"
    assert seen["settings"].latency_s == pytest.approx(0.05, abs=1e-15)
    assert list(tmp_path.iterdir()) == []


STEER_STEP_RAD = 1e-4  #: the k-th plan's steering angle: k steps


class _LabelledPlans:
    """A stand-in for the NMPC: no solver; the k-th call (k = 1, 2, …) returns a plan that
    follows the reference except for a steering angle of ``k · STEER_STEP_RAD`` and zero rates
    on nodes from 50 m behind to 150 m ahead of the car, so that the plan in force is the one
    named by the steering command the plant received (its 100 Hz samples)."""

    def __init__(self, track, reference, lookahead_s: float) -> None:
        self.settings = NmpcSettings(lookahead_s=lookahead_s)
        self.road = RoadSampler(track, reference)
        self.failures = 0
        self.calls = 0

    def lookahead(self, x_measured, s_m, mu_front, mu_rear):
        return np.asarray(x_measured, float), float(s_m)

    def solve_from(self, x0, s0, mu_front, mu_rear):
        self.calls += 1
        s_nodes = s0 + np.linspace(-50.0, 150.0, 21)
        states = self.road.states_at(s_nodes)
        states[:, IX["steer_rad"]] = self.calls * STEER_STEP_RAD
        return PlanResult("Solve_Succeeded", True, 1, 1e-4, 0.0, s0, s_nodes, states,
                          np.zeros((20, NU)))


def _first_in_force(result) -> np.ndarray:
    """Per solve, the first 100 Hz sample time from its measurement on at which the plant
    received its plan's steering command (NaN: never; earlier samples can only be the
    reference's steering, which may round to any label)."""
    t = result.samples["t_s"]
    label = np.round(result.samples["steer_cmd_rad"] / STEER_STEP_RAD)
    t_meas = result.solves["t_s"]
    out = np.full(t_meas.size, np.nan)
    for k in range(t_meas.size):
        hit = np.flatnonzero((label == k + 1) & (t >= t_meas[k] - 1e-9))
        if hit.size:
            out[k] = t[hit[0]]
    return out


@pytest.mark.parametrize("latency_s, periods", [(None, 1), (0.1, 2)])
def test_a_plan_takes_effect_a_fixed_latency_after_its_measurement(thw_reference, latency_s,
                                                                   periods):
    """30 m with the stand-in controller: every plan reaches the plant exactly one control
    period (50 ms at 20 Hz; 100 ms with ``plan_latency_s=0.1``) after the measurement it was
    planned from — read from the steering commands the plant received against the solve
    times — and the previous plan is in force until then."""
    track, vehicle, _, reference = thw_reference
    settings = SimSettings(distance_m=30.0, seed=1, plan_latency_s=latency_s)
    ctl = _LabelledPlans(track, reference, lookahead_s=settings.latency_s)
    result = simulate_closed_loop(vehicle, track, reference, settings, nmpc=ctl)
    t_meas = result.solves["t_s"]
    np.testing.assert_allclose(np.diff(t_meas), 1.0 / 20.0, atol=1e-12)  # 20 Hz
    first = _first_in_force(result)
    expected = periods / 20.0
    done = t_meas + expected <= result.samples["t_s"][-1]
    assert done.sum() >= 20
    np.testing.assert_allclose(first[done] - t_meas[done], expected, atol=1e-9)
    np.testing.assert_allclose(result.solves["t_active_s"][done] - t_meas[done], expected,
                               atol=1e-9)
    assert result.meta["plan_latency_s"] == pytest.approx(expected)
    # in between, the previous plan: the label never jumps ahead of the solves activated
    t = result.samples["t_s"]
    label = np.round(result.samples["steer_cmd_rad"] / STEER_STEP_RAD)
    active = np.searchsorted(t_meas + expected, t + 1e-9, side="right")
    later = t >= t_meas[0] + expected
    np.testing.assert_array_equal(label[later], active[later])


@pytest.mark.parametrize("latency", [-0.01, 0.003, float("nan")])
def test_a_latency_must_be_whole_plant_steps(latency):
    with pytest.raises(ParameterError, match="plan_latency_s"):
        SimSettings(plan_latency_s=latency)


@pytest.mark.parametrize("args, reference_mu, nmpc_mu", [
    (("--mu-limit", "0.9"), 0.9, 0.9),
    (("--mu-limit", "0.9", "--reference-mu-limit", "0.95"), 0.95, 0.9),
])
def test_a_mu_limit_sweep_may_hold_the_reference(tmp_path, monkeypatch, args, reference_mu,
                                                 nmpc_mu):
    """The reference lap is solved at ``--mu-limit`` unless ``--reference-mu-limit`` names
    another (a new reference is the ≈ 110 s a new μ_lim costs; the NMPC's libraries take μ_lim
    as a parameter, tests/nmpc/test_settings_parameters.py)."""
    import lapkit.reference
    import lapkit.sim.loop

    seen = {}

    def fake_reference(track, vehicle, settings):
        seen["reference"] = settings
        return None, True

    def fake_loop(vehicle, track, reference, settings, **kwargs):
        seen["settings"] = settings
        raise InputError("stopped before simulating")

    monkeypatch.setattr(lapkit.reference, "compute_reference", fake_reference)
    monkeypatch.setattr(lapkit.sim.loop, "simulate_closed_loop", fake_loop)
    code, err = run_main("simulate", "--distance", "10", *args, "-o", tmp_path / "x.mcap")
    assert code == 2 and "stopped before simulating" in err
    assert seen["reference"].mu_limit == reference_mu
    assert seen["settings"].mu_limit == nmpc_mu


def _same_run(a, b) -> None:
    """Every recorded sample, solve column (but the wall and CPU times) and UKF row equal."""
    assert a.samples.keys() == b.samples.keys()
    for key in a.samples:
        np.testing.assert_array_equal(a.samples[key], b.samples[key], err_msg=key)
    timed = {"solve_time_s", "plan_wall_s", "plan_cpu_s", "preparation_s"}
    assert a.solves.keys() == b.solves.keys()
    for key in a.solves.keys() - timed:
        np.testing.assert_array_equal(a.solves[key], b.solves[key], err_msg=key)
    for key in a.ukf:
        np.testing.assert_array_equal(a.ukf[key], b.ukf[key], err_msg=key)


def test_the_nmpc_process_changes_nothing_but_the_wall_time(thw_reference):
    """The NMPC in its own process against in line (the default), labelled plans over 30 m:
    the same run, sample for sample, the plans in force at the same instants."""
    from lapkit.sim import worker

    if not worker.available():
        pytest.skip("no fork on this platform")
    track, vehicle, _, reference = thw_reference
    runs = []
    for process in (True, False):
        settings = SimSettings(distance_m=30.0, seed=1, nmpc_process=process)
        ctl = _LabelledPlans(track, reference, lookahead_s=settings.latency_s)
        runs.append(simulate_closed_loop(vehicle, track, reference, settings, nmpc=ctl))
        assert runs[-1].meta["nmpc_process"] is process
        assert runs[-1].meta["nmpc_calls"] == runs[-1].solves["t_s"].size  # counted back
    _same_run(*runs)


@pytest.mark.slow  # two 40 m closed loops with IPOPT (≈ 15 s)
def test_the_nmpc_process_gives_the_inline_run_with_a_real_controller(thw_reference):
    """The forked controller keeps its warm starts across calls: with ipopt-warm over 40 m the
    run is the in-line one bit for bit."""
    track, vehicle, _, reference = thw_reference
    a, b = (simulate_closed_loop(vehicle, track, reference,
                                 SimSettings(distance_m=40.0, seed=2, solver="ipopt-warm",
                                             nmpc_process=process))
            for process in (True, False))
    assert a.meta["nmpc_process"] and not b.meta["nmpc_process"]
    _same_run(a, b)


def test_an_error_in_the_nmpc_process_is_raised_in_the_loop(thw_reference):
    from lapkit.sim.worker import NmpcProcessError, available

    if not available():
        pytest.skip("no fork on this platform")
    track, vehicle, _, reference = thw_reference

    class Broken(_LabelledPlans):
        def solve_from(self, *args):
            if self.calls == 3:
                raise ValueError("singular")
            return super().solve_from(*args)

    settings = SimSettings(distance_m=30.0, seed=1, nmpc_process=True)
    with pytest.raises(NmpcProcessError, match="in the NMPC's process: ValueError: singular"):
        simulate_closed_loop(vehicle, track, reference, settings,
                             nmpc=Broken(track, reference, lookahead_s=0.05))
