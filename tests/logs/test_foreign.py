"""Logs written by other projects' tools (tests/data/foreign, with their licences): lapkit's
counts and values against those of the libraries that wrote or read them independently."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from lapkit.ingest import ingest
from lapkit.logs.readers import read_log

FOREIGN = Path(__file__).resolve().parents[1] / "data" / "foreign"
SERVICES_MCAP = FOREIGN / "rosbag2" / "topics_and_services.mcap"


def mcap_counts(path):
    """Messages per topic, from mcap's own reader (summary statistics)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    counts = {}
    for cid, n in s.statistics.channel_message_counts.items():
        if n:
            counts[s.channels[cid].topic] = counts.get(s.channels[cid].topic, 0) + n
    return counts


# ----------------------------------------------------------------------- service-event channels
def test_info_on_a_mcap_with_service_event_channels():
    from lapkit.cli import app

    r = CliRunner().invoke(app, ["info", str(SERVICES_MCAP), "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)  # nothing but the JSON on stdout
    expected = mcap_counts(SERVICES_MCAP)
    assert expected == {"/parameter_events": 7, "/add_two_ints/_service_event": 6}
    assert {t["topic"]: t["count"] for t in data["topics"]} == expected
    assert data["messages"] == 13
    (warning,) = data["warnings"]
    assert "/add_two_ints/_service_event" in warning and "skipped" in warning
    assert "\n" not in warning


def test_service_channel_in_a_car_log_does_not_stop_ingest(written, track, tmp_path):
    """lapkit's own MCAP with the foreign file's service-event channel spliced in."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    out = tmp_path / "with_service.mcap"
    with open(out, "wb") as g:
        w = Writer(g)
        w.start(profile="ros2", library="test")
        for src in (written["mcap"], SERVICES_MCAP):
            schemas, channels = {}, {}
            with open(src, "rb") as f:
                for schema, ch, msg in make_reader(f).iter_messages():
                    if src == SERVICES_MCAP and "_service_event" not in ch.topic:
                        continue
                    if ch.id not in channels:
                        if schema.id not in schemas:
                            schemas[schema.id] = w.register_schema(schema.name, schema.encoding,
                                                                   schema.data)
                        channels[ch.id] = w.register_channel(ch.topic, ch.message_encoding,
                                                             schemas[schema.id])
                    w.add_message(channels[ch.id], log_time=msg.log_time, data=msg.data,
                                  publish_time=msg.publish_time)
        w.finish()
    log = read_log(out)
    assert log.topics["/add_two_ints/_service_event"].count == 6
    assert log.message_count == sum(mcap_counts(out).values())
    ref = ingest([written["mcap"]], track=track)
    s = ingest([out], track=track)
    assert any("/add_two_ints/_service_event" in w for w in s.meta["warnings"])
    a = s.table.select_dtypes("number").to_numpy(float)
    np.testing.assert_array_equal(a, ref.table.select_dtypes("number").to_numpy(float))


def test_cli_ingest_names_what_is_missing_in_one_line(cli, tmp_path):
    out = tmp_path / "s.parquet"
    code, _, err = cli("ingest", SERVICES_MCAP, "--track", "thunderhill_west", "-o", out)
    assert code == 2
    assert err.startswith(f"error: {SERVICES_MCAP}: no navigation data")
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not list(tmp_path.iterdir())  # nothing written
