"""Safe output files: write to a temporary file beside the target, then rename."""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from lapkit.errors import OutputExistsError


def check_writable(path: Path, *, force: bool) -> None:
    """Refuse to overwrite ``path`` unless ``force``."""
    if path.exists() and not force:
        raise OutputExistsError(f"{path}: exists; pass --force to overwrite")


def refuse_inputs(outputs, inputs) -> None:
    """Refuse, even with ``--force``, an output that would overwrite one of the inputs."""
    from lapkit.errors import InputError

    given = {Path(p).resolve(): Path(p) for p in inputs if p is not None}
    for out in outputs:
        if Path(out).resolve() in given:
            raise InputError("would overwrite an input of this command; choose another "
                             "output name", source=out)


@contextlib.contextmanager
def atomic_path(path: str | Path, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path in the target's directory; rename it onto ``path`` on success.

    On any exception the temporary file is removed and ``path`` is left untouched, so a crash
    never leaves a half-written output.
    """
    target = Path(path)
    check_writable(target, force=force)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix,
                                    dir=target.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would make every output private
    try:
        yield tmp
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()


def jsonable(value: Any) -> Any:
    """``value`` made JSON-ready: numpy scalars to Python, NaN/inf to None, paths to str,
    tuples to lists, dict keys to str (recursively)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, os.PathLike):
        return str(value)
    return value
