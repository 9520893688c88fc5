"""NCOM codec: bytes checked against the published layout, scaling, invalid markers, resync."""

from __future__ import annotations

import struct

import numpy as np

from lapkit.logs import ncom


def _one(**over):
    kw = dict(accel_mps2=[[1.2345, -0.5, 9.0]], rate_radps=[[0.01, -0.02, 0.3]],
              lat_rad=[0.69], lon_rad=[-2.135], alt_m=[88.25],
              vel_ned_mps=[[10.0, -3.25, 0.125]], hpr_rad=[[1.5, -0.01, 0.02]])
    kw.update(over)
    return ncom.encode_packets([1_383_000_000.123], **kw)


def test_layout_bytes_and_checksums():
    p = _one()[0]
    assert p.size == 72 and p[0] == 0xE7
    t_ms = round(1_383_000_000.123 * 1000)
    assert int.from_bytes(bytes(p[1:3]), "little") == t_ms % 60000
    assert p[22] == sum(int(b) for b in p[1:22]) % 256
    assert p[61] == sum(int(b) for b in p[1:61]) % 256
    assert p[71] == sum(int(b) for b in p[1:71]) % 256
    # acceleration x: int24 LE in units of 1e-4 m/s^2
    assert int.from_bytes(bytes(p[3:6]), "little", signed=True) == 12345
    # east velocity -3.25 m/s -> -32500
    assert int.from_bytes(bytes(p[46:49]), "little", signed=True) == -32500
    assert struct.unpack("<d", bytes(p[23:31]))[0] == 0.69
    assert struct.unpack("<f", bytes(p[39:43]))[0] == 88.25
    assert p[62] == 0  # first packet carries status channel 0: GPS minutes
    assert struct.unpack("<i", bytes(p[63:67]))[0] == t_ms // 60000


def test_decode_scaling_time_and_invalid():
    p = _one(accel_mps2=[[np.nan, 0.1, 0.2]])
    c = ncom.decode_packets(p)
    assert np.isnan(c["acc_x"][0]) and abs(c["acc_y"][0] - 0.1) < 1e-12
    assert abs(c["rate_z"][0] - 0.3) < 1e-12
    assert abs(c["heading"][0] - 1.5) < 1e-12 and abs(c["vel_d"][0] - 0.125) < 1e-12
    assert abs(c["gps_time_s"][0] - 1_383_000_000.123) < 1e-6


def test_time_across_minute_wrap_and_accuracies():
    t = 1_383_000_059.0 + 0.01 * np.arange(300)  # crosses a GPS minute after 1 s
    n = t.size
    p = ncom.encode_packets(t, accel_mps2=np.zeros((n, 3)), rate_radps=np.zeros((n, 3)),
                            lat_rad=0.6, lon_rad=-2.1, alt_m=10.0, vel_ned_mps=np.zeros((n, 3)),
                            hpr_rad=np.zeros((n, 3)), pos_acc_ned_m=[0.012, 0.034, 0.05],
                            vel_acc_ned_mps=[0.02, 0.02, 0.03], hpr_acc_rad=[1e-3, 2e-4, 2e-4])
    c = ncom.decode_packets(p)
    assert np.max(np.abs(c["gps_time_s"] - t)) < 1e-6
    assert abs(c["pos_acc_e"][-1] - 0.034) < 1e-12
    assert abs(c["heading_acc"][-1] - 1e-3) < 1e-12
    assert np.isnan(c["pos_acc_n"][0])  # channel 3 not yet seen


def test_resynchronise_after_garbage_and_bad_checksums():
    rng = np.random.default_rng(1)
    t = 1_383_000_000.0 + 0.01 * np.arange(50)
    n = t.size
    p = ncom.encode_packets(t, accel_mps2=np.zeros((n, 3)), rate_radps=np.zeros((n, 3)),
                            lat_rad=0.6, lon_rad=-2.1, alt_m=10.0, vel_ned_mps=np.ones((n, 3)),
                            hpr_rad=np.zeros((n, 3)))
    bad = p[10].copy()
    bad[30] ^= 0xFF  # corrupt packet 10 (checksums 2 and 3 fail)
    junk = rng.integers(0, 256, 37, dtype=np.uint8)
    junk[5] = 0xE7  # a false sync byte in the garbage
    stream = b"".join([p[:10].tobytes(), bad.tobytes(), junk.tobytes(), p[11:].tobytes(),
                       b"\xe7\x01\x02"])  # truncated tail
    packets, stats = ncom.find_packets(stream)
    assert stats.packets == 49
    assert stats.bad_checksum >= 2  # the corrupted packet and the false sync
    c = ncom.decode_packets(packets)
    expected = np.delete(t, 10)
    assert np.max(np.abs(c["gps_time_s"] - expected)) < 1e-6
