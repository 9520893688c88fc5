"""The calibration section: the fitted parameters of a ``lapkit calibrate`` sidecar
(``car.calibration.json``) and its fit figures (PNG files beside it).

The sidecar's shape (what ``lapkit calibrate`` writes, docs/report.md)::

    {"base": "lc500", "vehicle": "car.toml",
     "parameters": {"<name>": {"value": 3.01, "unit": "1/s", "interval_95": [2.9, 3.1],
                               "residual_rms": 0.002, "prior": 3.0, "samples": 1200,
                               "segments": [{"session": "...", "t_from_s": 0, "t_to_s": 9}],
                               "note": "..."}},
     "figures": [{"file": "car.pitch_fit.png", "title": "Pitch response fit"}]}
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lapkit.errors import InputError
from lapkit.report.figures.style import FigureItem, new_figure
from lapkit.report.tables import Table


@dataclass
class Calibration:
    path: Path
    meta: dict[str, Any]

    def table(self) -> Table:
        rows = []
        for name, p in self.meta["parameters"].items():
            lo, hi = (p.get("interval_95") or [math.nan, math.nan])[:2]
            rows.append([name, p.get("value"), p.get("unit", ""), lo, hi, p.get("prior"),
                         p.get("residual_rms"), p.get("samples"), len(p.get("segments", []))])
        notes = [f"{name}: {p['note']}" for name, p in self.meta["parameters"].items()
                 if p.get("note")]
        notes += [str(v) for v in self.meta.get("not_fitted", {}).values()]
        return Table("Calibrated parameters", ["parameter", "value", "unit", "95 % low",
                                               "95 % high", "prior", "residual RMS",
                                               "samples", "segments"],
                     rows, ["", ".4g", "", ".4g", ".4g", ".4g", ".3g", "", ""],
                     note=f"From {self.path.name} (base vehicle {self.meta.get('base', '?')})"
                          ". " + "; ".join(notes), key="calibration")

    def figures(self) -> list[FigureItem]:
        import matplotlib.image as mpimg

        items = []
        for i, entry in enumerate(self.meta.get("figures", [])):
            png = self.path.parent / entry["file"]
            if not png.is_file():
                raise InputError(f"fit figure {entry['file']} not found beside it",
                                 source=self.path)
            try:
                image = mpimg.imread(png)
            except (OSError, ValueError, SyntaxError) as exc:
                raise InputError(f"fit figure {entry['file']} is not a PNG ({exc})",
                                 source=self.path) from None
            fig, axes = new_figure(1, 1)
            axes[0, 0].imshow(image)
            axes[0, 0].axis("off")
            title = entry.get("title", Path(entry["file"]).stem)
            items.append(FigureItem(f"calibration-{i}", f"Calibration: {title}",
                                    f"Fit figure {entry['file']} of {self.path.name}.", fig))
        return items

    def section(self):
        from lapkit.report.content import Section

        return Section("Calibration", "calibration", [self.table(), *self.figures()])


def load_calibration(path: Path | None) -> Calibration | None:
    """Read a calibration sidecar (or None when not given)."""
    if path is None:
        return None
    from lapkit.calibrate.output import read_sidecar

    return Calibration(Path(path), read_sidecar(path))
