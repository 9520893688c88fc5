"""Compiled interior-point configurations: the compiled functions are the interpreted ones
(value for value, and the solver reaches the same optimum), the library is cached on disk and
reused without a compiler, and without a compiler the solver runs uncompiled with a warning.

The compiled library takes a minute or more to build. The checks against it run in the default
test run only when it is already in the persistent cache (``$LAPKIT_CACHE_DIR`` as it was before
the test session, else ``~/.cache/lapkit``; bench/nmpc.py fills it); otherwise they are skipped
there and run by the slow test, which builds it once.
"""

from __future__ import annotations

import os
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import lapkit.codegen as codegen
from lapkit.nmpc import Nmpc, SolverConfig
from lapkit.nmpc.controller import _InteriorPointBackend

MU = (1.004, 1.03)
#: the user's persistent cache, read before the session fixtures point it at a temporary one
PERSISTENT_CACHE = Path(os.environ.get("LAPKIT_CACHE_DIR")
                        or Path.home() / ".cache" / "lapkit")
FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")


@pytest.fixture(scope="module")
def setup(thw_reference):
    track, vehicle, _, reference = thw_reference
    return track, vehicle, reference


def _tight(compiled: bool) -> SolverConfig:
    return SolverConfig(name="tight-c" if compiled else "tight", tol=1e-10, max_iter=300,
                        compiled=compiled)


def _library_is_cached(monkeypatch, problem, method: str = "ipopt") -> bool:
    """Whether the compiled library of ``problem`` for ``method`` is in the persistent cache
    (the compiler is made unavailable, so nothing is built here)."""
    monkeypatch.setenv("LAPKIT_CACHE_DIR", str(PERSISTENT_CACHE))
    monkeypatch.setattr(codegen, "find_compiler", lambda: None)
    config = SolverConfig(method=method, compiled=True)
    opts = _InteriorPointBackend.options(problem, config)
    nlp = problem.nlp
    solver = ca.nlpsol("probe", method, {k: nlp[k] for k in ("x", "p", "f", "g")}, opts)
    try:
        codegen.compile_dependencies(solver, f"lapkit_nmpc_{method}")
    except codegen.NoCompilerError:
        return False
    finally:
        monkeypatch.undo()
    return True


def _check_compiled_equals_interpreted(setup, monkeypatch):
    track, vehicle, reference = setup
    monkeypatch.setenv("LAPKIT_CACHE_DIR", str(PERSISTENT_CACHE))
    interpreted = Nmpc(vehicle, track, reference, config=_tight(False))
    compiled = Nmpc(vehicle, track, reference, config=_tight(True))
    assert compiled.backend.compiled and not interpreted.backend.compiled

    # 1. the compiled functions (loaded from the library) against CasADi's virtual machine
    rng = np.random.default_rng(7)
    prob = interpreted.problem
    lay = prob.layout
    s0 = 950.0
    x0 = reference.states_at([s0])[0]
    w0 = interpreted.warm_start(s0, x0, reference.inputs_at([s0])[0])
    from lapkit.nmpc.problem import fill_parameters

    P = fill_parameters(prob, x0=x0, u_prev=reference.inputs_at([s0])[0], s0=s0,
                        mu_front=MU[0], mu_rear=MU[1], road=interpreted.road,
                        margin_m=interpreted.margin_m)
    w = w0 + 0.01 * rng.standard_normal(lay.n_w)
    for name in FUNCTIONS:
        vm = interpreted.backend.solver.get_function(name)
        lib = compiled.backend.solver.get_function(name)
        args = [w, P] + [rng.standard_normal(vm.size1_in(i)) if vm.name_in(i) != "lam_f"
                         else np.array([1.0]) for i in range(2, vm.n_in())]
        for a, b in zip(vm.call(args), lib.call(args), strict=True):
            a, b = np.asarray(ca.densify(a)), np.asarray(ca.densify(b))
            assert a.shape == b.shape, name
            np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-10 * max(1.0, np.abs(a).max()),
                                       err_msg=name)

    # 2. the same solve: same optimum (peer: the interpreted solver)
    a = interpreted.solve_from(x0, s0, *MU)
    b = compiled.solve_from(x0, s0, *MU)
    assert a.success and b.success
    assert b.objective == pytest.approx(a.objective, rel=1e-8)
    scale = np.abs(a.states).max(axis=0) + 1e-12  # each state relative to its magnitude
    assert np.max(np.abs(b.states - a.states) / scale) < 1e-8


def test_compiled_solver_equals_interpreted_from_the_cache(setup, monkeypatch):
    """Default run: only if the library is already cached; no compile here."""
    _, vehicle, _ = setup
    from lapkit.nmpc.problem import NmpcProblem
    from lapkit.nmpc.settings import NmpcSettings

    if not _library_is_cached(monkeypatch, NmpcProblem(vehicle, NmpcSettings())):
        pytest.skip(f"compiled NMPC library not in {PERSISTENT_CACHE} (built by the slow "
                    "test or bench/nmpc.py)")
    # and the cached library is used as is: no compiler may be called
    monkeypatch.setattr(codegen, "_compile", _no_compile)
    _check_compiled_equals_interpreted(setup, monkeypatch)


