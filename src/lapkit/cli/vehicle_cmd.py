"""``lapkit vehicle``: inspect vehicle parameter files."""

from __future__ import annotations

import typer

from lapkit.cli.output import console, key_value_table, print_json
from lapkit.vehicle import PowertrainModel, list_presets, resolve_vehicle

app = typer.Typer(help="Vehicle parameters (presets and TOML files).", no_args_is_help=True)


@app.command("list")
def list_cmd() -> None:
    """List the shipped vehicle presets."""
    for name in list_presets():
        vehicle = resolve_vehicle(name)
        console.print(f"[bold]{name}[/bold]  {vehicle.description}")


@app.command("show")
def show(
    vehicle: str = typer.Argument("lc500", help="Preset name or path to a vehicle TOML file."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object (SI keys)."),
) -> None:
    """Show a vehicle's parameters (validated) and derived figures."""
    params = resolve_vehicle(vehicle)
    data = params.to_dict()
    pt = PowertrainModel(params.powertrain)
    c, t = params.chassis, params.tyres
    g = params.gravity_mps2
    static_front = c.cg_to_rear_axle_m / c.wheelbase_m
    derived = {
        "static_front_load_fraction": static_front,
        "static_brake_ratio_front_rear": (static_front * t.mu_front)
        / ((1 - static_front) * t.mu_rear),
        # K = W_f/C_f - W_r/C_r, rad of steer per g of lateral acceleration
        "understeer_gradient_radpg": c.mass_kg * g * (
            static_front / t.cornering_stiffness_front_npr
            - (1 - static_front) / t.cornering_stiffness_rear_npr),
        "top_gear_redline_speed_mps": pt.top_wheel_speed_radps() * t.radius_m,
    }
    data["derived"] = derived
    if as_json:
        print_json(data)
        return
    console.print(f"[bold]{params.name}[/bold]: {params.description}")
    for section, values in data.items():
        if not isinstance(values, dict):
            continue
        rows = [(k, _fmt(v)) for k, v in values.items()]
        console.print(key_value_table(f"[{section}]", rows))


def _fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list):
        return ", ".join(f"{v:.6g}" for v in value)
    return str(value)
