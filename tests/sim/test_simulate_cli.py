"""``lapkit simulate``'s outputs and refusals: every target checked before any work (the
other formats of ``--all-formats`` and the summary JSON too), and user mistakes as one line
and exit 2."""

from __future__ import annotations

import json

import pytest

from lapkit.errors import InputError
from lapkit.nmpc import Nmpc, NmpcSettings, solver_config
from lapkit.sim.loop import SimSettings
from lapkit.sim.manoeuvre import ManoeuvreSettings
from tests._cli import run_main

STEPS_1S = ("simulate", "--manoeuvre", "steps", "--duration", "1")
OTHER_FORMATS = {"run.bag", "run_ros2", "run_ros2mcap", "run.ncom", "run.log"}


def _no_simulation(monkeypatch):
    """Make any simulation fail the test: a refusal must come before it."""
    def fail(*args, **kwargs):
        raise AssertionError("simulated before refusing")

    monkeypatch.setattr("lapkit.sim.manoeuvre.simulate_manoeuvre", fail)
    monkeypatch.setattr("lapkit.sim.loop.simulate_closed_loop", fail)


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


@pytest.mark.parametrize("present", ["run.bag", "run_ros2", "run.log", "run.mcap.summary.json"])
def test_all_formats_refuses_an_existing_output_before_simulating(tmp_path, monkeypatch,
                                                                  present):
    """One of the other formats (or the summary) is there: without --force, exit 2 in one
    line naming it, nothing simulated, nothing written, the file left as it was."""
    _no_simulation(monkeypatch)
    target = tmp_path / present
    if present.endswith("_ros2"):
        target.mkdir()
        (target / "metadata.yaml").write_text("stale\n")
        target = target / "metadata.yaml"
    else:
        target.write_bytes(b"stale\n")
    before = sorted(p.name for p in tmp_path.rglob("*"))
    code, err = run_main(*STEPS_1S, "--all-formats", "-o", tmp_path / "run.mcap")
    assert code == 2
    line = _one_error_line(err)
    assert f"{present}: exists; pass --force to overwrite" in line
    assert target.read_bytes() == b"stale\n"
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_all_formats_with_force_writes_each_once_and_the_summary(tmp_path):
    """With --force the stale files are replaced: every format of lapkit.logs.write_all
    beside the output, each named once in the summary, the summary strict JSON, no
    temporary files left."""
    (tmp_path / "run.bag").write_bytes(b"stale\n")
    (tmp_path / "run.mcap.summary.json").write_text("stale\n")
    code, err = run_main(*STEPS_1S, "--all-formats", "--force", "-o", tmp_path / "run.mcap")
    assert code == 0, err

    def no_nan(token):
        raise AssertionError(f"{token} in the summary")

    summary = json.loads((tmp_path / "run.mcap.summary.json").read_text(),
                         parse_constant=no_nan)
    assert summary["duration_s"] == 1.0
    written = [p.split("/")[-1] for p in summary["written"]]
    assert written[0] == "run.mcap" and sorted(written[1:]) == sorted(OTHER_FORMATS)
    assert {p.name for p in tmp_path.iterdir()} == {*written, "run.mcap.summary.json"}
    assert (tmp_path / "run.bag").read_bytes().startswith(b"#ROSBAG V2.0")  # ROS 1 bag
    assert (tmp_path / "run.mcap").read_bytes()[:5] == b"\x89MCAP"


def test_output_without_a_log_format_is_refused_before_simulating(tmp_path, monkeypatch):
    _no_simulation(monkeypatch)
    code, err = run_main(*STEPS_1S, "-o", tmp_path / "run.txt")
    assert code == 2
    assert "run.txt: no log format ends in '.txt'" in _one_error_line(err)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, expected", [
    (("--solver", "nosuch"), "--solver: unknown configuration (known: paper, "),
    (("--mu-profile", "nosuch"), "nosuch: friction profile: expected 'nominal', 'drop'"),
    (("--controller", "sometimes"), "--controller must be adaptive or fixed"),
])
def test_bad_settings_are_one_line_exit_2(tmp_path, monkeypatch, args, expected):
    _no_simulation(monkeypatch)
    code, err = run_main("simulate", "--distance", "10", *args, "-o", tmp_path / "x.mcap")
    assert code == 2
    assert expected in _one_error_line(err)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("make, expected", [
    (lambda: SimSettings(controller="sometimes"),
     "controller: must be 'adaptive' or 'fixed', got 'sometimes'"),
    (lambda: SimSettings(distance_m=0.0), "distance_m: must be > 0, got 0.0"),
    (lambda: ManoeuvreSettings(kind="slalom"),
     "kind: unknown manoeuvre 'slalom' (known: steps, ramp-steer)"),
    (lambda: ManoeuvreSettings(duration_s=float("nan")), "duration_s: must be > 0, got nan"),
    (lambda: NmpcSettings(mu_limit=1.5), "mu_limit: must be in (0, 1], got 1.5"),
    (lambda: solver_config("nosuch"), "unknown solver configuration 'nosuch' (known: paper, "),
])
def test_library_settings_mistakes_are_the_project_errors(make, expected):
    """The same mistakes through the Python API: lapkit's InputError family (one line, what
    the CLI prints as ``error: ...``), not ValueError or KeyError."""
    with pytest.raises(InputError) as info:
        make()
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_nmpc_refuses_an_unknown_preset_before_building(lc500):
    """Nmpc(config="nosuch") fails first, before it needs the track or the reference."""
    with pytest.raises(InputError, match="unknown solver configuration 'nosuch'"):
        Nmpc(lc500, None, None, config="nosuch")


def test_all_formats_names_are_write_alls(tmp_path):
    """The names simulate checks up front are the ones lapkit.logs.write_all writes (a
    1 s synthetic run), so no format escapes the check."""
    from lapkit.cli.simulate_cmd import output_paths
    from lapkit.logs import write_all
    from lapkit.logs.synthetic import make_run
    from lapkit.track import load_track

    run = make_run(load_track("thunderhill_west"), duration_s=1.0, seed=0).run
    written = {p.name for p in write_all(tmp_path / "run", run).values()}
    for name in ("run.mcap", "run.log", "run_ros2"):
        checked = output_paths(tmp_path / name, all_formats=True)
        assert checked[-1].name == f"{name}.summary.json"
        assert {p.name for p in checked[:-1]} == written
