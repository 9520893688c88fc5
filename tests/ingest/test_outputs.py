"""What ``lapkit ingest`` writes: the table and its sidecar, never one over the other."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from lapkit.errors import InputError


@pytest.mark.parametrize("name", ["s.json", "s", "s.csv"])
def test_output_that_is_not_parquet_is_refused(cli, written, tmp_path, name):
    out = tmp_path / name
    code, _, err = cli("ingest", written["mcap"], "--track", "thunderhill_west", "-o", out)
    assert code == 2
    assert err == f"error: {out}: a session table must end in .parquet (its JSON sidecar is " \
                  f"written beside it as s.json)\n"
    assert not list(tmp_path.iterdir())


def test_force_does_not_let_the_sidecar_replace_the_table(cli, written, tmp_path):
    out = tmp_path / "s.json"
    out.write_text('{"mine": 1}')
    code, _, err = cli("ingest", written["mcap"], "--track", "thunderhill_west", "-o", out,
                       "--force")
    assert code == 2 and "must end in .parquet" in err
    assert json.loads(out.read_text()) == {"mine": 1}  # untouched
    assert [p.name for p in tmp_path.iterdir()] == ["s.json"]


def test_table_and_sidecar_are_two_files(cli, written, tmp_path):
    out = tmp_path / "s.parquet"
    code, _, err = cli("ingest", written["mcap"], "--track", "thunderhill_west", "-o", out)
    assert code == 0, err
    table = pd.read_parquet(out)
    meta = json.loads((tmp_path / "s.json").read_text())
    assert meta["rows"] == len(table) == 8000  # 80 s at 100 Hz


def test_session_write_refuses_a_non_parquet_path(written, track, tmp_path):
    from lapkit.ingest import ingest

    s = ingest([written["ncom"], written["candump"]], track=track)
    with pytest.raises(InputError, match=r"must end in \.parquet"):
        s.write(tmp_path / "s.json", force=True)
    assert not list(tmp_path.iterdir())
