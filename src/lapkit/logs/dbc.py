"""DBC handling: lapkit's test-car DBC, the shipped opendbc Toyota DBCs, and a batch decoder.

DBCs are parsed by cantools (any DBC loads with ``strict=False``, which the stock Toyota files
need: they overlap signals). Decoding thousands of frames one ``decode_message`` call at a time
dominates ingest time, so :class:`BatchDecoder` takes cantools' own signal descriptions (start
bit, length, byte order, sign, scale, offset) and extracts every signal of every frame of one id
with numpy bit operations. Messages it cannot batch (multiplexed, float signals, longer than 8
bytes) go through ``cantools`` frame by frame. Tests check it against ``decode_message``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path

import cantools
import numpy as np
from numpy.typing import NDArray

from lapkit.logs.errors import LogError

#: The shipped DBC files (in ``lapkit/data/dbc``), by short name.
SHIPPED = {
    "lapkit_lc500": "lapkit_lc500.dbc",
    "toyota_nodsu_pt": "toyota_nodsu_pt_generated.dbc",
    "toyota_tss2_adas": "toyota_tss2_adas.dbc",
}


def shipped_dbc_path(name: str = "lapkit_lc500") -> Path:
    """Path of a shipped DBC by short name (see :data:`SHIPPED`)."""
    try:
        return Path(str(files("lapkit") / "data" / "dbc" / SHIPPED[name]))
    except KeyError:
        raise LogError(f"unknown shipped DBC {name!r}; known: {', '.join(SHIPPED)}") from None


def load_dbc(path: str | Path | None = None):
    """Load a DBC with cantools (``strict=False``); ``None`` = lapkit's test-car DBC."""
    p = shipped_dbc_path() if path is None else Path(path)
    if not p.exists() and str(path) in SHIPPED:
        p = shipped_dbc_path(str(path))
    if not p.exists():
        raise LogError("DBC file not found", source=p)
    try:
        return cantools.database.load_file(str(p), strict=False)
    except Exception as err:  # cantools raises several parser error types
        raise LogError(f"cannot parse DBC: {err}", source=p) from err


def _batchable(msg) -> bool:
    return (not msg.is_multiplexed() and msg.length <= 8
            and all(not s.is_float for s in msg.signals))


def _le_u64(data: NDArray[np.uint8]) -> NDArray[np.uint64]:
    d = np.zeros((data.shape[0], 8), dtype=np.uint8)
    d[:, : data.shape[1]] = data[:, :8]
    return d.view("<u8").ravel()


def _be_u64(data: NDArray[np.uint8]) -> NDArray[np.uint64]:
    d = np.zeros((data.shape[0], 8), dtype=np.uint8)
    d[:, : data.shape[1]] = data[:, :8]
    return d.view(">u8").ravel().astype(np.uint64)


