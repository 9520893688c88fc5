"""A log that leaves the track: a warning when a share of the distance is off it, an error
when the log is plainly elsewhere; the shares checked against the positions written."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from lapkit.errors import InputError
from lapkit.ingest import ingest, load_mapping
from lapkit.logs import write_can_log, write_ncom
from lapkit.track.geodesy import enu_to_geodetic

MARGIN_M = 5.0  # the edge margin of docs/logs.md


def displaced_run(synthetic, track, t_from, t_to, offset_m=25.0, ramp_s=2.0):
    """The synthetic run moved ``offset_m`` to the left of its path between ``t_from`` and
    ``t_to`` (smooth ramps), and the share of the distance driven that ends more than the
    margin outside the edges, from the truth's s and e (not from lapkit's projection)."""
    tr, run = synthetic.truth, synthetic.run
    t = tr["t_s"]
    up = np.clip((t - t_from) / ramp_s, 0, 1)
    down = np.clip((t_to - t) / ramp_s, 0, 1)
    bump = offset_m * np.minimum(up, down) ** 2 * (3 - 2 * np.minimum(up, down))
    e = tr["e_m"] + bump
    x, y = track.to_xy(tr["s_m"], e)
    md = track.metadata
    lat, lon, alt = enu_to_geodetic(x, y, tr["z_m"], md["origin_lat_deg"],
                                    md["origin_lon_deg"], md.get("origin_alt_m", 0.0))
    moved = dataclasses.replace(run, lat_deg=lat, lon_deg=lon, alt_m=alt, x_m=x, y_m=y)
    off = (e > track.interp("width_left_m", tr["s_m"]) + MARGIN_M) | (
        e < -track.interp("width_right_m", tr["s_m"]) - MARGIN_M)
    step = np.hypot(np.diff(x), np.diff(y))
    return moved, float(step[off[1:]].sum() / step.sum())


def write(tmp_path, name, run):
    return [write_ncom(tmp_path / f"{name}.ncom", run), write_can_log(tmp_path / f"{name}.log",
                                                                       run)]


def test_on_track_session_has_no_warning(written, track):
    s = ingest([written["ncom"], written["candump"]], track=track)
    assert s.meta["on_track_distance_fraction"] == 1.0 and s.meta["warnings"] == []
    assert s.meta["max_abs_e_m"] < 1.6  # the synthetic weave: 1.5 m


def test_an_excursion_off_the_track_is_a_warning(synthetic, track, tmp_path):
    run, off = displaced_run(synthetic, track, 20.0, 36.0)
    assert 0.15 < off < 0.25
    s = ingest(write(tmp_path, "excursion", run), track=track)
    assert s.meta["on_track_distance_fraction"] == pytest.approx(1 - off, abs=0.01)
    assert s.meta["max_abs_e_m"] == pytest.approx(25.0, abs=2.0)
    (w,) = s.meta["warnings"]
    share = re.search(r": ([\d.]+) % of the (\d+) m driven .* outside the edges of track "
                      r"'thunderhill_west'", w)
    assert share and float(share[1]) == pytest.approx(100 * off, abs=1.0)


def test_a_log_mostly_elsewhere_fails_in_one_line(synthetic, track, tmp_path, cli):
    run, off = displaced_run(synthetic, track, 5.0, 75.0)
    assert off > 0.8
    paths = write(tmp_path, "elsewhere", run)
    with pytest.raises(InputError, match=r"the log is not on this track"):
        ingest(paths, track=track)
    out = tmp_path / "s.parquet"
    code, _, err = cli("ingest", *paths, "--track", "thunderhill_west", "-o", out)
    assert code == 2 and err.count("\n") == 1 and "wrong --track" in err
    assert not out.exists()
    # a mapping accepts it on purpose (a skid pad next to the track, say)
    mp = load_mapping()
    mp["session"]["min_on_track_fraction"] = 0.0
    s = ingest(paths, track=track, mapping=mp)
    assert s.meta["on_track_distance_fraction"] == pytest.approx(1 - off, abs=0.01)
    assert len(s.meta["warnings"]) == 1
