"""Log readers: one per format, chosen by suffix or content, all producing a :class:`RawLog`.

=================  ==========================================================================
format             reader
=================  ==========================================================================
``.mcap``          ``mcap`` stream reader (record by record, so a truncated or corrupt file
                   yields what precedes the damage); CDR via :mod:`lapkit.logs.cdr`'s batch
                   path, else ``mcap_ros2``'s decoder; JSON channels (older lapkit
                   files' ``/lapkit/*`` topics) via ``json``
``.bag``, folder   rosbags ``AnyReader`` (ROS 1 bag, ROS 2 bag with sqlite3 or mcap storage)
``.ncom``          :mod:`lapkit.logs.ncom` (resynchronising)
``.log/.asc/.blf`` python-can log readers (candump, Vector ASC, Vector BLF)
=================  ==========================================================================

A :class:`RawLog` keeps, per topic, the decoded columns of the message types lapkit knows
(:data:`lapkit.logs.cdr.SPECS`), JSON rows for ``std_msgs/String`` topics (each message one JSON
row, as lapkit writes ``/lapkit/controller`` and ``/lapkit/truth``) and for MCAP JSON channels
(older lapkit files; type ``json``), and counts for everything else. Raw NCOM files appear as
topic ``ncom`` and CAN log files as ``can``.
"""

from __future__ import annotations

import contextlib
import gzip
import hashlib
import heapq
import io
import json
import logging
import os
import re
import shutil
import tempfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lapkit.logs import cdr
from lapkit.logs import msgdefs as md
from lapkit.logs.errors import LogError

Progress = Callable[[int, int], None]  # (bytes done, bytes total)
MCAP_MAGIC = b"\x89MCAP0\r\n"
ROS1_MAGIC = b"#ROSBAG V2.0"


@dataclass
class TopicData:
    """One topic of one log: type, message count, receive/log times, decoded columns."""

    name: str
    msgtype: str
    log_time_ns: NDArray[np.int64]
    columns: dict[str, NDArray[Any]] = field(default_factory=dict)
    json_rows: list[dict[str, Any]] | None = None
    decoded: bool = False

    @property
    def count(self) -> int:
        return int(self.log_time_ns.size)


@dataclass
class RawLog:
    """Everything read from one log file or folder."""

    path: Path
    format: str
    size_bytes: int
    sha256: str
    topics: dict[str, TopicData] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    lost: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())


def _hash(path: Path) -> tuple[int, str]:
    h = hashlib.sha256()
    size = 0
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for p in files:
        with open(p, "rb") as f:
            while chunk := f.read(1 << 22):
                h.update(chunk)
                size += len(chunk)
    return size, h.hexdigest()


def _decode_cdr_topic(topic: TopicData, raws: list[bytes], decode_one, *, ros1: bool) -> None:
    if topic.msgtype in (md.STRING,):
        rows = []
        for r in raws:
            try:
                rows.append(json.loads(decode_one(r).data))
            except (ValueError, AttributeError):
                rows.append({})
        topic.json_rows = rows
        topic.decoded = True
        return
    if topic.msgtype not in cdr.SPECS:
        return
    cols = cdr.batch_columns(topic.msgtype, raws, ros1=ros1)
    if cols is None:
        cols = cdr.object_columns(topic.msgtype, [decode_one(r) for r in raws])
    topic.columns = cols
    topic.decoded = True


