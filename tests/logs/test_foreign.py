"""Logs written by other projects' tools (tests/data/foreign, with their licences): lapkit's
counts and values against those of the libraries that wrote or read them independently."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lapkit.ingest import ingest
from lapkit.logs.readers import read_log

FOREIGN = Path(__file__).resolve().parents[1] / "data" / "foreign"
SERVICES_MCAP = FOREIGN / "rosbag2" / "topics_and_services.mcap"


@pytest.fixture(scope="module")
def short(track, tmp_path_factory):
    """8 s of a synthetic run on the track in every format (quicker to rewrite than 80 s)."""
    from lapkit.logs import write_all
    from lapkit.logs.synthetic import make_run

    run = make_run(track, duration_s=8.0, seed=4).run
    return write_all(tmp_path_factory.mktemp("short") / "run", run)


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


def with_service_channel(src, out):
    """The MCAP ``src`` with the foreign file's service-event channel spliced in (mcap's reader
    and writer)."""
    from mcap.writer import Writer

    from tests._mcap import copy_messages

    with open(out, "wb") as g:
        w = Writer(g)
        w.start(profile="ros2", library="test")
        copy_messages(w, src)
        copy_messages(w, SERVICES_MCAP, lambda ch, n: "_service_event" in ch.topic)
        w.finish()
    return out


def bag_folder(storage, folder):
    """A rosbag2 folder (mcap storage) around the MCAP ``storage``, its metadata.yaml written
    from the file's own summary (mcap's reader) with the storage's QoS."""
    import shutil

    from mcap.reader import make_reader

    folder.mkdir()
    shutil.copy(storage, folder / storage.name)
    with open(storage, "rb") as f:
        s = make_reader(f).get_summary()
    counts, st = s.statistics.channel_message_counts, s.statistics
    topics = "".join(
        f"  - message_count: {counts.get(cid, 0)}\n    topic_metadata:\n"
        f"      name: {ch.topic}\n"
        f"      offered_qos_profiles: {json.dumps(ch.metadata.get('offered_qos_profiles', ''))}\n"
        f"      serialization_format: cdr\n      type: {s.schemas[ch.schema_id].name}\n"
        f"      type_description_hash: {ch.metadata.get('topic_type_hash', '')}\n"
        for cid, ch in sorted(s.channels.items()))
    (folder / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: mcap\n"
        f"  duration:\n    nanoseconds: {st.message_end_time - st.message_start_time}\n"
        f"  starting_time:\n    nanoseconds_since_epoch: {st.message_start_time}\n"
        f"  message_count: {st.message_count}\n  relative_file_paths:\n    - {storage.name}\n"
        "  compression_format: ''\n  compression_mode: ''\n"
        "  topics_with_message_count:\n" + topics)
    return folder


def test_service_channel_in_a_car_log_does_not_stop_ingest(short, track, tmp_path):
    """lapkit's own MCAP with the foreign file's service-event channel spliced in."""
    out = with_service_channel(short["mcap"], tmp_path / "with_service.mcap")
    log = read_log(out)
    assert log.topics["/add_two_ints/_service_event"].count == 6
    assert log.message_count == sum(mcap_counts(out).values())
    ref = ingest([short["mcap"]], track=track)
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


# ----------------------------------------------------------------- ROS 2 bags whose QoS differ
TALKER_TOPICS = {"/topic": 10, "/rosout": 10, "/parameter_events": 0}


def storage_messages(path):
    """(topic, log time ns) of every message in a rosbag2 storage file, read with sqlite3 or
    mcap's reader (not rosbags)."""
    if path.suffix == ".db3":
        import sqlite3

        with sqlite3.connect(path) as db:
            return db.execute("SELECT topics.name, messages.timestamp FROM messages JOIN topics "
                              "ON messages.topic_id = topics.id ORDER BY timestamp").fetchall()
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(ch.topic, m.log_time) for _, ch, m in make_reader(f).iter_messages()]


@pytest.mark.parametrize("folder,storage", [("talker_sqlite3", "talker.db3"),
                                            ("talker_mcap", "talker.mcap")])
