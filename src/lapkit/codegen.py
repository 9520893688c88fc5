"""Compiled CasADi artefacts, cached on disk by a hash of the problem.

Generating and compiling the C code of an NLP's functions (objective, constraints and their
derivatives) takes tens of seconds; the result depends only on the symbolic problem, so it is
stored as ``$LAPKIT_CACHE_DIR/codegen/<name>-<hash>.so`` and loaded on later runs. The hash
covers the serialized CasADi function, the CasADi version and the compiler flags.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from lapkit.errors import LapkitError

CFLAGS = ("-O2", "-fPIC", "-shared", "-march=native")


def codegen_dir() -> Path:
    root = os.environ.get("LAPKIT_CACHE_DIR") or Path.home() / ".cache" / "lapkit"
    return Path(root) / "codegen"


def problem_hash(*functions: ca.Function, extra: str = "") -> str:
    digest = hashlib.sha256()
    digest.update(ca.__version__.encode())
    digest.update(" ".join(CFLAGS).encode())
    digest.update(extra.encode())
    for fn in functions:
        digest.update(fn.serialize().encode())
    return digest.hexdigest()[:20]


def _compile_cached(name: str, key: str, generate, flags: tuple[str, ...]) -> Path:
    """``generate()`` writes ``<name>.c`` in the current directory; compile it to the cache."""
    target = codegen_dir() / f"{name}-{key}.so"
    if target.is_file():
        return target
    compiler = shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        raise LapkitError("no C compiler (gcc/cc) found; use an uncompiled configuration")
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="lapkit-codegen-") as tmp:
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            generate()
        finally:
            os.chdir(cwd)
        built = Path(tmp) / f"{name}.so"
        result = subprocess.run([compiler, *flags, str(Path(tmp) / f"{name}.c"), "-o",
                                 str(built), "-lm"], capture_output=True, text=True)
        if result.returncode != 0:
            raise LapkitError(f"compiling {name}.c failed: {result.stderr.strip()[:300]}")
        partial = target.with_suffix(f".{os.getpid()}.tmp")
        shutil.copyfile(built, partial)
        os.replace(partial, target)
    return target


def compile_dependencies(solver: ca.Function, name: str, key: str) -> Path:
    """Generate ``solver``'s dependencies (an nlpsol's functions) as C, compile, cache."""
    return _compile_cached(name, key, lambda: solver.generate_dependencies(f"{name}.c"),
                           CFLAGS)


def compiled_function(fn: ca.Function, name: str, *, extra: str = "",
                      flags: tuple[str, ...] = ("-O1", "-fPIC", "-shared")) -> ca.Function:
    """``fn`` compiled to C (cached by its hash) and loaded back as an external Function."""

    def generate() -> None:
        cg = ca.CodeGenerator(f"{name}.c")
        cg.add(fn)
        cg.generate()

    so = _compile_cached(name, problem_hash(fn, extra=extra + " ".join(flags)), generate, flags)
    return ca.external(fn.name(), str(so))
