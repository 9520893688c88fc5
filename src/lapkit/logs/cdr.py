"""Column extraction for the fixed-layout ROS messages lapkit reads.

Two paths give the same columns (flat field paths such as ``"angular_velocity.z"``):

* :func:`batch_columns` -- when every message of a channel has the same serialized size (and
  the same string lengths, checked), the raw bytes are stacked and viewed as one numpy
  structured array whose field offsets follow ROS 2 CDR (little-endian, alignment relative to
  the end of the 4-byte encapsulation header) or ROS 1 serialization (packed, ``Header.seq``).
  Decoding 100 000 messages is then a few array views, not 100 000 Python objects.
* :func:`object_columns` -- from messages already deserialized (by ``mcap_ros2``'s decoder or
  rosbags), attribute by attribute. Used for anything the batch path refuses; tests check that
  both agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lapkit.logs import msgdefs as md

_HEADER = [("header.stamp.sec", "i4"), ("header.stamp.nanosec", "u4"), ("header.frame_id", "str")]
_VEC3 = ("x", "y", "z")
_QUAT = ("x", "y", "z", "w")


def _v(prefix: str, names: Sequence[str]) -> list[tuple[str, str]]:
    return [(f"{prefix}.{n}", "f8") for n in names]


#: Field list of each supported type (flat attribute path, kind). Kinds: numpy codes,
#: ``"str"``, or ``"<code>[n]"`` for a fixed array.
SPECS: dict[str, list[tuple[str, str]]] = {
    md.IMU: _HEADER
    + _v("orientation", _QUAT)
    + [("orientation_covariance", "f8[9]")]
    + _v("angular_velocity", _VEC3)
    + [("angular_velocity_covariance", "f8[9]")]
    + _v("linear_acceleration", _VEC3)
    + [("linear_acceleration_covariance", "f8[9]")],
    md.NAVSATFIX: [
        *_HEADER,
        ("status.status", "i1"),
        ("status.service", "u2"),
        ("latitude", "f8"),
        ("longitude", "f8"),
        ("altitude", "f8"),
        ("position_covariance", "f8[9]"),
        ("position_covariance_type", "u1"),
    ],
    md.TWIST_STAMPED: _HEADER + _v("twist.linear", _VEC3) + _v("twist.angular", _VEC3),
    md.ODOMETRY: [
        *_HEADER,
        ("child_frame_id", "str"),
        *_v("pose.pose.position", _VEC3),
        *_v("pose.pose.orientation", _QUAT),
        ("pose.covariance", "f8[36]"),
        *_v("twist.twist.linear", _VEC3),
        *_v("twist.twist.angular", _VEC3),
        ("twist.covariance", "f8[36]"),
    ],
    md.NCOM: [*_HEADER, ("raw_packet", "u1[72]")],
    md.CAN_FRAME: [
        *_HEADER,
        ("id", "u4"),
        ("is_rtr", "u1"),
        ("is_extended", "u1"),
        ("is_error", "u1"),
        ("dlc", "u1"),
        ("data", "u1[8]"),
    ],
}


def _kind(kind: str) -> tuple[str, int]:
    if kind.endswith("]"):
        code, n = kind[:-1].split("[")
        return code, int(n)
    return kind, 1


def _spec(typename: str, ros1: bool) -> list[tuple[str, str]]:
    spec = SPECS[typename]
    if ros1:  # Header: seq, secs, nsecs, frame_id
        spec = [
            ("header.seq", "u4"),
            ("header.stamp.sec", "u4"),
            ("header.stamp.nanosec", "u4"),
            *spec[2:],
        ]
    return spec


def _layout(
    typename: str, ros1: bool, length_word, total: int | None = None
) -> tuple[np.dtype, list[tuple[int, int]], int]:
    """Structured dtype of a message; ``length_word(pos, k)`` gives the k-th string's length
    word at byte ``pos``. Returns (dtype, [(offset, length word)], serialized size)."""
    base = 0 if ros1 else 4
    pos = base
    names, formats, offsets, checks = [], [], [], []
    for name, kind in _spec(typename, ros1):
        if kind == "str":
            if not ros1:
                pos = base + -(-(pos - base) // 4) * 4
            length = length_word(pos, len(checks))
            checks.append((pos, length))
            pos += 4 + length
            continue
        code, n = _kind(kind)
        size = np.dtype(code).itemsize
        if not ros1:
            pos = base + -(-(pos - base) // size) * size
        names.append(name)
        formats.append(np.dtype("<" + code) if n == 1 else (np.dtype("<" + code), (n,)))
        offsets.append(pos)
        pos += size * n
    if total is not None and pos != total:
        raise ValueError("message size does not match its layout")
    dt = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": pos})
    return dt, checks, pos


def encode_columns(
    typename: str,
    n: int,
    columns: dict[str, Any],
    *,
    strings: Sequence[str] = ("",),
    ros1: bool = False,
) -> list[bytes]:
    """Serialize ``n`` messages (ROS 2 CDR little-endian, or ROS 1) from columns (flat field
    paths; missing fields are zero); ``strings`` are the message's string fields in order."""
    enc = [s.encode() for s in strings]
    words = [len(b) + (0 if ros1 else 1) for b in enc]
    dt, checks, size = _layout(typename, ros1, lambda pos, k: words[k])
    proto = bytearray(size)
    if not ros1:
        proto[:4] = b"\x00\x01\x00\x00"
    for (pos, word), b in zip(checks, enc, strict=True):
        proto[pos : pos + 4] = word.to_bytes(4, "little")
        proto[pos + 4 : pos + 4 + len(b)] = b
    buf = np.tile(np.frombuffer(bytes(proto), np.uint8), (n, 1))
    arr = buf.view(dt).ravel()
    for name, values in columns.items():
        arr[name] = values
    if ros1:
        arr["header.seq"] = np.arange(n)
    raw = buf.tobytes()
    return [raw[i * size : (i + 1) * size] for i in range(n)]