# ----------------------------------------------------------------------------- MCAP
def read_mcap(path: Path, progress: Progress | None = None) -> RawLog:
    """Read an MCAP file record by record; damage ends the read with a counted loss."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    size, digest = _hash(path)
    log = RawLog(path, "mcap", size, digest)
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    times: dict[int, list[int]] = {}
    datas: dict[int, list[bytes]] = {}
    with open(path, "rb") as f:
        if f.read(8) != MCAP_MAGIC:
            raise LogError("not an MCAP file (bad magic)", source=path)
        f.seek(0)
        reader = StreamReader(f, validate_crcs=True)
        n = 0
        good_pos = 0
        try:
            for rec in reader.records:
                if isinstance(rec, Message):
                    good_pos = f.tell()  # end of the chunk (or record) holding it
                    if rec.channel_id not in times:
                        times[rec.channel_id] = []
                        datas[rec.channel_id] = []
                    times[rec.channel_id].append(rec.log_time)
                    datas[rec.channel_id].append(rec.data)
                    n += 1
                    if progress is not None and not n % 20000:
                        progress(f.tell(), size)
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
        except Exception as err:  # mcap raises many types on damage (EOF, CRC, zstd)
            pos = good_pos
            log.lost = {"stopped_at_byte": pos, "file_bytes": size,
                        "unread_fraction": round(1 - pos / max(size, 1), 4),
                        "reason": f"{type(err).__name__}: {err}"}
            log.warnings.append(
                f"{path}: truncated or corrupt MCAP ({_one_line(err)}); kept {n} messages "
                f"read before the damage; {size - pos} bytes "
                f"({100 * (1 - pos / max(size, 1)):.1f} % of the "
                "file (the damaged chunk and everything after it) lost")
            if n == 0:
                raise LogError("truncated or corrupt MCAP, no message readable "
                               f"({_one_line(err)})",
                               source=path) from err
    if progress is not None:
        progress(size, size)
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    for cid, ch in channels.items():
        if cid not in times:
            continue
        schema = schemas.get(ch.schema_id)
        msgtype = schema.name if schema is not None and ch.message_encoding == "cdr" else (
            ch.message_encoding)
        stamps = np.asarray(times[cid], dtype=np.uint64)  # MCAP log times are uint64 ns
        raws = datas[cid]
        late = stamps > np.uint64(MAX_STAMP_S * 1e9)
        if late.any():  # beyond int64 ns (year 2262): damage
            log.stats.setdefault("messages_bad_time", {})[ch.topic] = int(late.sum())
            log.warnings.append(f"{path}: topic {ch.topic}: {int(late.sum())} messages with "
                                "impossible log times (beyond year 2262) skipped")
            raws = [r for r, bad in zip(raws, late.tolist(), strict=True) if not bad]
            stamps = stamps[~late]
        topic = TopicData(ch.topic, msgtype, stamps.astype(np.int64))
        log.topics[ch.topic] = topic
        try:
            if ch.message_encoding == "json":
                topic.msgtype = "json"
                topic.json_rows = [json.loads(r) for r in raws]
                topic.decoded = True
            elif ch.message_encoding == "cdr" and schema is not None:
                # every schema parsed, so that one mcap_ros2 cannot read is reported (a
                # rosbag2 service-event channel) even when lapkit would not decode its type
                try:
                    with contextlib.redirect_stderr(io.StringIO()):  # its parser prints
                        decoder = factory.decoder_for("cdr", schema)
                except Exception as err:
                    what = ("a service's schema, " if "/srv/" in schema.name else "")
                    _undecodable(log, topic, err, f"{what}not parsed by mcap_ros2")
                    continue
                _decode_cdr_topic(topic, raws, decoder, ros1=False)
        except Exception as err:  # mcap_ros2 / json raise many types on bad data
            _undecodable(log, topic, err, "messages not decodable")
    return log


def _undecodable(log: RawLog, topic: TopicData, err: Exception, what: str) -> None:
    """Keep ``topic``'s count and times, drop what was decoded, warn naming the channel."""
    topic.columns, topic.json_rows, topic.decoded = {}, None, False
    text = str(err).strip().splitlines()
    reason = f"{what}: {type(err).__name__}" + (f" {text[0][:80]!r}" if text else "")
    log.stats.setdefault("undecodable_topics", {})[topic.name] = {
        "type": topic.msgtype, "messages": topic.count, "reason": reason}
    log.warnings.append(f"{log.path}: topic {topic.name} ({topic.msgtype}, {topic.count} "
                        f"messages) cannot be decoded ({reason}); skipped (counted only)")