def extract_signal(sig, le: NDArray[np.uint64], be: NDArray[np.uint64]) -> NDArray[np.float64]:
    """Physical value of a cantools signal for every frame (``le``/``be``: 8 data bytes read
    as little/big-endian uint64)."""
    length = sig.length
    mask = np.uint64((1 << length) - 1) if length < 64 else np.uint64(0xFFFFFFFFFFFFFFFF)
    if sig.byte_order == "little_endian":
        raw = (le >> np.uint64(sig.start)) & mask
    else:
        # Motorola: start = MSB in DBC sawtooth numbering; linear index from byte 0's MSB
        msb = (sig.start // 8) * 8 + (7 - sig.start % 8)
        lsb = msb + length - 1
        raw = (be >> np.uint64(63 - lsb)) & mask
    vals = raw.astype(np.int64) if length < 64 else raw.view(np.int64)
    if sig.is_signed and length < 64:
        vals = np.where(vals >= (1 << (length - 1)), vals - (1 << length), vals)
    return vals * float(sig.scale) + float(sig.offset)


@dataclass
class CanDecodeStats:
    """Counts of what :meth:`BatchDecoder.decode` met."""

    frames: int = 0
    decoded: int = 0
    unknown_ids: dict[int, int] = field(default_factory=dict)
    short_frames: dict[int, int] = field(default_factory=dict)
    error_frames: int = 0
    remote_frames: dict[int, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        return {"frames": self.frames, "decoded": self.decoded,
                "unknown_ids": {hex(k): v for k, v in sorted(self.unknown_ids.items())},
                "short_frames": {hex(k): v for k, v in sorted(self.short_frames.items())},
                "error_frames": self.error_frames,
                "remote_frames": {hex(k): v for k, v in sorted(self.remote_frames.items())}}


class BatchDecoder:
    """Decode many CAN frames at once against one cantools database."""

    def __init__(self, db) -> None:
        self.db = db
        self._by_id = {(m.frame_id, bool(m.is_extended_frame)): m for m in db.messages}
        self._by_num = {m.frame_id: m for m in db.messages}

    def message(self, frame_id: int, extended: bool | None = None):
        if extended is not None and (frame_id, extended) in self._by_id:
            return self._by_id[(frame_id, extended)]
        return self._by_num.get(frame_id)

    def decode(
        self,
        t_s: NDArray[np.float64],
        frame_id: NDArray[np.int64],
        dlc: NDArray[np.int64],
        data: NDArray[np.uint8],
        *,
        is_error: NDArray[np.bool_] | None = None,
        is_remote: NDArray[np.bool_] | None = None,
        is_extended: NDArray[np.bool_] | None = None,
    ) -> tuple[dict[str, dict[str, NDArray[np.float64]]], CanDecodeStats]:
        """Frames (time, id, dlc, data (N, 8)) -> ``{message name: {"t_s": .., signal: ..}}``.

        Error and remote frames are counted and skipped, as are unknown ids and frames shorter
        than their DBC length. With ``is_extended``, a frame matches a DBC message only if
        both use the same id format (11-bit standard / 29-bit extended).
        """
        stats = CanDecodeStats(frames=int(t_s.size))
        frame_id = np.asarray(frame_id, dtype=np.int64)
        dlc = np.asarray(dlc, dtype=np.int64)
        data = np.asarray(data, dtype=np.uint8).reshape(-1, 8)
        keep = np.ones(t_s.size, dtype=bool)
        if is_error is not None:
            err = np.asarray(is_error, dtype=bool)
            stats.error_frames = int(err.sum())
            keep &= ~err
        if is_remote is not None:
            rtr = np.asarray(is_remote, dtype=bool) & keep
            ids_r, counts_r = np.unique(frame_id[rtr], return_counts=True)
            stats.remote_frames = dict(zip(ids_r.tolist(), counts_r.tolist(), strict=True))
            keep &= ~rtr
        ext = (np.zeros(t_s.size, bool) if is_extended is None
               else np.asarray(is_extended, dtype=bool))
        out: dict[str, dict[str, NDArray[np.float64]]] = {}
        keys, inverse = np.unique(frame_id | (ext.astype(np.int64) << 32), return_inverse=True)
        for k, key in enumerate(keys.tolist()):
            sel = (inverse == k) & keep
            if not sel.any():
                continue
            fid, fext = key & 0xFFFFFFFF, bool(key >> 32)
            msg = (self._by_num.get(fid) if is_extended is None
                   else self._by_id.get((fid, fext)))
            if msg is None:
                stats.unknown_ids[fid] = stats.unknown_ids.get(fid, 0) + int(sel.sum())
                continue
            short = sel & (dlc < msg.length)
            if short.any():
                stats.short_frames[fid] = int(short.sum())
                sel &= ~short
            idx = np.nonzero(sel)[0]
            if idx.size == 0:
                continue
            cols: dict[str, NDArray[np.float64]] = {"t_s": np.asarray(t_s, float)[idx]}
            d = data[idx]
            if _batchable(msg):
                le, be = _le_u64(d), _be_u64(d)
                for sig in msg.signals:
                    cols[sig.name] = extract_signal(sig, le, be)
            else:
                rows = [msg.decode(bytes(row[: msg.length]), decode_choices=False,
                                   scaling=True) for row in d]
                for sig in msg.signals:
                    cols[sig.name] = np.array([r.get(sig.name, np.nan) for r in rows], float)
            stats.decoded += int(idx.size)
            out[msg.name] = cols
        return out, stats