def batch_columns(
    typename: str, raws: Sequence[bytes], *, ros1: bool = False
) -> dict[str, NDArray[Any]] | None:
    """Columns of equally sized messages by one numpy view, or ``None`` if not applicable."""
    if typename not in SPECS or not raws:
        return None
    n0 = len(raws[0])
    if any(len(r) != n0 for r in raws):
        return None
    if not ros1 and raws[0][:2] != b"\x00\x01":  # CDR little-endian only
        return None
    first = raws[0]
    try:
        dt, checks, _ = _layout(
            typename, ros1, lambda pos, k: int.from_bytes(first[pos : pos + 4], "little"), total=n0
        )
    except ValueError:
        return None
    buf = np.frombuffer(b"".join(raws), dtype=np.uint8).reshape(len(raws), n0)
    for offset, value in checks:
        word = buf[:, offset : offset + 4].copy().view("<u4").ravel()
        if np.any(word != value):
            return None
    arr = buf.view(dt).ravel() if dt.itemsize == n0 else None
    if arr is None:
        return None
    return {name: np.array(arr[name]) for name in dt.names if name != "header.seq"}


def _get(obj: Any, path: str) -> Any:
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def object_columns(typename: str, msgs: Sequence[Any]) -> dict[str, NDArray[Any]]:
    """Columns from deserialized message objects (mcap_ros2 or rosbags)."""
    out: dict[str, NDArray[Any]] = {}
    for name, kind in SPECS[typename]:
        if kind == "str":
            continue
        code, n = _kind(kind)
        if name == "header.stamp.nanosec":
            vals = [_nanosec(m) for m in msgs]
        else:
            vals = [_get(m, name) for m in msgs]
        if n == 1:
            out[name] = np.asarray(vals, dtype=code)
        else:
            out[name] = np.asarray(
                [
                    np.frombuffer(bytes(v), np.uint8) if code == "u1" else np.asarray(v, float)
                    for v in vals
                ],
                dtype=code,
            ).reshape(len(msgs), n)
    return out


def _nanosec(m: Any) -> int:
    stamp = m.header.stamp
    return stamp.nanosec if hasattr(stamp, "nanosec") else stamp.nsec
