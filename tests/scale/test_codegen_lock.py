"""Two processes that need the same compiled library build it once and both load it."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import os, pathlib, sys, time
    import casadi as ca
    from lapkit.codegen import compiled_function

    # a barrier: both processes ask for the library at the same moment
    here = pathlib.Path(os.environ["BARRIER_DIR"])
    (here / f"ready-{sys.argv[1]}").touch()
    while len(list(here.glob("ready-*"))) < 2:
        time.sleep(0.01)
    x = ca.SX.sym("x")
    fn = ca.Function("locktest", [x], [ca.sin(x) * x])
    out = compiled_function(fn, "locktest", fallback=False)
    print(repr(float(out(0.5))))
""")


def test_two_processes_compile_the_same_function_once(tmp_path):
    log = tmp_path / "compiler-calls.txt"
    cc = tmp_path / "cc.sh"
    # a compiler that records each call and is slow enough for the two builds to overlap
    cc.write_text(f"#!/bin/sh\necho call >> {log}\nsleep 0.7\nexec gcc \"$@\"\n")
    cc.chmod(0o755)
    barrier = tmp_path / "barrier"
    barrier.mkdir()
    env = {**os.environ, "LAPKIT_CACHE_DIR": str(tmp_path / "cache"), "CC": str(cc),
           "BARRIER_DIR": str(barrier)}
    procs = [subprocess.Popen([sys.executable, "-c", SCRIPT, str(k)], env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for k in range(2)]
    results = [p.communicate(timeout=120) for p in procs]
    for p, (out, err) in zip(procs, results, strict=True):
        assert p.returncode == 0, err
        assert float(out) == pytest.approx(math.sin(0.5) * 0.5, rel=1e-14)
    assert log.read_text().count("call") == 1
    codegen = tmp_path / "cache" / "codegen"
    assert len(list(codegen.glob("locktest-*.so"))) == 1
    assert len(list(codegen.glob("locktest-*.so.lock"))) == 1  # the lock beside its library
