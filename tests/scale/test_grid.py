"""Sweep files: the points they give, and every mistake refused before anything runs."""

from __future__ import annotations

import time

import pytest

from lapkit.errors import ParameterError
from lapkit.scale.grid import load_grid, parse_grid
from tests._cli import run_main


def test_the_grid_is_the_product_of_its_lists_for_each_point():
    grid = parse_grid({"solver": "rti-hpipm", "distance_m": 80,
                       "grid": {"seed": [0, 1, 2], "mu_limit": [0.9, 0.95]},
                       "points": [{"controller": "fixed", "mu_init": 0.85}, {}]}, "g.toml")
    assert len(grid.points) == 2 * 3 * 2
    first = grid.points[0]
    assert first.values == {"solver": "rti-hpipm", "distance_m": 80.0, "controller": "fixed",
                            "mu_init": 0.85, "seed": 0, "mu_limit": 0.9}
    st = first.sim_settings()
    assert (st.distance_m, st.seed, st.mu_limit, st.controller) == (80.0, 0, 0.9, "fixed")
    assert [p.index for p in grid.points] == list(range(12))
    assert len(set(grid.keys)) == 12
    # a point's key depends on its values only: the same point in another grid, same key
    alone = parse_grid({"solver": "rti-hpipm", "distance_m": 80.0, "controller": "fixed",
                        "mu_init": 0.85, "seed": 0, "mu_limit": 0.9}, "h.toml")
    assert alone.keys == [first.key]


@pytest.mark.parametrize(("data", "names"), [
    ({"grid": {"mu_limt": [0.9]}}, "grid.mu_limt: unknown key"),
    ({"points": [{"seed": 1}, {"frobnicate": 2}]}, "points[1].frobnicate: unknown key"),
    ({"grid": {"mu_limit": [0.9, 1.5]}}, "grid.mu_limit: must be in [0.1, 1], got 1.5"),
    ({"mu_init": 0.1}, "mu_init: must be in [0.3, 1.6]"),
    ({"grid": {"seed": [0, 0.5]}}, "grid.seed: must be an integer"),
    ({"grid": {"seed": 3}}, "grid.seed: must be a non-empty list"),
    ({"controller": "adaptve"}, "controller: must be one of adaptive, fixed"),
    ({"solver": "ipopt-fast"}, "solver: unknown solver configuration 'ipopt-fast'"),
    ({"tau_bb": 1}, "tau_bb: must be true or false"),
    ({"noise": {"position_m": 0.1}}, "noise: unknown key"),
    ({"grid": {"seed": [1]}, "points": [{"seed": 2}]}, "points[0].seed: is set both"),
    ({"grid": {"seed": [1, 1]}}, "is the same as point 0"),
    ({"plant_dt_s": -0.002}, "points[0]: plant_dt_s: must be > 0"),
    ({"reference_mu_limit": 1.2}, "reference_mu_limit: must be in [0.1, 1]"),
    ({"label": 3}, "label: must be a non-empty string"),
])
def test_a_mistake_is_one_line_naming_the_key(data, names):
    with pytest.raises(ParameterError) as err:
        parse_grid(data, "g.toml")
    text = str(err.value)
    assert text.startswith("g.toml") and names in text and "\n" not in text


def _cli(tmp_path, text, *extra):
    grid = tmp_path / "grid.toml"
    grid.write_text(text)
    out = tmp_path / "sweep.parquet"
    t0 = time.perf_counter()
    code, err = run_main("sweep", grid, "-o", out, *extra)
    return code, err, time.perf_counter() - t0, out


@pytest.mark.parametrize(("text", "names"), [
    ('distance_m = 80\n[grid]\nmu_limit = [0.9, 2.0]\n', "grid.mu_limit: must be in"),
    ('[grid]\nsolvr = ["rti-hpipm"]\n', "grid.solvr: unknown key"),
    ('vehicle = "no_such_car"\n', "vehicle = 'no_such_car': unknown vehicle preset"),
    ('track = "no_such_track"\n', "track = 'no_such_track'"),
    ('mu_profile = "wet"\n', "mu_profile = 'wet'"),
    ('[grid\nseed = [1]\n', "not valid TOML"),
])
def test_cli_refuses_a_bad_grid_before_anything_runs(tmp_path, text, names):
    code, err, wall, out = _cli(tmp_path, text)
    assert code == 2 and err.count("\n") == 1 and names in err, err
    assert err.startswith("error: ") and str(tmp_path / "grid.toml") in err
    assert wall < 5.0  # no cluster was started, no reference solved
    assert not out.exists() and not (tmp_path / "sweep.parquet.parts").exists()


def test_cli_refuses_an_output_of_another_kind_and_a_missing_grid(tmp_path):
    out = tmp_path / "sweep.parquet"
    out.write_bytes(b"not parquet")
    code, err, _, _ = _cli(tmp_path, "distance_m = 80\n")
    assert code == 2 and "exists" in err and "--force" in err
    assert out.read_bytes() == b"not parquet"
    code, err = run_main("sweep", tmp_path / "nope.toml", "-o", tmp_path / "x.parquet")
    assert code == 2 and "no such sweep file" in err
    code, err = run_main("sweep", tmp_path / "grid.toml", "-o", tmp_path / "x.csv")
    assert code == 2 and "must end in .parquet" in err


def test_cli_unreachable_scheduler_is_one_line_exit_2_within_10_s(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code, err, wall, out = _cli(tmp_path, "distance_m = 80\n", "--scheduler",
                                f"tcp://127.0.0.1:{port}")
    assert code == 2 and err.count("\n") == 1 and "cannot reach the Dask scheduler" in err
    assert wall < 10.0 and not out.exists()


def test_load_grid_reads_a_file(tmp_path):
    f = tmp_path / "g.toml"
    f.write_text('solver = "rti-hpipm"\n[[points]]\nseed = 1\n[[points]]\nseed = 2\n'
                 'controller = "fixed"\n')
    grid = load_grid(f)
    assert [p.values for p in grid.points] == [{"solver": "rti-hpipm", "seed": 1},
                                               {"solver": "rti-hpipm", "seed": 2,
                                                "controller": "fixed"}]
