"""Writing a replay: ``replay.parquet`` (per solve), ``replay.plans.parquet`` (long format),
``replay.ukf.parquet`` (estimates) and ``replay.json`` (the run's numbers), all or nothing.

Every target is checked before anything is written (``--force`` to overwrite), and each file
is written to a temporary name and renamed, so an interrupted replay leaves no half-written
output.
"""

from __future__ import annotations

import json
from pathlib import Path

from lapkit.errors import InputError
from lapkit.fileio import atomic_path, check_writable, jsonable


def output_paths(path: str | Path) -> dict[str, Path]:
    """The four files of a replay named ``path`` (which must end in ``.parquet``)."""
    target = Path(path)
    if target.suffix != ".parquet":
        raise InputError("the replay output must end in .parquet (its sidecars are named "
                         "after it)", source=target)
    stem = target.name[: -len(".parquet")]  # all of it: "a.replay" keeps its ".replay"
    return {"solves": target, "plans": target.with_name(f"{stem}.plans.parquet"),
            "ukf": target.with_name(f"{stem}.ukf.parquet"),
            "meta": target.with_name(f"{stem}.json")}


def check_outputs(path: str | Path, *, force: bool) -> dict[str, Path]:
    """Refuse (before any work) when an output exists and ``force`` is not given."""
    paths = output_paths(path)
    for p in paths.values():
        check_writable(p, force=force)
    return paths


def write_replay(result, path: str | Path, *, force: bool = False) -> dict[str, Path]:
    """Write the four files of ``result`` (a :class:`~lapkit.replay.run.ReplayResult`)."""
    paths = check_outputs(path, force=force)
    frames = {"solves": result.solves, "plans": result.plans, "ukf": result.ukf}
    for key, frame in frames.items():
        with atomic_path(paths[key], force=force) as tmp:
            frame.to_parquet(tmp, engine="pyarrow", index=False)
    meta = dict(result.meta)
    meta["files"] = {k: p.name for k, p in paths.items()}
    with atomic_path(paths["meta"], force=force) as tmp:
        tmp.write_text(json.dumps(jsonable(meta), indent=1) + "\n")
    return paths
