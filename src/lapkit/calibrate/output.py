"""Writing a calibration: ``car.toml`` (the refined vehicle: ``base`` and only the fitted
values, each with a comment), ``car.calibration.json`` (every fit with its interval, residual,
samples, segments and prior) and the fit figures (``car.pitch_fit.png``,
``car.tyre_fit.png``); all checked before any work and written through temporary files."""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path

from lapkit import __version__
from lapkit.calibrate.run import CalibrationResult
from lapkit.errors import InputError
from lapkit.fileio import atomic_path, check_writable, jsonable

FIGURES = {"pitch": "pitch_fit", "tyres": "tyre_fit"}


def calibration_paths(path: str | Path) -> dict[str, Path]:
    target = Path(path)
    if target.suffix != ".toml":
        raise InputError("the calibration output must end in .toml (its sidecar and figures "
                         "are named after it)", source=target)
    stem = target.name[: -len(".toml")]
    out = {"toml": target, "json": target.with_name(f"{stem}.calibration.json")}
    out.update({k: target.with_name(f"{stem}.{v}.png") for k, v in FIGURES.items()})
    return out


def check_calibration_outputs(path: str | Path, *, force: bool) -> dict[str, Path]:
    paths = calibration_paths(path)
    for p in paths.values():
        check_writable(p, force=force)
    return paths


def _number(value: float) -> str:
    return f"{value:.6g}" if abs(value) >= 1e-3 else f"{value:.6e}"


def toml_text(result: CalibrationResult) -> str:
    """The refined vehicle file: ``base`` plus the identified fits, each commented."""
    lines = [f"# lapkit {__version__} calibrate: {', '.join(result.sessions)}",
             "# Fitted values only; everything else comes from the base vehicle.",
             "# Intervals, residuals and segments: the .calibration.json beside this file.",
             f'base = "{result.base}"',
             f'name = "{result.vehicle.name}-calibrated"']
    by_section: dict[str, list] = {}
    for fit in result.fitted:
        section, key = fit.key.split(".", 1)
        by_section.setdefault(section, []).append((key, fit))
    for section, items in by_section.items():
        lines += ["", f"[{section}]"]
        for key, fit in items:
            lo, hi = fit.interval_95 or (math.nan, math.nan)
            lines.append(f"# {fit.note}; 95 % [{_number(lo)}, {_number(hi)}] {fit.unit}, "
                         f"residual RMS {fit.residual_rms:.3g}, {fit.samples} samples, "
                         f"prior {_number(fit.prior)}")
            lines.append(f"{key} = {_number(fit.value)}")
    return "\n".join(lines) + "\n"


def sidecar(result: CalibrationResult, paths: dict[str, Path]) -> dict:
    return {"lapkit_version": __version__, "base": result.base,
            "vehicle": paths["toml"].name, "sessions": result.sessions,
            "parameters": {f.key: f.to_json() for f in result.fits},
            "not_fitted": result.skipped,
            "ukf": None if result.ukf is None else {
                "process_noise_psd": list(result.ukf.settings.process_noise_psd),
                "initial_friction_variance": result.ukf.settings.initial_friction_variance,
                "cost_initial": result.ukf.cost_initial, "cost": result.ukf.cost,
                "evaluations": result.ukf.n_evaluations, "converged": result.ukf.success,
                "use": "lapkit replay --ukf-noise THIS_FILE"},
            "figures": [{"file": paths[k].name, "title": t} for k, t in (
                ("pitch", "pitch response fit (load-transfer constant k)"),
                ("tyres", "axle lateral force against slip (Fiala fit)")) if k in
                _figure_parts(result)]}


def _figure_parts(result: CalibrationResult) -> set[str]:
    parts = set()
    if result.pitch:
        parts.add("pitch")
    if result.curves:
        parts.add("tyres")
    return parts


def write_calibration(result: CalibrationResult, path: str | Path, *,
                      force: bool = False) -> dict[str, Path]:
    """Write everything or nothing; the TOML is checked to load as a vehicle first."""
    from lapkit.calibrate.figures import pitch_figure, tyre_figure
    from lapkit.vehicle.params import load_vehicle

    if not result.fitted and result.ukf is None:
        raise InputError("nothing was fitted: " + "; ".join(result.skipped.values()),
                         source=", ".join(result.sessions))
    paths = check_calibration_outputs(path, force=force)
    parts = _figure_parts(result)
    written = {k: paths[k] for k in ("toml", "json", *sorted(parts))}
    with contextlib.ExitStack() as stack:
        tmp = {k: stack.enter_context(atomic_path(p, force=force)) for k, p in written.items()}
        tmp["toml"].write_text(toml_text(result), encoding="utf-8")
        load_vehicle(tmp["toml"])  # the file must work as --vehicle
        tmp["json"].write_text(json.dumps(jsonable(sidecar(result, paths)), indent=1) + "\n")
        if "pitch" in parts:
            pitch_figure(result).savefig(tmp["pitch"], format="png", dpi=90)
        if "tyres" in parts:
            tyre_figure(result).savefig(tmp["tyres"], format="png", dpi=90)
    return written


def read_sidecar(path: str | Path) -> dict:
    """A calibration sidecar (``car.calibration.json``, :func:`sidecar`) as a dict; a
    one-line :class:`InputError` when it is missing, not JSON or not of that shape."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such calibration file", source=path)
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"not JSON ({exc})", source=path) from None
    params = meta.get("parameters") if isinstance(meta, dict) else None
    if not isinstance(params, dict) or not all(
            isinstance(p, dict) and "value" in p for p in params.values()):
        raise InputError("not a lapkit calibration sidecar (needs 'parameters', each with a "
                         "'value')", source=path)
    return meta


def read_ukf_noise(path: str | Path | None) -> tuple[float, ...] | None:
    """The tuned process-noise PSDs of a calibration sidecar's ``ukf`` block (None when no
    path is given), for ``lapkit replay --ukf-noise``."""
    if path is None:
        return None
    block = read_sidecar(path).get("ukf")
    if not isinstance(block, dict) or len(block.get("process_noise_psd") or []) != 5:
        raise InputError("has no tuned UKF noise (run lapkit calibrate --only ukf)",
                         source=path)
    return tuple(float(v) for v in block["process_noise_psd"])
