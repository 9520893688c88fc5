"""The settings a study varies (μ_lim, β_max, the cost weights, the edge clearance; the model
switches τ_bb, load transfer and a static brake ratio; the lookahead) are parameters of the
compiled functions: one build serves every setting (issues 13, 17).

The cache keys are read with nothing compiled: ``lapkit.codegen`` generates the C code (cheap)
and hashes it; its compile step is replaced by a recorder here."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import lapkit.codegen as codegen
from lapkit.model import IX, NumericModel, default_parameters
from lapkit.nmpc import Nmpc, NmpcSettings, SolverConfig
from lapkit.nmpc.problem import SETTING_NAMES, SETTINGS_P
from lapkit.nmpc.settings import NmpcWeights

MU = (1.004, 1.03)
#: every compiled backend: IPOPT full and compact (+ the consistent warm start's stage
#: Newton), fatrop, the SQP/RTI stage functions and Newton map
CONFIGS = ("ipopt-warm-c", "ipopt-compact-c", "ipopt-consistent-c", "fatrop-c", "rti-hpipm")
STUDY = NmpcSettings(
    mu_limit=0.9, max_sideslip_rad=0.12, edge_clearance_m=0.35,
    weights=dataclasses.replace(NmpcWeights(), track_bound=1000.0, friction=60.0,
                                lateral_error=5e-4, time=1.3, steer_accel=4e-4,
                                terminal_error=2e-3, k_error_1ps=1.5))


@pytest.fixture(scope="module")
def setup(thw_reference):
    track, vehicle, _, reference = thw_reference
    return track, vehicle, reference


def _library_names(setup, settings, monkeypatch, tmp_path, configs=CONFIGS) -> list[str]:
    """The cache file names (``<name>-<hash>.so``) the compiled backends would load."""
    track, vehicle, reference = setup
    names: list[str] = []

    def record_target(source, target, flags):  # compile_dependencies: the NLP libraries
        names.append(target.name)
        raise codegen.NoCompilerError("not compiled in this test")

    def record_key(name, key, generate, flags):  # compiled_function: the RTI's functions
        names.append(codegen.cached_path(name, key).name)
        raise codegen.NoCompilerError("not compiled in this test")

    with monkeypatch.context() as m:
        m.setenv("LAPKIT_CACHE_DIR", str(tmp_path))  # empty: every library is "missing"
        m.setattr(codegen, "_compile", record_target)
        m.setattr(codegen, "_compile_cached", record_key)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", codegen.CompileWarning)
            for config in configs:
                Nmpc(vehicle, track, reference, settings, config=config)
    assert not any(tmp_path.rglob("*.so"))  # nothing was built
    return names


#: and the model switches of the paper's comparisons and another lookahead (issue 17: a study
#: point with a static brake ratio, no τ_bb or a longer plan latency reuses the libraries too)
STUDY_SWITCHES = dataclasses.replace(STUDY, tau_bb=False, load_transfer=False,
                                     static_brake_ratio=1.3, lookahead_s=0.1)


@pytest.mark.slow  # generates the C code of nine libraries (≈ 20 s), compiles none
def test_one_build_serves_every_setting(setup, monkeypatch, tmp_path):
    default = _library_names(setup, NmpcSettings(), monkeypatch, tmp_path)
    study = _library_names(setup, STUDY_SWITCHES, monkeypatch, tmp_path)
    # the IPOPT full/compact, fatrop, RTI stage (4) and Newton libraries (the consistent
    # warm start's is the RTI's) and the lookahead (every configuration's)
    assert len(set(default)) == 9
    assert study == default
    # the horizon's steps are structural in the interior-point NLP: another horizon is
    # another library (the test tells libraries apart); the lookahead is the vehicle's only
    steps = NmpcSettings(steps_m=(3.0,) * 6 + (7.0,) * 14)
    other = _library_names(setup, steps, monkeypatch, tmp_path, configs=("ipopt-warm-c",))
    ipopt = [name for name in other if name.startswith("lapkit_nmpc_ipopt-")]
    assert len(ipopt) == 1 and ipopt[0] not in default
    assert set(other) - set(ipopt) <= set(default)


def _node_utilisation(vehicle, track, reference, result):
    """Front and rear friction utilisation of a plan's nodes, from the numeric model."""
    s = result.s_nodes_m
    kappa, grade, bank, dgrade = track.at(s, "curvature_1pm", "grade_rad", "bank_rad",
                                          "dgrade_1pm")
    ay = reference.at(s, "ay_mps2")[:, 0]
    p = np.array([default_parameters(vehicle, mu_front=MU[0], mu_rear=MU[1], curvature_1pm=k,
                                     grade_rad=g, bank_rad=b, dgrade_1pm=d, ay_ff_mps2=a)
                  for k, g, b, d, a in zip(kappa, grade, bank, dgrade, ay, strict=True)])
    out = NumericModel(vehicle).output_dict(result.states, p)
    return out["utilisation_front"][1:], out["utilisation_rear"][1:]


def test_mu_limit_is_a_parameter_that_binds(setup):
    """At the braking zone of s = 900 m the friction circle is active: with μ_lim = 0.9 the
    plan's nodes use 0.9 of the estimated friction (its slack is penalised, 30 σ² per
    metre: 1e-3 is far above what it buys), not the 0.95 of the default settings."""
    track, vehicle, reference = setup
    tight = SolverConfig(name="t", tol=1e-10, max_iter=300)
    s0 = 900.0
    x0 = reference.states_at([s0])[0]
    for limit in (0.95, 0.9):
        ctl = Nmpc(vehicle, track, reference, NmpcSettings(mu_limit=limit), config=tight)
        result = ctl.solve_from(x0, s0, *MU)
        assert result.success, result.status
        assert ctl.last_parameters[SETTINGS_P + SETTING_NAMES.index("mu_limit")] == limit
        front, rear = _node_utilisation(vehicle, track, reference, result)
        assert limit - 1e-3 < front.max() < limit + 1e-3, (limit, front.max())
        assert rear.max() < limit + 1e-3


def test_the_sqp_stage_functions_take_the_settings_from_p(setup):
    """The SQP builds its own stage functions (lapkit.nmpc.rti): with the study's settings it
    reaches IPOPT's optimum on the same settings, and the settings' bounds hold."""
    track, vehicle, reference = setup
    s0 = 900.0
    x0 = reference.states_at([s0])[0]
    ipopt = Nmpc(vehicle, track, reference, STUDY,
                 config=SolverConfig(name="t", tol=1e-10, max_iter=300))
    sqp = Nmpc(vehicle, track, reference, STUDY,
               config=SolverConfig(name="s", method="sqp", tol=1e-8, max_iter=100))
    a, b = ipopt.solve_from(x0, s0, *MU), sqp.solve_from(x0, s0, *MU)
    assert a.success and b.success
    assert b.objective == pytest.approx(a.objective, rel=1e-6)
    front, rear = _node_utilisation(vehicle, track, reference, b)
    assert max(front.max(), rear.max()) < STUDY.mu_limit + 1e-3
    beta = b.states[:, IX["sideslip_rad"]]
    assert np.all(np.abs(beta) < STUDY.max_sideslip_rad + 1e-3)
    # and the default settings give another optimum (the parameters are used)
    default = Nmpc(vehicle, track, reference, config=SolverConfig(name="t", tol=1e-10,
                                                                  max_iter=300))
    c = default.solve_from(x0, s0, *MU)
    assert abs(c.objective - a.objective) > 1e-2 * abs(a.objective)
