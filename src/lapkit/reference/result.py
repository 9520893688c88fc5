"""A solved reference lap: one row per s, metadata, periodic interpolation, Parquet + JSON I/O."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from lapkit.errors import InputError, OutputExistsError
from lapkit.fileio import atomic_path, jsonable
from lapkit.model import INPUT_NAMES, STATE_NAMES

#: Bumped whenever the table layout or the OCP changes meaning (invalidates caches).
REFERENCE_FORMAT_VERSION = 1


def sidecar_path(path: str | Path) -> Path:
    """``reference.json`` beside ``reference.parquet``."""
    return Path(path).with_suffix(".json")


@dataclass
class Reference:
    """A reference lap. ``table`` has one row per grid point ``s_m`` (periodic, no repeat of
    s = L); states and model outputs at the node, inputs on the interval that starts there."""

    table: pd.DataFrame
    metadata: dict[str, Any] = field(default_factory=dict)

    # -- scalars ---------------------------------------------------------------------------
    @property
    def length_m(self) -> float:
        return float(self.metadata["length_m"])

    @property
    def lap_time_s(self) -> float:
        return float(self.metadata["lap_time_s"])

    @property
    def s_m(self) -> np.ndarray:
        return self.table["s_m"].to_numpy()

    # -- interpolation (periodic) ----------------------------------------------------------
    def at(self, s_m, *columns: str) -> np.ndarray:
        """Linear, periodic interpolation of ``columns`` at ``s_m`` → array (n, len(columns)).

        ``t_s`` is continued across laps (adds ``lap_time_s`` per lap).
        """
        s = np.atleast_1d(np.asarray(s_m, dtype=float))
        L = self.length_m
        grid = np.append(self.s_m, L)
        wrapped = np.mod(s, L)
        laps = np.floor(s / L)
        out = np.empty((len(s), len(columns)))
        for j, name in enumerate(columns):
            if name not in self.table:
                raise KeyError(f"reference has no column '{name}'")
            values = self.table[name].to_numpy(dtype=float)
            if name == "t_s":
                closed = np.append(values, self.lap_time_s)
                out[:, j] = np.interp(wrapped, grid, closed) + laps * self.lap_time_s
            else:
                out[:, j] = np.interp(wrapped, grid, np.append(values, values[0]))
        return out

    def states_at(self, s_m) -> np.ndarray:
        """Model states (n, NX) at ``s_m``."""
        return self.at(s_m, *STATE_NAMES)

    def inputs_at(self, s_m) -> np.ndarray:
        """Model inputs (n, NU) at ``s_m``."""
        return self.at(s_m, *INPUT_NAMES)

    # -- I/O -------------------------------------------------------------------------------
    def save(self, path: str | Path, *, force: bool = False) -> Path:
        """Write ``path`` (Parquet, metadata embedded) and its JSON sidecar, atomically."""
        path = Path(path)
        side = sidecar_path(path)
        if not force:
            for target in (path, side):
                if target.exists():
                    raise OutputExistsError(f"{target}: exists; pass --force to overwrite")
        text = json.dumps(jsonable(self.metadata), indent=2, sort_keys=True)
        with atomic_path(path, force=True) as tmp_table, atomic_path(side, force=True) as tmp:
            frame = self.table.copy()
            frame.attrs = {"lapkit_reference": text}
            frame.to_parquet(tmp_table, index=False)
            tmp.write_text(text + "\n", encoding="utf-8")
        return path

    @classmethod
    def load(cls, path: str | Path) -> Reference:
        """Read a reference written by :meth:`save`."""
        path = Path(path)
        if not path.is_file():
            raise InputError("no such reference file", path)
        try:
            table = pd.read_parquet(path)
        except Exception as err:  # pyarrow raises several types for a bad file
            raise InputError(f"not a readable Parquet file ({err.__class__.__name__})",
                             path) from err
        side = sidecar_path(path)
        if side.is_file():
            metadata = json.loads(side.read_text(encoding="utf-8"))
        elif "lapkit_reference" in table.attrs:
            metadata = json.loads(table.attrs["lapkit_reference"])
        else:
            raise InputError("has no lapkit reference metadata (missing .json sidecar)", path)
        missing = [c for c in ("s_m", "t_s", *STATE_NAMES, *INPUT_NAMES) if c not in table]
        if missing:
            raise InputError(f"is not a lapkit reference (missing columns: "
                             f"{', '.join(missing[:5])})", path)
        table.attrs = {}
        return cls(table, metadata)


