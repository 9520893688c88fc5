"""The simulator's MCAP files are ROS 2 MCAP: every channel CDR with a ``ros2msg`` schema, the
controller internals and the truth as ``std_msgs/msg/String`` carrying one JSON row each, so
rosbags' AnyReader and mcap-ros2-support open them (issue 16, item 8). Older files with JSON
channels still read, and ``lapkit.logs.convert`` rewrites them."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from lapkit.logs import msgdefs, write_mcap
from lapkit.logs.convert import convert_json_channels
from lapkit.logs.info import log_info
from lapkit.logs.readers import read_log
from lapkit.logs.synthetic import make_run

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"
LAPKIT_TOPICS = ("/lapkit/controller", "/lapkit/truth")
SHIPPED = sorted(SAMPLES.glob("*.mcap")) + [SAMPLES / n for n in
                                            ("excerpt_ros2", "excerpt_ros2mcap", "excerpt.bag")]
#: decoding all 152 000 messages of the two-lap log with mcap_ros2 takes 4 s: the default run
#: decodes its two lapkit topics (and counts the rest); the slow run decodes every message
BIG = "thw_adaptive_2laps.mcap"
CASES = [pytest.param(p, p.name != BIG, id=p.name) for p in SHIPPED] + [
    pytest.param(SAMPLES / BIG, True, id=f"{BIG}-every-message", marks=pytest.mark.slow)]


@pytest.mark.parametrize(("path", "every_message"), CASES)
def test_shipped_log_opens_in_rosbags_and_mcap_ros2(path, every_message):
    if not path.exists():
        pytest.skip(f"{path.name} not shipped")
    info = {t["topic"]: t["count"] for t in log_info(path)["topics"]}
    assert info.get("/lapkit/truth", 0) > 0
    counts: dict[str, int] = {}
    with AnyReader([path], default_typestore=msgdefs.typestore_ros2()) as reader:
        for conn in reader.connections:
            if conn.topic in LAPKIT_TOPICS:
                assert conn.msgtype == msgdefs.STRING, (conn.topic, conn.msgtype)
        for conn, _, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic in LAPKIT_TOPICS:
                assert isinstance(json.loads(reader.deserialize(raw, conn.msgtype).data), dict)
    assert counts == info
    if path.suffix != ".mcap":
        return
    counts = {}
    with open(path, "rb") as f:  # mcap-ros2-support's decoder (its reader module is
        reader = make_reader(f, decoder_factories=[DecoderFactory()])  # deprecated)
        topics = None if every_message else list(LAPKIT_TOPICS)
        for schema, channel, _, msg in reader.iter_decoded_messages(topics=topics):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic in LAPKIT_TOPICS:
                assert schema.name == msgdefs.STRING
                assert "t_s" in json.loads(msg.data)
        if not every_message:  # the other topics' counts from the summary
            stats = reader.get_summary()
            for cid, n in stats.statistics.channel_message_counts.items():
                counts.setdefault(stats.channels[cid].topic, n)
    assert counts == info


@pytest.fixture(scope="module")
def tiny(track):
    """5 s of a synthetic run whose true friction varies (so the session's columns can be
    told from a constant)."""
    run = make_run(track, duration_s=5.0, seed=4).run
    truth = dict(run.truth)
    truth["mu_front"] = np.linspace(0.9, 1.1, run.n)
    truth["mu_rear"] = np.linspace(1.05, 0.95, run.n)
    return dataclasses.replace(run, truth=truth)


def _rows(path: Path, topic: str) -> list[dict]:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [json.loads(m.data) for _, _, _, m in reader.iter_decoded_messages(topics=[topic])]


def test_fresh_mcap_has_string_topics(tiny, tmp_path):
    path = write_mcap(tmp_path / "fresh.mcap", tiny)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    by_topic = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    for topic in LAPKIT_TOPICS:
        assert by_topic[topic].name == "std_msgs/msg/String"
        assert by_topic[topic].data == b"string data\n"
    truth = _rows(path, "/lapkit/truth")
    assert len(truth) == tiny.n
    assert truth[7]["mu_front"] == pytest.approx(tiny.truth["mu_front"][7], rel=1e-6)
    assert len(_rows(path, "/lapkit/controller")) == len(tiny.internals["t_s"])
    log = read_log(path)
    assert log.topics["/lapkit/truth"].msgtype == "std_msgs/msg/String"
    assert log.topics["/lapkit/truth"].json_rows == truth
    with AnyReader([path], default_typestore=msgdefs.typestore_ros2()) as reader:
        assert sum(1 for _ in reader.messages()) == log.message_count


def _as_old_json_file(new: Path, old: Path) -> None:
    """``new`` rewritten the way lapkit wrote MCAP before: JSON channels with a jsonschema
    schema for the two lapkit topics (built with the mcap library, not lapkit)."""
    with open(new, "rb") as f, open(old, "wb") as g:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        w = Writer(g)
        w.start(profile="ros2", library="lapkit")
        ids = {}
        for c in sorted(summary.channels.values(), key=lambda c: c.id):
            if c.topic in LAPKIT_TOPICS:
                sid = w.register_schema(c.topic.strip("/").replace("/", "."), "jsonschema",
                                        b'{"type":"object"}')
                ids[c.id] = w.register_channel(c.topic, "json", sid)
            else:
                s = summary.schemas[c.schema_id]
                ids[c.id] = w.register_channel(c.topic, "cdr", w.register_schema(
                    s.name, s.encoding, s.data))
        for _, ch, m, ros in reader.iter_decoded_messages(log_time_order=False):
            data = ros.data.encode() if ch.topic in LAPKIT_TOPICS else m.data
            w.add_message(ids[ch.id], log_time=m.log_time, data=data,
                          publish_time=m.publish_time)
        w.finish()


def test_old_json_channel_file_still_reads_and_converts(tiny, tmp_path, track):
    from lapkit.ingest import ingest

    new = write_mcap(tmp_path / "new.mcap", tiny)
    old = tmp_path / "old.mcap"
    _as_old_json_file(new, old)
    log_old, log_new = read_log(old), read_log(new)
    assert log_old.topics["/lapkit/truth"].msgtype == "json"
    for topic in LAPKIT_TOPICS:
        assert log_old.topics[topic].json_rows == log_new.topics[topic].json_rows
    session_old = ingest([old], track=track).table
    session_new = ingest([new], track=track).table
    assert session_old.equals(session_new)
    inside = session_new["t_s"].between(0.5, 4.5)
    np.testing.assert_allclose(session_new["true_mu_front"][inside],
                               np.interp(session_new["t_s"][inside], tiny.t_s,
                                         tiny.truth["mu_front"]), atol=1e-6)

    done = convert_json_channels(old, tmp_path / "converted.mcap")
    assert done.converted == list(LAPKIT_TOPICS)
    converted = done.target
    with open(new, "rb") as f, open(converted, "rb") as g:
        a = [(c.topic, m.log_time, m.publish_time, m.data)
             for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
        b = [(c.topic, m.log_time, m.publish_time, m.data)
             for _, c, m in make_reader(g).iter_messages(log_time_order=False)]
        g.seek(0)
        schemas = {s.id: s for s in make_reader(g).get_summary().schemas.values()}
    assert a == b  # every message as the writer writes it now, in the same order
    assert {s.encoding for s in schemas.values()} == {"ros2msg"}
    with AnyReader([converted], default_typestore=msgdefs.typestore_ros2()) as reader:
        assert sum(1 for _ in reader.messages()) == log_new.message_count
    again = convert_json_channels(converted)
    assert again.converted == [] and again.messages == {}  # nothing left to convert
