"""The lapkit command line, run as a user runs it (a subprocess)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def lapkit(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, "-m", "lapkit", *args], capture_output=True,
                            text=True, timeout=120, env={"MPLBACKEND": "Agg",
                                                         "PATH": "/usr/bin:/bin",
                                                         "HOME": "/tmp"})
    if check and result.returncode != 0:
        raise AssertionError(f"lapkit {' '.join(args)} failed:\n{result.stderr}")
    return result


def test_version():
    from lapkit import __version__

    assert lapkit("--version").stdout.strip() == f"lapkit {__version__}"


def test_vehicle_show_json_is_si_and_validated():
    data = json.loads(lapkit("vehicle", "show", "lc500", "--json").stdout)
    assert data["chassis"]["wheelbase_m"] == pytest.approx(2.87)
    assert data["load_transfer"]["k_1ps"] == 3.01
    assert data["derived"]["static_brake_ratio_front_rear"] == pytest.approx(1.13, abs=0.005)


def test_bad_vehicle_file_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('base = "lc500"\n[tyres]\nmu = 1\n')
    result = lapkit("vehicle", "show", str(bad), check=False)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert str(bad) in lines[0] and "tyres.mu" in lines[0]
    assert "Traceback" not in result.stderr


def test_track_info_json_and_unknown_track():
    data = json.loads(lapkit("track", "info", "monza", "--json").stdout)
    assert 5000 < data["length_m"] < 6500
    assert data["min_radius_m"] > 0
    result = lapkit("track", "info", "no_such_track", check=False)
    assert result.returncode == 2
    assert "unknown track 'no_such_track'" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.slow  # moved from the default run (its 5-minute budget)
def test_track_plot_writes_and_refuses_overwrite(tmp_path):
    out = tmp_path / "zandvoort.png"
    lapkit("track", "plot", "zandvoort", "-o", str(out))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    before = out.stat().st_mtime_ns
    again = lapkit("track", "plot", "zandvoort", "-o", str(out), check=False)
    assert again.returncode == 2 and "--force" in again.stderr
    assert out.stat().st_mtime_ns == before
    bad = lapkit("track", "plot", "zandvoort", "-o", str(tmp_path / "x.gif"), check=False)
    assert bad.returncode == 2 and "unsupported image type" in bad.stderr
    assert list(tmp_path.iterdir()) == [out]  # no temp files left behind


def test_track_import_to_file_then_info(tmp_path):
    from lapkit.track import DATA_DIR

    source = DATA_DIR / "racetrack_database" / "Spa.csv"
    out = tmp_path / "spa_copy.csv"
    lapkit("track", "import", str(source), "--name", "spa_copy", "-o", str(out))
    data = json.loads(lapkit("track", "info", str(out), "--json").stdout)
    reference = json.loads(lapkit("track", "info", "spa", "--json").stdout)
    assert data["length_m"] == pytest.approx(reference["length_m"], rel=2e-3)
