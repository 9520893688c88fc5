"""OxTS NCOM structure-A packets: a vectorised encoder and a resynchronising decoder.

No maintained Python NCOM library exists, so this is lapkit's own, written from OxTS's published
NCOM description ("NCOM data packet format", OxTS; the scaling constants are those of OxTS's
reference C decoder ``NComRxC.c`` in ``OxfordTechnicalSolutions/NCOMdecoder``). Little-endian,
72 bytes, three checksummed batches:

======  ======  ===========================================================  ===============
bytes   type    field                                                        unit
======  ======  ===========================================================  ===============
0       u8      sync, 0xE7
1-2     u16     time, ms into the current GPS minute (0-59999)               1 ms
3-11    3×i24   acceleration x, y, z (vehicle frame: x fwd, y right, z down)  1e-4 m/s²
12-20   3×i24   angular rate x, y, z (same frame)                            1e-5 rad/s
21      u8      navigation status (4 = locked; 11 = structure B, skipped)
22      u8      checksum 1 = sum(bytes 1-21) mod 256
23-30   f64     latitude                                                     rad
31-38   f64     longitude                                                    rad
39-42   f32     altitude                                                     m
43-51   3×i24   velocity north, east, down                                   1e-4 m/s
52-60   3×i24   heading (from north, clockwise), pitch (nose up), roll       1e-6 rad
61      u8      checksum 2 = sum(bytes 1-60) mod 256
62      u8      status channel number
63-70   8×u8    status channel data
71      u8      checksum 3 = sum(bytes 1-70) mod 256
======  ======  ===========================================================  ===============

A 24-bit value of -8388608 (0x800000) marks "invalid" and decodes to NaN.

Status channels implemented (others are skipped): 0 = GPS minutes since 1980-01-06 (i32),
satellites, position/velocity/orientation modes; 3 = position accuracy N, E, D (u16, 1 mm)
+ age (u8, valid when < 150); 4 = velocity accuracy N, E, D (u16, 1 mm/s) + age;
5 = orientation accuracy heading, pitch, roll (u16, 1e-5 rad) + age.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

PACKET_LENGTH = 72
SYNC = 0xE7
ACC_SCALE = 1e-4
RATE_SCALE = 1e-5
VEL_SCALE = 1e-4
ANG_SCALE = 1e-6
POS_ACC_SCALE = 1e-3
VEL_ACC_SCALE = 1e-3
ANG_ACC_SCALE = 1e-5
INVALID_I24 = -8388608
MAX_I24 = 8388607
ACCURACY_AGE_LIMIT = 150
NAV_LOCKED = 4
STRUCTURE_A_STATUS = frozenset({0, 1, 2, 3, 4, 5, 6, 7, 10, 20, 21, 22})
#: Seconds from the UNIX epoch to the GPS epoch (1980-01-06 00:00:00 UTC).
GPS_EPOCH_UNIX_S = 315964800
#: GPS - UTC leap seconds, valid since 2017-01-01.
GPS_LEAP_S = 18
#: Status channels written in turn by :func:`encode_packets` (channel 0 every other packet).
STATUS_CYCLE = (0, 3, 0, 4, 0, 5)

_I24 = ((3, "acc_x"), (6, "acc_y"), (9, "acc_z"), (12, "rate_x"), (15, "rate_y"),
        (18, "rate_z"), (43, "vel_n"), (46, "vel_e"), (49, "vel_d"), (52, "heading"),
        (55, "pitch"), (58, "roll"))
_SCALE = {"acc": ACC_SCALE, "rat": RATE_SCALE, "vel": VEL_SCALE, "hea": ANG_SCALE,
          "pit": ANG_SCALE, "rol": ANG_SCALE}


def unix_to_gps_s(t_unix_s: ArrayLike) -> NDArray[np.float64]:
    """UNIX seconds (UTC) to GPS seconds since the GPS epoch."""
    return np.asarray(t_unix_s, dtype=float) - GPS_EPOCH_UNIX_S + GPS_LEAP_S


def gps_to_unix_s(t_gps_s: ArrayLike) -> NDArray[np.float64]:
    """GPS seconds since the GPS epoch to UNIX seconds (UTC)."""
    return np.asarray(t_gps_s, dtype=float) + GPS_EPOCH_UNIX_S - GPS_LEAP_S


def _put_i24(out: NDArray[np.uint8], offset: int, values: NDArray[np.float64], scale: float):
    raw = np.round(values / scale)
    bad = ~np.isfinite(raw)
    raw = np.clip(np.where(bad, 0.0, raw), -MAX_I24, MAX_I24).astype(np.int64)
    raw[bad] = INVALID_I24
    u = raw & 0xFFFFFF
    out[:, offset] = u & 0xFF
    out[:, offset + 1] = (u >> 8) & 0xFF
    out[:, offset + 2] = (u >> 16) & 0xFF


def _get_i24(p: NDArray[np.uint8], offset: int) -> NDArray[np.int64]:
    u = (p[:, offset].astype(np.int64) | (p[:, offset + 1].astype(np.int64) << 8)
         | (p[:, offset + 2].astype(np.int64) << 16))
    return np.where(u >= 0x800000, u - 0x1000000, u)


def _put_u16(out, offset, raw):
    raw = np.asarray(raw, dtype=np.int64)
    out[:, offset] = raw & 0xFF
    out[:, offset + 1] = (raw >> 8) & 0xFF


def _checksums(p: NDArray[np.uint8]) -> None:
    s = np.cumsum(p[:, 1:71].astype(np.int64), axis=1)  # s[:, k] = sum(bytes 1..k+1)
    p[:, 22] = s[:, 20] & 0xFF
    s = np.cumsum(p[:, 1:71].astype(np.int64), axis=1)
    p[:, 61] = s[:, 59] & 0xFF
    s = np.cumsum(p[:, 1:71].astype(np.int64), axis=1)
    p[:, 71] = s[:, 69] & 0xFF


def _col(values: ArrayLike | None, n: int, default: float = np.nan) -> NDArray[np.float64]:
    if values is None:
        return np.full(n, default)
    return np.broadcast_to(np.asarray(values, dtype=float), (n,)).astype(float)


def _vec3(values: ArrayLike | None, n: int, default: float = np.nan) -> NDArray[np.float64]:
    if values is None:
        return np.full((n, 3), default)
    return np.broadcast_to(np.asarray(values, dtype=float), (n, 3)).astype(float)


def encode_packets(
    gps_time_s: ArrayLike,
    *,
    accel_mps2: ArrayLike,
    rate_radps: ArrayLike,
    lat_rad: ArrayLike,
    lon_rad: ArrayLike,
    alt_m: ArrayLike,
    vel_ned_mps: ArrayLike,
    hpr_rad: ArrayLike,
    nav_status: ArrayLike = NAV_LOCKED,
    pos_acc_ned_m: ArrayLike | None = None,
    vel_acc_ned_mps: ArrayLike | None = None,
    hpr_acc_rad: ArrayLike | None = None,
    num_sats: int = 14,
    position_mode: int = 16,
    velocity_mode: int = 16,
    orientation_mode: int = 16,
) -> NDArray[np.uint8]:
    """Encode N samples (NCOM's own frames: body FRD, NED velocity, heading from north) into an
    ``(N, 72)`` uint8 array of structure-A packets with valid checksums. NaN -> invalid marker.
    Vector arguments are ``(N, 3)``; ``hpr_rad`` is heading, pitch, roll."""
    t = np.asarray(gps_time_s, dtype=float)
    n = t.size
    p = np.zeros((n, PACKET_LENGTH), dtype=np.uint8)
    p[:, 0] = SYNC
    t_ms = np.round(t * 1000.0).astype(np.int64)
    minutes = t_ms // 60000
    _put_u16(p, 1, t_ms - minutes * 60000)
    acc, rate = _vec3(accel_mps2, n), _vec3(rate_radps, n)
    vel, hpr = _vec3(vel_ned_mps, n), _vec3(hpr_rad, n)
    for k in range(3):
        _put_i24(p, 3 + 3 * k, acc[:, k], ACC_SCALE)
        _put_i24(p, 12 + 3 * k, rate[:, k], RATE_SCALE)
        _put_i24(p, 43 + 3 * k, vel[:, k], VEL_SCALE)
        _put_i24(p, 52 + 3 * k, hpr[:, k], ANG_SCALE)
    p[:, 21] = np.broadcast_to(np.asarray(nav_status, dtype=np.int64), (n,)).astype(np.uint8)
    p[:, 23:31] = np.ascontiguousarray(_col(lat_rad, n).astype("<f8")).view(np.uint8).reshape(n, 8)
    p[:, 31:39] = np.ascontiguousarray(_col(lon_rad, n).astype("<f8")).view(np.uint8).reshape(n, 8)
    p[:, 39:43] = np.ascontiguousarray(_col(alt_m, n).astype("<f4")).view(np.uint8).reshape(n, 4)
    chan = np.asarray(STATUS_CYCLE)[np.arange(n) % len(STATUS_CYCLE)]
    p[:, 62] = chan
    # channel 0: GPS minutes, satellites, modes
    i0 = np.nonzero(chan == 0)[0]
    p[i0, 63:67] = minutes[i0].astype("<i4").view(np.uint8).reshape(-1, 4)
    p[i0, 67] = num_sats
    p[i0, 68] = position_mode
    p[i0, 69] = velocity_mode
    p[i0, 70] = orientation_mode
    for ch, acc_values, scale in ((3, pos_acc_ned_m, POS_ACC_SCALE),
                                  (4, vel_acc_ned_mps, VEL_ACC_SCALE),
                                  (5, hpr_acc_rad, ANG_ACC_SCALE)):
        idx = np.nonzero(chan == ch)[0]
        a = _vec3(acc_values, n)[idx]
        valid = np.all(np.isfinite(a), axis=1)
        raw = np.clip(np.round(np.where(np.isfinite(a), a, 0.0) / scale), 0, 65535).astype(int)
        sub = np.zeros((idx.size, PACKET_LENGTH), dtype=np.uint8)
        for k in range(3):
            _put_u16(sub, 63 + 2 * k, raw[:, k])
        sub[:, 69] = np.where(valid, 0, 255)
        p[idx, 63:71] = sub[:, 63:71]
    _checksums(p)
    return p


@dataclass
class NcomStats:
    """What the decoder met: accepted packets, bytes it skipped, packets it rejected."""

    bytes_total: int = 0
    packets: int = 0
    garbage_bytes: int = 0
    bad_checksum: int = 0
    structure_b: int = 0
    invalid_fields: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        return {"bytes_total": self.bytes_total, "packets": self.packets,
                "garbage_bytes": self.garbage_bytes, "bad_checksum": self.bad_checksum,
                "structure_b": self.structure_b, "invalid_fields": dict(self.invalid_fields)}


def find_packets(buf: bytes | bytearray | memoryview | NDArray[np.uint8]
                 ) -> tuple[NDArray[np.uint8], NcomStats]:
    """Locate valid structure-A packets in a byte stream, resynchronising on the sync byte.

    A candidate is a 0xE7 byte followed by 71 bytes whose three checksums hold; the scan moves
    one byte past a failed candidate and 72 bytes past an accepted one, so garbage between
    packets and corrupted packets cost only themselves. Returns ``(packets (N, 72), stats)``.
    """
    a = np.frombuffer(bytes(buf), dtype=np.uint8) if not isinstance(buf, np.ndarray) else buf
    stats = NcomStats(bytes_total=int(a.size))
    cand = np.nonzero(a == SYNC)[0]
    cand = cand[cand + PACKET_LENGTH <= a.size]
    if cand.size == 0:
        stats.garbage_bytes = int(a.size)
        return np.zeros((0, PACKET_LENGTH), dtype=np.uint8), stats
    cs = np.concatenate([[0], np.cumsum(a, dtype=np.int64)])  # cs[k] = sum(a[:k])

    def ok(offset_ck: int) -> NDArray[np.bool_]:
        return ((cs[cand + offset_ck] - cs[cand + 1]) & 0xFF) == a[cand + offset_ck]

    good = ok(22) & ok(61) & ok(71)
    valid = cand[good]
    # greedy, in order: an accepted packet hides candidates inside it
    if valid.size and np.all(np.diff(valid) >= PACKET_LENGTH):
        accepted = valid
    else:
        keep = []
        nxt = -1
        for pos in valid.tolist():
            if pos >= nxt:
                keep.append(pos)
                nxt = pos + PACKET_LENGTH
        accepted = np.asarray(keep, dtype=np.int64)
    # sync candidates that failed their checksums and are not inside an accepted packet
    inside = np.zeros(a.size + 1, dtype=np.int64)
    np.add.at(inside, accepted, 1)
    np.add.at(inside, accepted + PACKET_LENGTH, -1)
    covered = np.cumsum(inside)[:-1] > 0
    stats.bad_checksum = int(np.count_nonzero(~good & ~covered[cand]))
    packets = a[accepted[:, None] + np.arange(PACKET_LENGTH)[None, :]]
    nav = packets[:, 21]
    is_b = ~np.isin(nav, list(STRUCTURE_A_STATUS))
    stats.structure_b = int(np.count_nonzero(is_b))
    packets = packets[~is_b]
    stats.packets = int(packets.shape[0])
    stats.garbage_bytes = int(a.size - PACKET_LENGTH * accepted.size)
    return packets, stats


def _ffill(values: NDArray[np.float64], have: NDArray[np.bool_]) -> NDArray[np.float64]:
    idx = np.where(have, np.arange(have.size), -1)
    idx = np.maximum.accumulate(idx)
    out = np.where(idx >= 0, values[np.maximum(idx, 0)], np.nan)
    return out


def decode_packets(packets: NDArray[np.uint8], stats: NcomStats | None = None
                   ) -> dict[str, NDArray[np.float64]]:
    """Decode an ``(N, 72)`` array of valid packets to SI columns in NCOM's frames.

    Columns: ``gps_time_s`` (GPS seconds since 1980-01-06; minutes from status channel 0,
    counted forward/backward across minute wraps of the ms field; NaN when no channel 0 packet
    was seen), ``ms_in_minute``, ``nav_status``, ``acc_x/y/z``, ``rate_x/y/z``, ``lat_rad``,
    ``lon_rad``, ``alt_m``, ``vel_n/e/d``, ``heading``, ``pitch``, ``roll``, status-channel
    values held from the packet that carried them: ``num_sats``, ``pos_acc_n/e/d``,
    ``vel_acc_n/e/d``, ``heading_acc``, ``pitch_acc``, ``roll_acc`` (NaN when old or absent).
    """
    p = np.asarray(packets, dtype=np.uint8).reshape(-1, PACKET_LENGTH)
    n = p.shape[0]
    out: dict[str, NDArray[np.float64]] = {}
    ms = (p[:, 1].astype(np.int64) | (p[:, 2].astype(np.int64) << 8))
    out["ms_in_minute"] = ms.astype(float)
    out["nav_status"] = p[:, 21].astype(float)
    for offset, name in _I24:
        raw = _get_i24(p, offset)
        bad = raw == INVALID_I24
        if stats is not None and bad.any():
            stats.invalid_fields[name] = stats.invalid_fields.get(name, 0) + int(bad.sum())
        out[name] = np.where(bad, np.nan, raw * _SCALE[name[:3]])
    out["lat_rad"] = np.ascontiguousarray(p[:, 23:31]).view("<f8").ravel().astype(float)
    out["lon_rad"] = np.ascontiguousarray(p[:, 31:39]).view("<f8").ravel().astype(float)
    out["alt_m"] = np.ascontiguousarray(p[:, 39:43]).view("<f4").ravel().astype(float)
    chan = p[:, 62]
    # time: ms wraps -> minute counter; absolute minutes from channel 0
    wraps = np.concatenate([[0], np.cumsum(np.diff(ms) < -30000)])
    is0 = chan == 0
    if is0.any():
        minutes0 = np.ascontiguousarray(p[is0, 63:67]).view("<i4").ravel().astype(np.int64)
        offset = np.median(minutes0 - wraps[is0])
        out["gps_time_s"] = (offset + wraps) * 60.0 + ms * 1e-3
    else:
        out["gps_time_s"] = np.full(n, np.nan)
    out["num_sats"] = _ffill(p[:, 67].astype(float), is0)
    for ch, names, scale in ((3, ("pos_acc_n", "pos_acc_e", "pos_acc_d"), POS_ACC_SCALE),
                             (4, ("vel_acc_n", "vel_acc_e", "vel_acc_d"), VEL_ACC_SCALE),
                             (5, ("heading_acc", "pitch_acc", "roll_acc"), ANG_ACC_SCALE)):
        have = chan == ch
        fresh = have & (p[:, 69] < ACCURACY_AGE_LIMIT)
        for k, name in enumerate(names):
            raw = (p[:, 63 + 2 * k].astype(float) + 256.0 * p[:, 64 + 2 * k]) * scale
            raw = np.where(fresh, raw, np.nan)
            out[name] = _ffill(raw, have)
    return out


def decode_stream(buf: bytes | bytearray | memoryview) -> tuple[dict[str, NDArray], NcomStats]:
    """:func:`find_packets` then :func:`decode_packets`."""
    packets, stats = find_packets(buf)
    return decode_packets(packets, stats), stats