# ----------------------------------------------------------------------------- rosbags
class _PlainRosbag2:
    """ROS 2 bags through rosbags' rosbag2 ``Reader`` without AnyReader, whose parsing of every
    topic's message definition fails on one it cannot read (a service's ``---``): messages are
    deserialized with lapkit's standard ROS 2 types; topics of other types are counted only."""

    is2 = True

    def __init__(self, paths: list[Path]) -> None:
        from rosbags.rosbag2 import Reader

        self.readers = []
        try:
            for p in paths:
                r = Reader(p)
                r.open()
                self.readers.append(r)
        except BaseException:
            self.close()
            raise
        self.connections = [c for r in self.readers for c in r.connections]
        self.store = md.typestore_ros2()

    def messages(self):
        return heapq.merge(*(r.messages() for r in self.readers), key=lambda m: m[1])

    def deserialize(self, raw: bytes, msgtype: str):
        return self.store.deserialize_cdr(raw, msgtype)

    def close(self) -> None:
        for r in self.readers:
            r.close()


def _one_line(err: BaseException) -> str:
    """``Type: message`` of an exception on one line, at most 160 characters of message."""
    text = " ".join(str(err).split())
    if not text:
        return type(err).__name__
    return f"{type(err).__name__}: {text[:160]}{'…' if len(text) > 160 else ''}"


def _open_bag(paths: list[Path], source: Path, warnings: list[str] | None = None):
    from rosbags.highlevel import AnyReader

    try:
        reader = AnyReader(paths, default_typestore=md.typestore_ros2())
        reader.open()
        return reader
    except Exception as err:  # rosbags: ReaderError, AnyReaderError, sqlite3 errors
        failure = err
    unparsed = re.search(r"Could not parse:\s*'MSG: ([\w/]+)", str(failure))
    if unparsed and all(p.is_dir() or p.suffix in (".db3", ".mcap") for p in paths):
        try:
            reader = _PlainRosbag2(paths)
        except Exception:  # reported below, with rosbags' own first error
            pass
        else:
            if warnings is not None:
                warnings.append(
                    f"{source}: rosbags cannot parse the message definition of "
                    f"{unparsed[1]}{' (a service)' if '/srv/' in unparsed[1] else ''}; read "
                    "with lapkit's standard ROS 2 types, topics of other types counted only")
            return reader
    damaged = re.search(r"index|header|truncat|malformed|not a database|unexpected end",
                        str(failure), re.IGNORECASE)
    raise LogError(f"cannot open bag ({_one_line(failure)})"
                   + ("; if it was cut short, reindex it (ROS 1: `rosbag reindex`; ROS 2: "
                      "`ros2 bag reindex`)" if damaged else ""), source=source) from failure


@dataclass
class _BagRead:
    """Messages of one rosbags reader, per (topic, type), in the order read (time order)."""

    reader: Any
    expected: int
    times: dict[tuple[str, str], list[int]] = field(default_factory=dict)
    datas: dict[tuple[str, str], list[bytes]] = field(default_factory=dict)
    n: int = 0
    error: Exception | None = None


def _read_bag(reader, size: int, progress: Progress | None) -> _BagRead:
    out = _BagRead(reader, sum(c.msgcount for c in reader.connections))
    for c in reader.connections:
        out.times.setdefault((c.topic, c.msgtype), [])
        out.datas.setdefault((c.topic, c.msgtype), [])
    try:
        for conn, t, raw in reader.messages():
            key = (conn.topic, conn.msgtype)
            out.times[key].append(t)
            out.datas[key].append(bytes(raw))
            out.n += 1
            if progress is not None and not out.n % 20000:
                progress(int(size * out.n / max(out.expected, 1)), size)
    except Exception as err:  # rosbags raises many types on a damaged file
        out.error = err
    return out


