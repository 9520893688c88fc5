"""CAN: the batch decoder against cantools, the stock Toyota frames, unknown ids, short frames."""

from __future__ import annotations

import cantools
import numpy as np
import pytest

from lapkit.logs.dbc import SHIPPED, BatchDecoder, load_dbc, shipped_dbc_path


@pytest.mark.parametrize("name", list(SHIPPED))
def test_batch_decoder_matches_cantools(name):
    db = load_dbc(shipped_dbc_path(name))
    bd = BatchDecoder(db)
    rng = np.random.default_rng(0)
    checked = 0
    for m in db.messages:
        if m.is_multiplexed() or m.length > 8:
            continue
        data = rng.integers(0, 256, (20, 8), dtype=np.uint8)
        out, _ = bd.decode(np.arange(20.0), np.full(20, m.frame_id), np.full(20, 8), data)
        for i in range(20):
            try:
                ref = m.decode(bytes(data[i, : m.length]), decode_choices=False)
            except cantools.database.DecodeError:
                continue
            for sig in m.signals:
                assert out[m.name][sig.name][i] == pytest.approx(ref[sig.name], abs=1e-9)
                checked += 1
    assert checked >= 500


def test_toyota_wheel_speeds_and_steer_angle_decode_to_encoded_values():
    db = cantools.database.load_file(str(shipped_dbc_path("toyota_nodsu_pt")), strict=False)
    ws = db.get_message_by_name("WHEEL_SPEEDS")
    sa = db.get_message_by_name("STEER_ANGLE_SENSOR")
    speeds = {"WHEEL_SPEED_FL": 101.23, "WHEEL_SPEED_FR": 99.87, "WHEEL_SPEED_RL": 0.0,
              "WHEEL_SPEED_RR": 250.5}
    raw_ws = ws.encode({**speeds, **{f"{k}_FAULT": 0 for k in speeds}} if any(
        s.name.endswith("_FAULT") for s in ws.signals) else speeds, strict=False)
    raw_sa = sa.encode({"STEER_ANGLE": -123.0, "STEER_FRACTION": 0.3, "STEER_RATE": 45.0})
    bd = BatchDecoder(load_dbc(shipped_dbc_path("toyota_nodsu_pt")))
    data = np.zeros((2, 8), np.uint8)
    data[0, : len(raw_ws)] = np.frombuffer(raw_ws, np.uint8)
    data[1, : len(raw_sa)] = np.frombuffer(raw_sa, np.uint8)
    out, stats = bd.decode(np.array([0.0, 0.01]), np.array([ws.frame_id, sa.frame_id]),
                           np.array([8, 8]), data)
    for k, v in speeds.items():  # 0.01 km/h resolution
        assert out["WHEEL_SPEEDS"][k][0] == pytest.approx(v, abs=0.006)
    assert out["STEER_ANGLE_SENSOR"]["STEER_ANGLE"][0] == pytest.approx(-123.0)  # 1.5 deg LSB
    assert out["STEER_ANGLE_SENSOR"]["STEER_FRACTION"][0] == pytest.approx(0.3)
    assert out["STEER_ANGLE_SENSOR"]["STEER_RATE"][0] == pytest.approx(45.0)
    assert stats.decoded == 2


def test_unknown_ids_and_short_frames_are_counted_and_skipped():
    db = load_dbc()
    bd = BatchDecoder(db)
    msg = db.get_message_by_name("LAPKIT_WHEEL_SPEEDS")
    raw = msg.encode({"WHEEL_SPEED_FL": 10.0, "WHEEL_SPEED_FR": 11.0, "WHEEL_SPEED_RL": 12.0,
                      "WHEEL_SPEED_RR": 13.0})
    data = np.tile(np.frombuffer(raw, np.uint8), (4, 1))
    out, stats = bd.decode(np.arange(4.0), np.array([msg.frame_id, 0x7DF, msg.frame_id, 0x7DF]),
                           np.array([8, 8, 3, 8]), data)
    assert stats.unknown_ids == {0x7DF: 2}
    assert stats.short_frames == {msg.frame_id: 1}
    assert out["LAPKIT_WHEEL_SPEEDS"]["WHEEL_SPEED_RR"].tolist() == [13.0]


def test_lapkit_dbc_frames_and_units():
    db = load_dbc()
    ids = {m.name: (m.frame_id, m.cycle_time) for m in db.messages}
    assert ids["LAPKIT_STEER_CMD"] == (0x100, 10) and ids["LAPKIT_WHEEL_SPEEDS"] == (0x201, 20)
    units = {s.unit for m in db.messages for s in m.signals}
    assert units <= {"rad", "rad/s", "N.m", "", None}


def test_remote_error_and_extended_frames_are_not_decoded_as_dbc_messages():
    db = load_dbc()
    msg = db.get_message_by_name("LAPKIT_STEER_CMD")  # 0x100, a standard (11-bit) id
    assert not msg.is_extended_frame
    data = np.tile(np.frombuffer(msg.encode({"ROADWHEEL_ANGLE_CMD": 0.1,
                                             "ROADWHEEL_RATE_CMD": 0.0, "STEER_CMD_COUNTER": 1,
                                             "STEER_CMD_ENABLE": 1}), np.uint8), (4, 1))
    # a data frame, a remote frame (same id), an error frame, the id as a 29-bit extended id
    out, stats = BatchDecoder(db).decode(
        np.arange(4.0), np.full(4, 0x100), np.full(4, 8), data,
        is_error=np.array([False, False, True, False]),
        is_remote=np.array([False, True, False, False]),
        is_extended=np.array([False, False, False, True]))
    assert out["LAPKIT_STEER_CMD"]["t_s"].tolist() == [0.0]
    assert out["LAPKIT_STEER_CMD"]["ROADWHEEL_ANGLE_CMD"][0] == pytest.approx(0.1)
    assert stats.error_frames == 1 and stats.remote_frames == {0x100: 1}
    assert stats.unknown_ids == {0x100: 1}  # 0x100x is not in the DBC
    assert stats.decoded == 1


def test_info_keeps_remote_and_error_frames_apart(cli):
    """python-can's logfile.asc: remote frames on 0x100/0x200 (ids of lapkit's DBC), error
    frames, extended ids; counted from the file's text."""
    import json
    import re
    from pathlib import Path

    asc = Path(__file__).resolve().parents[1] / "data" / "foreign" / "python-can" / "logfile.asc"
    text = asc.read_text()
    remote = re.findall(r"^\s*[\d.]+ \d+ ([0-9A-F]+) +Tx r\b", text, re.M)
    errors = len(re.findall(r"ErrorFrame", text))
    assert remote == ["100", "200", "300"] and errors == 4
    code, out, err = cli("info", asc, "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["can_error_frames"] == errors
    assert {r["id"] for r in data["can_remote_frames"]} >= {"0x100", "0x200", "0x300"}
    ids = {c["id"] for c in data["can_ids"]}
    assert "0x0" not in ids and "0x100" not in ids and "0x200" not in ids
    assert data["can_ids_known"] == 0  # none of its data frames is in lapkit's DBC
    assert "0x18ebff00x" in ids  # extended, as the file writes it
    assert sum(c["count"] for c in data["can_ids"]) + errors + sum(
        r["count"] for r in data["can_remote_frames"]) == data["messages"]