@pytest.mark.slow
def test_compiled_solver_builds_once_and_equals_interpreted(setup, monkeypatch):
    """Builds the library into the persistent cache if needed (once), then a second build
    is a cache hit (no compiler call) and the compiled solver matches the interpreted one."""
    track, vehicle, reference = setup
    monkeypatch.setenv("LAPKIT_CACHE_DIR", str(PERSISTENT_CACHE))
    first = Nmpc(vehicle, track, reference, config=_tight(True))
    assert first.backend.compiled
    monkeypatch.setattr(codegen, "_compile", _no_compile)
    _check_compiled_equals_interpreted(setup, monkeypatch)


def test_compiled_fatrop_reaches_the_ipopt_optimum_from_the_cache(setup, monkeypatch):
    """Fatrop loaded from its library (without ``expand``): the optimum of an independent
    solver, interpreted IPOPT, on the same problem."""
    track, vehicle, reference = setup
    from lapkit.nmpc.problem import NmpcProblem
    from lapkit.nmpc.settings import NmpcSettings

    if not _library_is_cached(monkeypatch, NmpcProblem(vehicle, NmpcSettings()), "fatrop"):
        pytest.skip(f"compiled fatrop library not in {PERSISTENT_CACHE} (bench/nmpc.py)")
    monkeypatch.setenv("LAPKIT_CACHE_DIR", str(PERSISTENT_CACHE))
    monkeypatch.setattr(codegen, "_compile", _no_compile)
    fatrop = Nmpc(vehicle, track, reference, config=SolverConfig(
        name="f", method="fatrop", tol=1e-9, max_iter=300, compiled=True))
    assert fatrop.backend.compiled
    ipopt = Nmpc(vehicle, track, reference, config=_tight(False))
    s0 = 420.0
    x0 = reference.states_at([s0])[0]
    a, b = ipopt.solve_from(x0, s0, *MU), fatrop.solve_from(x0, s0, *MU)
    assert a.success and b.success
    assert b.objective == pytest.approx(a.objective, rel=1e-6)


def _no_compile(*args, **kwargs):
    raise AssertionError("the cached library should have been reused")


def test_without_a_compiler_the_solver_runs_uncompiled_with_one_warning(setup, monkeypatch,
                                                                       tmp_path):
    track, vehicle, reference = setup
    monkeypatch.setenv("LAPKIT_CACHE_DIR", str(tmp_path))  # empty: nothing cached
    monkeypatch.setattr(codegen, "find_compiler", lambda: None)
    with pytest.warns(codegen.CompileWarning, match="no C compiler") as record:
        ctl = Nmpc(vehicle, track, reference, config=SolverConfig(
            name="ipopt-c", compiled=True, max_iter=300, tol=1e-9))
    assert len(record) == 1 and "\n" not in str(record[0].message)
    assert not ctl.backend.compiled
    assert not list(tmp_path.rglob("*.so"))
    # it still solves, to the uncompiled solver's optimum (peer: a plain IPOPT configuration)
    peer = Nmpc(vehicle, track, reference, config=SolverConfig(name="ipopt", max_iter=300,
                                                              tol=1e-9))
    s0 = 420.0
    x0 = reference.states_at([s0])[0]
    a, b = peer.solve_from(x0, s0, *MU), ctl.solve_from(x0, s0, *MU)
    assert a.success and b.success
    assert b.objective == pytest.approx(a.objective, rel=1e-9)


def test_compiled_function_falls_back_without_a_compiler(monkeypatch, tmp_path):
    monkeypatch.setenv("LAPKIT_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(codegen, "find_compiler", lambda: None)
    x = ca.SX.sym("x", 2)
    fn = ca.Function("f", [x], [ca.sin(x[0]) * x[1]])
    with pytest.warns(codegen.CompileWarning):
        out = codegen.compiled_function(fn, "lapkit_test_fallback")
    assert float(out([0.5, 2.0])) == pytest.approx(np.sin(0.5) * 2.0, rel=1e-15)
    with pytest.raises(codegen.NoCompilerError):
        codegen.compiled_function(fn, "lapkit_test_fallback", fallback=False)


@pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")
def test_compile_dependencies_builds_caches_and_reuses_a_small_nlp(monkeypatch, tmp_path):
    """The compile path end to end on a small NLP (Rosenbrock with a constraint): built once,
    a cache hit the second time (no compiler call), and the compiled solver's optimum is the
    closed-form one."""
    monkeypatch.setenv("LAPKIT_CACHE_DIR", str(tmp_path))
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p")
    # min (1 - x0)² + 100 (x1 - x0²)² s.t. x0 + x1 = p: on x1 = p - x0
    nlp = {"x": x, "p": p, "f": (1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2,
           "g": x[0] + x[1] - p}
    opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-12}}
    solver = ca.nlpsol("s", "ipopt", nlp, opts)
    so = codegen.compile_dependencies(solver, "lapkit_test_nlp")
    assert so.is_file() and so.parent == tmp_path / "codegen"
    monkeypatch.setattr(codegen, "_compile", _no_compile)
    assert codegen.compile_dependencies(ca.nlpsol("s", "ipopt", nlp, opts),
                                        "lapkit_test_nlp") == so
    compiled = ca.nlpsol("s", "ipopt", str(so), opts)
    sol = compiled(x0=[0.5, 0.5], p=2.0, lbg=0.0, ubg=0.0)
    # x1 = 2 - x0, x1 = x0² is feasible at x0 = 1: f = 0 there, the global minimum
    np.testing.assert_allclose(np.asarray(sol["x"]).ravel(), [1.0, 1.0], atol=1e-8)