def read_rosbag(path: Path, progress: Progress | None = None) -> RawLog:
    """ROS 1 ``.bag`` or ROS 2 bag folder through rosbags' AnyReader.

    The messages read are compared with the count the bag's index (ROS 1) or ``metadata.yaml``
    (ROS 2) states. rosbags drops a ROS 2 connection whose QoS or type hash in
    ``metadata.yaml`` differs from the storage's; the storage files (``.db3``/``.mcap``) are
    then read directly (their own topic tables), and any shortfall left is a warning.
    """
    size, digest = _hash(path)
    fmt = "ros2bag" if path.is_dir() else "ros1bag"
    log = RawLog(path, fmt, size, digest)
    stack = contextlib.ExitStack()
    source = path
    if path.is_file() and path.suffix.lower() != ".bag":  # rosbags goes by the suffix
        source = Path(stack.enter_context(tempfile.TemporaryDirectory())) / f"{path.stem}.bag"
        try:
            os.symlink(path.resolve(), source)
        except OSError:
            shutil.copyfile(path, source)
    try:
        got = _read_bag(_open_bag([source], path, log.warnings), size, progress)
    except BaseException:
        stack.close()
        raise
    readers = [got.reader]
    stack.callback(lambda: [r.close() for r in readers])
    try:
        expected = got.expected
        if path.is_dir() and got.n < expected and got.error is None:
            files = sorted(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
            direct = (_read_bag(_open_bag(files, path, log.warnings), size, progress) if files
                      else None)
            if direct is not None:
                readers.append(direct.reader)
            if direct is not None and direct.n > got.n:
                log.warnings.append(
                    f"{path}: metadata.yaml and the storage disagree (rosbags matched {got.n} "
                    f"of the {expected} messages metadata.yaml lists: QoS or type hash "
                    f"differ); read the storage file(s) directly: {direct.n} messages")
                log.stats["read_storage_directly"] = {
                    "files": [p.name for p in files], "messages_via_metadata": got.n,
                    "messages_direct": direct.n}
                got = direct
        if got.error is not None:
            err = got.error
            log.lost = {"messages_read": got.n, "messages_expected": expected,
                        "reason": f"{type(err).__name__}: {err}"}
            log.warnings.append(f"{path}: bag damaged after {got.n} of {expected} messages "
                                f"({type(err).__name__}); {expected - got.n} lost")
            if got.n == 0:
                raise LogError(f"bag is damaged, no message readable ({_one_line(err)})",
                               source=path) from err
        elif got.n != expected:
            log.lost = {"messages_read": got.n, "messages_expected": expected,
                        "reason": "count differs from the bag's index / metadata.yaml"}
            log.warnings.append(f"{path}: read {got.n} messages, the bag's "
                                f"{'metadata.yaml' if path.is_dir() else 'index'} lists "
                                f"{expected}; {abs(expected - got.n)} "
                                f"{'missing' if got.n < expected else 'unlisted'}")
        reader = got.reader
        ros1 = not reader.is2
        for (name, msgtype), times in got.times.items():
            if not times and name in log.topics:
                continue
            key = name if name not in log.topics else f"{name} [{msgtype}]"
            topic = TopicData(key, msgtype, np.asarray(times, dtype=np.int64))
            log.topics[key] = topic

            def one(raw, msgtype=msgtype):
                return reader.deserialize(raw, msgtype)

            try:
                _decode_cdr_topic(topic, got.datas[(name, msgtype)], one, ros1=ros1)
            except Exception as err:  # rosbags raises several types on bad data
                _undecodable(log, topic, err, "messages not decodable")
    finally:
        stack.close()
    if progress is not None:
        progress(size, size)
    return log


# ----------------------------------------------------------------------------- NCOM, CAN
def read_ncom_file(path: Path, progress: Progress | None = None) -> RawLog:
    """Raw NCOM byte stream -> topic ``ncom`` (columns: ``raw_packet`` (N, 72))."""
    from lapkit.logs import ncom

    data = path.read_bytes()
    size, digest = _hash(path)
    log = RawLog(path, "ncom", size, digest)
    packets, stats = ncom.find_packets(data)
    if stats.packets == 0:
        raise LogError("no valid NCOM packet (sync 0xE7 + checksums) found", source=path)
    cols = ncom.decode_packets(packets, stats)
    t_ns = np.round(ncom.gps_to_unix_s(cols["gps_time_s"]) * 1e9)
    topic = TopicData("ncom", md.NCOM, np.nan_to_num(t_ns).astype(np.int64),
                      {"raw_packet": packets}, decoded=True)
    log.topics["ncom"] = topic
    log.stats["ncom"] = stats.as_dict()
    if stats.garbage_bytes or stats.bad_checksum:
        log.warnings.append(f"{path}: NCOM resynchronised: {stats.bad_checksum} bad-checksum "
                            f"candidates, {stats.garbage_bytes} bytes skipped")
    if progress is not None:
        progress(size, size)
    return log


#: the CAN log formats lapkit reads, by content: python-can's readers, cantools' candump
#: parser for candump's own console formats (``candump -ta``)
CAN_FORMATS = {
    "blf": "Vector BLF", "asc": "Vector ASC", "candump": "candump -L log",
    "candump-ta": "candump -ta (absolute time)", "trc": "PEAK TRC",
}
BLF_HEADER_BYTES = 144  # python-can's FILE_HEADER_SIZE
MAX_STAMP_S = 9.2e9  # int64 nanoseconds reach 2262-04-11
_CANDUMP_L = re.compile(r"^\(\d+(\.\d+)?\)\s+\S+\s+[0-9A-Fa-f]+#")
_CANDUMP_TA = re.compile(r"^\(\s*[0-9][0-9 :.\-]*\)\s+\S+\s+[0-9A-Fa-f]+\s+\[\d+\]")
_CANDUMP_PLAIN = re.compile(r"^\S+\s+[0-9A-Fa-f]+\s+\[\d+\]")
_ASC_HEAD = re.compile(r"^(date |base (hex|dec)|internal events|begin triggerblock|no internal|//)",
                       re.IGNORECASE)
_CANDUMP_HINT = ("candump -L log lines '(1700000000.001000) can0 123#DEADBEEF' or candump -ta "
                 "lines '(1700000000.001000)  can0  123   [4]  DE AD BE EF'")


def _open_maybe_gzip(path: Path, mode: str):
    with open(path, "rb") as f:
        gz = f.read(2) == b"\x1f\x8b"
    if gz:
        return gzip.open(path, mode) if "b" in mode else gzip.open(path, mode, errors="replace")
    return open(path, mode) if "b" in mode else open(path, mode, errors="replace")


def can_format(path: Path) -> str | None:
    """The CAN log format of ``path`` by its content (gzip-compressed or not), else None.
    A candump without timestamps raises (nothing to align it with)."""
    try:
        with _open_maybe_gzip(path, "rb") as f:
            head = f.read(8192)
    except (OSError, EOFError) as err:  # a cut gzip stream
        raise LogError(f"cannot read ({type(err).__name__}: {err})", source=path) from err
    if head[:4] == b"LOGG":
        return "blf"
    if b"\0" in head:
        return None
    for no, raw in enumerate(head.decode("latin-1").splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith((";$FILEVERSION", ";##")):
            return "trc"
        if _ASC_HEAD.match(line):
            return "asc"
        if _CANDUMP_L.match(line):
            return "candump"
        if _CANDUMP_TA.match(line):
            return "candump-ta"
        if _CANDUMP_PLAIN.match(line):
            raise LogError(f"line {no}: candump output without timestamps ({line[:60]!r}); "
                           "lapkit needs absolute times: record with `candump -L` (a log "
                           "file) or `candump -ta`", source=path)
        return None
    return None


def _first_bad_candump_line(path: Path) -> str:
    try:
        with _open_maybe_gzip(path, "rt") as f:
            for no, raw in enumerate(f, 1):
                line = raw.strip()
                if line and not _CANDUMP_L.match(line):
                    return f"line {no} ({line[:60]!r})"
    except (OSError, EOFError) as err:  # a cut gzip stream
        return f"the end of the compressed data ({type(err).__name__})"
    return "a line"


def _candump_ta(path: Path) -> tuple[list[Any], list[int]]:
    """Frames of candump's console format with absolute times, through cantools' parser, and
    the numbers of the lines that are not frames."""
    import can
    from cantools.logreader import Parser, TimestampFormat

    frames, bad = [], []
    with _open_maybe_gzip(path, "rt") as f:
        for no, (line, frame) in enumerate(Parser(f).iterlines(keep_unknowns=True), 1):
            if frame is None:
                if line.strip():
                    bad.append(no)
                continue
            if frame.timestamp_format != TimestampFormat.ABSOLUTE:
                raise LogError(f"line {no}: relative candump timestamps ({line.strip()[:60]!r}); "
                               "lapkit needs absolute times: record with `candump -ta` or "
                               "`candump -L`", source=path)
            frames.append(can.Message(timestamp=frame.timestamp.timestamp(),
                                      arbitration_id=frame.frame_id,
                                      is_extended_id=frame.is_extended_frame,
                                      is_remote_frame=frame.is_remote_frame, data=frame.data))
    return frames, bad


def _can_reader(path: Path, fmt: str):
    import can

    if fmt == "blf":
        return can.BLFReader(_open_maybe_gzip(path, "rb"))
    if fmt == "asc":
        return can.ASCReader(_open_maybe_gzip(path, "rt"), relative_timestamp=False)
    if fmt == "trc":
        return can.TRCReader(_open_maybe_gzip(path, "rt"))
    if fmt == "candump":
        return can.CanutilsLogReader(_open_maybe_gzip(path, "rt"))
    return None


class _LibraryLog(logging.Handler):
    """Collects what a library logs while it reads a file (python-can warns of unknown BLF
    objects through ``logging``), so that it becomes one warning naming the file instead of
    stray lines on stderr."""

    def __init__(self, name: str) -> None:
        super().__init__(logging.WARNING)
        self.logger = logging.getLogger(name)
        self.records: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record.getMessage())

    def __enter__(self) -> _LibraryLog:
        self.logger.addHandler(self)
        self._propagate, self.logger.propagate = self.logger.propagate, False
        return self

    def __exit__(self, *exc: object) -> None:
        self.logger.removeHandler(self)
        self.logger.propagate = self._propagate


def read_can_log(path: Path, progress: Progress | None = None) -> RawLog:
    """CAN log file (format by content: :data:`CAN_FORMATS`, plain or gzip-compressed) ->
    topic ``can`` with the columns of ``can_msgs/Frame``.

    BLF: the frames read are checked against the file header's byte and object counts; a file
    cut short keeps the frames before the cut, with a warning and ``lost``."""
    import can

    size, digest = _hash(path)
    fmt = can_format(path)
    if fmt is None:
        raise LogError("not a CAN log lapkit reads (" + ", ".join(CAN_FORMATS.values()) + "; "
                       "plain or .gz)", source=path)
    log = RawLog(path, "can-" + fmt, size, digest)
    if fmt == "blf" and size < BLF_HEADER_BYTES:
        raise LogError(f"BLF cut inside its {BLF_HEADER_BYTES}-byte file header ({size} bytes): "
                       "no frame", source=path)
    named = {".asc": ("asc",), ".blf": ("blf",), ".trc": ("trc",),
             ".log": ("candump", "candump-ta")}.get(_suffix(path))
    if named is not None and fmt not in named:
        log.warnings.append(f"{path}: named {_suffix(path)} but its content is "
                            f"{CAN_FORMATS[fmt]}; read as such")
    t, ids, dlc, err, ext, rtr = [], [], [], [], [], []
    data = bytearray()
    reader = None
    failure: Exception | None = None
    skipped: list[int] = []
    library = _LibraryLog("can")
    try:
        library.__enter__()
        reader = _can_reader(path, fmt)
        if reader is None:
            frames, skipped = _candump_ta(path)
        else:
            frames = reader
        for m in frames:
            t.append(m.timestamp)
            ids.append(m.arbitration_id)
            dlc.append(len(m.data))
            err.append(m.is_error_frame)
            ext.append(m.is_extended_id)
            rtr.append(m.is_remote_frame)
            data += bytes(m.data[:8]).ljust(8, b"\0")
    except LogError:
        raise
    except (EOFError, gzip.BadGzipFile, zlib.error) as e:  # compressed data cut or damaged
        if not t:
            raise LogError(f"gzip-compressed {CAN_FORMATS[fmt]} cut short or damaged before "
                           f"its first frame ({_one_line(e)})", source=path) from e
        log.lost = {"frames_read": len(t), "reason": f"compressed data: {_one_line(e)}"}
        log.warnings.append(f"{path}: gzip-compressed data cut short or damaged "
                            f"({_one_line(e)}); kept the {len(t)} frames before it")
    except Exception as e:  # python-can raises ValueError/struct errors on bad lines
        if not (isinstance(reader, can.BLFReader) and t):
            where = (f" at {_first_bad_candump_line(path)}; expected {_CANDUMP_HINT}"
                     if fmt == "candump" else "")
            raise LogError(f"cannot read {CAN_FORMATS[fmt]}{where} ({_one_line(e)})",
                           source=path) from e
        failure = e
    finally:
        library.__exit__()
        if reader is not None:
            reader.stop()
    if library.records:
        log.warnings.append(f"{path}: python-can: {library.records[0]}"
                            + (f" (and {len(library.records) - 1} more)"
                               if len(library.records) > 1 else ""))
    if skipped:
        log.stats["unparsed_lines"] = len(skipped)
        log.warnings.append(f"{path}: {len(skipped)} lines are not candump frames, skipped "
                            f"(first: line {skipped[0]})")
    if isinstance(reader, can.BLFReader):
        _check_blf(log, reader, len(t), failure, gzipped=isinstance(reader.file, gzip.GzipFile))
    if not t:
        if log.lost:
            raise LogError(f"truncated BLF, no frame readable: its header states "
                           f"{log.lost['bytes_stated']} bytes and {log.lost['objects_stated']} "
                           f"objects, the file has {size} bytes", source=path)
        raise LogError(f"{CAN_FORMATS[fmt]} holds no frame", source=path)
    cols = {"id": np.asarray(ids, np.int64), "dlc": np.asarray(dlc, np.int64),
            "is_error": np.asarray(err, bool), "is_extended": np.asarray(ext, bool),
            "is_rtr": np.asarray(rtr, bool),
            "data": np.frombuffer(bytes(data), np.uint8).reshape(-1, 8)}
    t_s = np.asarray(t, dtype=float)
    good = np.isfinite(t_s) & (np.abs(t_s) < MAX_STAMP_S)
    if not good.all():
        log.stats["frames_bad_time"] = int((~good).sum())
        log.warnings.append(f"{path}: {int((~good).sum())} frames with impossible timestamps "
                            "(not finite, or beyond year 2262) skipped")
        if not good.any():
            raise LogError(f"{CAN_FORMATS[fmt]}: no frame with a possible timestamp",
                           source=path)
        cols = {k: v[good] for k, v in cols.items()}
    log.topics["can"] = TopicData("can", md.CAN_FRAME,
                                  np.round(t_s[good] * 1e9).astype(np.int64), cols,
                                  decoded=True)
    if progress is not None:
        progress(size, size)
    return log


def _check_blf(log: RawLog, reader, frames: int, failure: Exception | None, *,
               gzipped: bool = False) -> None:
    """Frames read against what the BLF header states (file size, object count)."""
    stated_bytes, stated_objects = int(reader.file_size), int(reader.object_count)
    log.stats["blf"] = {"header_file_bytes": stated_bytes, "header_objects": stated_objects,
                        "file_bytes": log.size_bytes, "frames_read": frames}
    actual = stated_bytes if gzipped else log.size_bytes  # compressed: size not comparable
    why = f" ({type(failure).__name__}: {failure})" if failure is not None else ""
    if stated_objects == 0 and frames:
        log.warnings.append(f"{log.path}: BLF header was never completed (0 objects stated; "
                            f"the recording was not closed?): {frames} frames read, "
                            "completeness not checkable")
    elif actual < stated_bytes or failure is not None:
        log.lost = {"frames_read": frames, "objects_stated": stated_objects,
                    "bytes_stated": stated_bytes, "file_bytes": log.size_bytes,
                    "reason": "truncated BLF" + why}
        log.warnings.append(
            f"{log.path}: truncated or damaged BLF{why}: its header states {stated_bytes} "
            f"bytes and {stated_objects} objects, the file has {log.size_bytes} bytes; kept "
            f"the {frames} frames before the damage ({max(stated_objects - frames, 0)} lost)")
    elif frames < stated_objects:
        log.warnings.append(f"{log.path}: BLF header states {stated_objects} objects, "
                            f"{frames} CAN frames read (the rest: object types lapkit does "
                            "not read, or damage)")


#: suffix -> reader, for files whose content names no format; folders are ROS 2 bags.
READERS: dict[str, Callable[[Path, Progress | None], RawLog]] = {
    ".mcap": read_mcap, ".bag": read_rosbag, ".ncom": read_ncom_file,
    ".log": read_can_log, ".asc": read_can_log, ".blf": read_can_log, ".trc": read_can_log,
}
_NAMES = {read_mcap: "MCAP", read_rosbag: "ROS 1 bag", read_ncom_file: "NCOM",
          read_can_log: "CAN log"}


def _by_content(path: Path) -> Callable[[Path, Progress | None], RawLog] | None:
    with open(path, "rb") as f:
        head = f.read(72 * 4)
    if head.startswith(MCAP_MAGIC):
        return read_mcap
    if head.startswith(ROS1_MAGIC):
        return read_rosbag
    if head[:1] == b"\xe7":
        from lapkit.logs import ncom

        if ncom.find_packets(head)[1].packets:
            return read_ncom_file
    if can_format(path) is not None:
        return read_can_log
    return None


def _suffix(path: Path) -> str:
    suffixes = [x.lower() for x in path.suffixes[-2:]]
    return suffixes[0] if len(suffixes) == 2 and suffixes[1] == ".gz" else path.suffix.lower()


def sniff(path: Path) -> Callable[[Path, Progress | None], RawLog]:
    """The reader for ``path``: folders are ROS 2 bags, files by content (MCAP magic,
    ``#ROSBAG V2.0``, a valid NCOM packet, a CAN log format), else by suffix."""
    if path.is_dir():
        if not (path / "metadata.yaml").exists():
            raise LogError("folder is not a ROS 2 bag (no metadata.yaml)", source=path)
        return read_rosbag
    if path.stat().st_size == 0:
        raise LogError("empty file (0 bytes)", source=path)
    reader = _by_content(path) or READERS.get(_suffix(path))
    if reader is None:
        raise LogError("unknown log format: the content is none of MCAP, ROS 1 bag, NCOM, "
                       + ", ".join(CAN_FORMATS.values()) + " (nor a ROS 2 bag folder)",
                       source=path)
    return reader


def read_log(path: str | Path, progress: Progress | None = None) -> RawLog:
    """Read one log (any supported format)."""
    p = Path(path)
    if not p.exists():
        raise LogError("no such file or folder", source=p)
    reader = sniff(p)
    log = reader(p, progress)
    named = READERS.get(_suffix(p))
    if p.is_file() and named is not None and named is not reader:
        log.warnings.insert(0, f"{p}: named {_suffix(p)} but its content is "
                               f"{_NAMES[reader]} ({log.format}); read as such")
    return log