def test_rosbag2_talker_bags_whose_qos_differ_are_read(folder, storage):
    from ruamel.yaml import YAML

    path = FOREIGN / "rosbag2" / folder
    meta = YAML(typ="safe").load((path / "metadata.yaml").read_text())
    listed = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]}
    assert listed == TALKER_TOPICS
    rows = storage_messages(path / storage)
    log = read_log(path)
    assert {t.name: t.count for t in log.topics.values()} == listed
    assert log.message_count == len(rows) == 20
    for name in ("/topic", "/rosout"):
        np.testing.assert_array_equal(log.topics[name].log_time_ns,
                                      [t for n, t in rows if n == name])
    assert any("read the storage file(s) directly: 20 messages" in w for w in log.warnings)


def test_lapkit_bag_with_other_qos_in_metadata_gives_the_same_session(short, track, tmp_path):
    import shutil

    bag = tmp_path / "qos_ros2"
    shutil.copytree(short["ros2_sqlite3"], bag)
    meta = bag / "metadata.yaml"
    qos = ('"- history: 3\\n  depth: 0\\n  reliability: 1\\n  durability: 2\\n  deadline:\\n'
           '    sec: 0\\n    nsec: 0\\n  lifespan:\\n    sec: 0\\n    nsec: 0\\n  liveliness: 1'
           '\\n  liveliness_lease_duration:\\n    sec: 0\\n    nsec: 0\\n'
           '  avoid_ros_namespace_conventions: false"')
    text = meta.read_text()
    assert text.count("offered_qos_profiles: []") >= 6
    meta.write_text(text.replace("offered_qos_profiles: []", f"offered_qos_profiles: {qos}"))
    rows = storage_messages(next(bag.glob("*.db3")))
    log = read_log(bag)
    assert log.message_count == len(rows) > 5_000
    assert any("read the storage file(s) directly" in w for w in log.warnings)  # it did differ
    ref = ingest([short["ros2_sqlite3"]], track=track)
    s = ingest([bag], track=track)
    np.testing.assert_array_equal(s.table.select_dtypes("number").to_numpy(float),
                                  ref.table.select_dtypes("number").to_numpy(float))


# --------------------------------------------------------------------------- truncated BLF
def python_can_frames(path):
    """Frames python-can's BLFReader yields before it stops or fails."""
    import can

    n = 0
    try:
        for _ in can.BLFReader(str(path)):
            n += 1
    except Exception:  # struct.error on a cut container
        pass
    return n


def blf_header(path):
    """(file size, object count) as the BLF header states them (bytes 16-23, 32-35)."""
    import struct

    head = Path(path).read_bytes()[:36]
    size, _, objects = struct.unpack_from("<QQL", head, 16)
    return size, objects


def test_foreign_blf_cut_short_keeps_the_frames_before_and_warns(tmp_path):
    src = FOREIGN / "python-can" / "issue_1905.blf"
    assert blf_header(src) == (524, 22) and python_can_frames(src) == 22
    cut = tmp_path / "cut.blf"
    cut.write_bytes(src.read_bytes()[:300])
    kept = python_can_frames(cut)
    assert kept == 10
    log = read_log(cut)
    assert log.message_count == kept
    (w,) = log.warnings
    assert "truncated" in w and "states 524 bytes and 22 objects" in w and "12 lost" in w
    assert log.lost["frames_read"] == 10 and log.lost["objects_stated"] == 22
    assert read_log(src).warnings == []  # the whole file: no warning


