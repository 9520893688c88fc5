"""Compiled CasADi artefacts, cached on disk by a hash of the problem.

Generating and compiling the C code of an NLP's functions (objective, constraints and their
derivatives) takes a minute or more; the result depends only on the symbolic problem, so it
is stored as ``$LAPKIT_CACHE_DIR/codegen/<name>-<hash>.so`` and loaded on later runs. The
hash covers the CasADi version, the compiler flags and either the serialized CasADi function
(:func:`compiled_function`) or the generated C source (:func:`compile_dependencies`, the NLP
solvers' libraries). The NLP libraries are built with ``-march=native``: a cache directory is
meant for one machine (or one kind of node of a cluster). A file lock beside each entry
(``.so.lock``) makes concurrent processes build a library once: the others wait for it.
Where no C compiler is found the callers fall back to CasADi's interpreted functions with a
one-line :class:`CompileWarning`.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca

from lapkit.errors import LapkitError

#: flags of the NLP solvers' functions (compile_dependencies)
CFLAGS = ("-O2", "-fPIC", "-shared", "-march=native")
#: part of every hash since the cache's first version (kept so that existing entries stay valid;
#: the flags actually used are hashed through ``extra`` as well)
_HASH_SALT = "-O2 -fPIC -shared -march=native"


class NoCompilerError(LapkitError):
    """No C compiler on the PATH."""


class CompileWarning(UserWarning):
    """A compiled configuration runs uncompiled (no compiler, or the compile failed)."""


def find_compiler() -> str | None:
    """The C compiler used for generated code (``$CC``, else gcc, else cc), or None."""
    for candidate in (os.environ.get("CC"), "gcc", "cc"):
        if candidate and shutil.which(candidate):
            return shutil.which(candidate)
    return None


def codegen_dir() -> Path:
    root = os.environ.get("LAPKIT_CACHE_DIR") or Path.home() / ".cache" / "lapkit"
    return Path(root) / "codegen"


def problem_hash(*functions: ca.Function, extra: str = "") -> str:
    digest = hashlib.sha256()
    digest.update(ca.__version__.encode())
    digest.update(_HASH_SALT.encode())
    digest.update(extra.encode())
    for fn in functions:
        digest.update(fn.serialize().encode())
    return digest.hexdigest()[:20]


def cached_path(name: str, key: str) -> Path:
    """Where the compiled library of ``name`` with hash ``key`` is (or will be) stored."""
    return codegen_dir() / f"{name}-{key}.so"


def build_lock(target: Path):
    """The lock of one cache entry: a file beside it (``<name>-<hash>.so.lock``), held while
    the library is built, so that two processes (workers on one machine or on a shared file
    system) never build the same library at once; the second waits and then loads it."""
    from filelock import FileLock

    target.parent.mkdir(parents=True, exist_ok=True)
    return FileLock(str(target) + ".lock")


def _compile_cached(name: str, key: str, generate, flags: tuple[str, ...]) -> Path:
    """``generate()`` writes ``<name>.c`` in the current directory; compile it to the cache."""
    target = cached_path(name, key)
    if target.is_file():
        return target
    if find_compiler() is None:
        raise NoCompilerError("no C compiler (gcc/cc) found")
    with build_lock(target):
        if target.is_file():  # built by another process while this one waited
            return target
        with tempfile.TemporaryDirectory(prefix="lapkit-codegen-") as tmp:
            cwd = os.getcwd()
            try:
                os.chdir(tmp)
                generate()
            finally:
                os.chdir(cwd)
            _compile(Path(tmp) / f"{name}.c", target, flags)
    return target


def compile_dependencies(solver: ca.Function, name: str, *, extra: str = "",
                         flags: tuple[str, ...] = CFLAGS) -> Path:
    """Generate ``solver``'s dependencies (an nlpsol's functions) as C, compile, cache.

    The key is a hash of the generated C source itself (plus the flags, the CasADi version and
    ``extra``): a serialized CasADi function is not a stable key (building an nlpsol from the
    same expressions changes their serialization), the generated code is."""
    with tempfile.TemporaryDirectory(prefix="lapkit-codegen-") as tmp:
        source = Path(tmp) / f"{name}.c"
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            solver.generate_dependencies(source.name)
        finally:
            os.chdir(cwd)
        digest = hashlib.sha256()
        for part in (ca.__version__, " ".join(flags), extra):
            digest.update(part.encode() + b"\0")
        digest.update(source.read_bytes())
        target = cached_path(name, digest.hexdigest()[:20])
        if target.is_file():
            return target
        with build_lock(target):
            if not target.is_file():  # else built by another process while this one waited
                _compile(source, target, flags)
    return target


def _compile(source: Path, target: Path, flags: tuple[str, ...]) -> None:
    compiler = find_compiler()
    if compiler is None:
        raise NoCompilerError("no C compiler (gcc/cc) found")
    target.parent.mkdir(parents=True, exist_ok=True)
    built = source.with_suffix(".so")
    result = subprocess.run([compiler, *flags, str(source), "-o", str(built), "-lm"],
                            capture_output=True, text=True)
    if result.returncode != 0:
        raise LapkitError(f"compiling {source.name} failed: {result.stderr.strip()[:300]}")
    partial = target.with_suffix(f".{os.getpid()}.tmp")
    shutil.copyfile(built, partial)
    os.replace(partial, target)  # atomic: a concurrent reader sees all or nothing


def warn_uncompiled(what: str, err: Exception) -> None:
    """The one-line warning of a compiled configuration that runs uncompiled."""
    warnings.warn(f"{what}: {err}; running uncompiled (slower)", CompileWarning, stacklevel=3)


def compiled_function(fn: ca.Function, name: str, *, extra: str = "",
                      flags: tuple[str, ...] = ("-O1", "-fPIC", "-shared"),
                      fallback: bool = True) -> ca.Function:
    """``fn`` compiled to C (cached by its hash) and loaded back as an external Function.

    Without a C compiler: ``fn`` itself with a :class:`CompileWarning` (``fallback=False``:
    :class:`NoCompilerError`)."""

    def generate() -> None:
        cg = ca.CodeGenerator(f"{name}.c")
        cg.add(fn)
        cg.generate()

    try:
        so = _compile_cached(name, problem_hash(fn, extra=extra + " ".join(flags)), generate,
                             flags)
    except NoCompilerError as err:
        if not fallback:
            raise
        warn_uncompiled(name, err)
        return fn
    return ca.external(fn.name(), str(so))