def test_lapkit_blf_cut_to_half(synthetic, tmp_path, cli):
    from lapkit.logs import write_can_log

    full = write_can_log(tmp_path / "run.blf", synthetic.run)
    stated_bytes, stated = blf_header(full)
    assert stated == python_can_frames(full) == read_log(full).message_count
    cut = tmp_path / "half.blf"
    cut.write_bytes(full.read_bytes()[: stated_bytes // 2])
    kept = python_can_frames(cut)
    assert 0.3 * stated < kept < 0.6 * stated
    log = read_log(cut)
    assert log.message_count == kept
    assert f"{stated - kept} lost" in log.warnings[0]
    code, out, err = cli("info", cut, "--json")
    assert code == 0, err
    assert json.loads(out)["warnings"] == log.warnings
    nothing = tmp_path / "nothing.blf"
    nothing.write_bytes(full.read_bytes()[:200])  # header and a cut first container
    code, _, err = cli("info", nothing)
    assert code == 2 and err.count("\n") == 1
    assert "truncated BLF, no frame readable" in err


# ------------------------------------------------------------ ROS 2 bag folders with services
def test_rosbag2_folder_with_service_events(tmp_path, cli):
    from rosbags.highlevel import AnyReader

    folder = bag_folder(SERVICES_MCAP, tmp_path / "services")
    with pytest.raises(Exception, match="Could not parse"):  # rosbags' AnyReader alone
        AnyReader([folder]).open()
    code, out, err = cli("info", folder, "--json")
    assert code == 0, err
    data = json.loads(out)
    assert {t["topic"]: t["count"] for t in data["topics"] if t["count"]} == mcap_counts(
        SERVICES_MCAP)
    (w,) = data["warnings"]
    assert "cannot parse the message definition of example_interfaces/srv/AddTwoInts_Event" in w


def test_lapkit_rosbag2_with_a_service_channel_gives_the_same_session(short, track,
                                                                      tmp_path):
    (storage,) = short["ros2_mcap"].glob("*.mcap")
    merged = with_service_channel(storage, tmp_path / "merged.mcap")
    folder = bag_folder(merged, tmp_path / "car_ros2mcap")
    ref = ingest([short["ros2_mcap"]], track=track)
    s = ingest([folder], track=track)
    assert s.meta["sources"][0]["messages"] == sum(mcap_counts(merged).values())
    np.testing.assert_array_equal(s.table.select_dtypes("number").to_numpy(float),
                                  ref.table.select_dtypes("number").to_numpy(float))


def test_a_bag_cut_short_is_one_line(written, tmp_path, cli):
    cut = tmp_path / "cut.bag"
    cut.write_bytes(written["bag"].read_bytes()[: written["bag"].stat().st_size // 2])
    code, _, err = cli("info", cut)
    assert code == 2 and err.count("\n") == 1
    assert "cannot open bag" in err and "rosbag reindex" in err


# ----------------------------------------------------- one topic from two publishers (ROS 1)
def test_a_topic_in_two_connections_is_one_topic(short, track, tmp_path):
    """/can/rx from two publishers (two ROS 1 connections, frames alternating): one topic with
    every frame in time order, the same session as the one-publisher bag."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer

    from lapkit.logs import msgdefs

    store = msgdefs.typestore_ros1()
    bag = tmp_path / "two_publishers.bag"
    with AnyReader([short["bag"]], default_typestore=store) as reader, Writer(bag) as w:
        conns = {}
        for c in reader.connections:
            conns[c.id] = [w.add_connection(c.topic, c.msgtype, typestore=store,
                                            callerid=f"/node_{i}")
                           for i in range(2 if c.topic == "/can/rx" else 1)]
        for k, (c, t, raw) in enumerate(reader.messages()):
            w.write(conns[c.id][k % len(conns[c.id])], t, raw)
    with AnyReader([bag], default_typestore=store) as reader:
        assert sum(1 for c in reader.connections if c.topic == "/can/rx") == 2
        frames = sum(c.msgcount for c in reader.connections if c.topic == "/can/rx")
    log = read_log(bag)
    assert log.topics["/can/rx"].count == frames == read_log(short["bag"]).topics[
        "/can/rx"].count
    assert np.all(np.diff(log.topics["/can/rx"].log_time_ns) >= 0)
    ref = ingest([short["bag"]], track=track)
    s = ingest([bag], track=track)
    np.testing.assert_array_equal(s.table.select_dtypes("number").to_numpy(float),
                                  ref.table.select_dtypes("number").to_numpy(float))
