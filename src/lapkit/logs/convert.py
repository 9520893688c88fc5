"""Rewrite an older lapkit MCAP file, whose ``/lapkit/controller`` and ``/lapkit/truth`` are
JSON channels (``message_encoding`` ``json``, a ``jsonschema`` schema), as the writer writes them
now: ``std_msgs/msg/String`` CDR messages, each carrying the same JSON row, with a ``ros2msg``
schema -- so that rosbags, ``ros2 bag`` and Foxglove open the file.

Everything else is copied as it is: the header, every other schema, channel and message (data,
log and publish times, sequence numbers, in file order), metadata and attachment records;
schema and channel ids stay the same. The file is written again with the writer's settings
(zstd, 1 MiB chunks, message indexes), to a temporary file beside the target, then renamed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lapkit.fileio import atomic_path
from lapkit.logs import msgdefs as md
from lapkit.logs.errors import LogError
from lapkit.logs.writer import string_msgs


@dataclass
class Conversion:
    """What :func:`convert_json_channels` did: messages per topic, topics converted."""

    source: Path
    target: Path
    messages: dict[str, int] = field(default_factory=dict)
    converted: list[str] = field(default_factory=list)
    metadata_records: int = 0
    attachments: int = 0


def convert_json_channels(source: str | Path, target: str | Path | None = None, *,
                          force: bool = False, chunk_size: int = 1 << 20,
                          compression: str = "zstd") -> Conversion:
    """Rewrite ``source``'s JSON channels as ``std_msgs/msg/String`` CDR channels into
    ``target`` (default: ``source`` itself, replaced atomically). A file without JSON channels
    is left alone (``converted`` empty, nothing written)."""
    from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    src = Path(source)
    dst = src if target is None else Path(target)
    out = Conversion(src, dst)
    header: Header | None = None
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    with open(src, "rb") as f:  # pass 1: the schemas and channels (summary repeats them)
        for rec in StreamReader(f, validate_crcs=True).records:
            if isinstance(rec, Header):
                header = rec
            elif isinstance(rec, Schema):
                schemas.setdefault(rec.id, rec)
            elif isinstance(rec, Channel):
                channels.setdefault(rec.id, rec)
    if header is None:
        raise LogError("no MCAP header record", source=src)
    json_ids = {cid for cid, ch in channels.items() if ch.message_encoding == "json"}
    out.converted = sorted(channels[c].topic for c in json_ids)
    if not json_ids:
        return out
    if sorted(schemas) != list(range(1, len(schemas) + 1)) or sorted(channels) != list(
            range(1, len(channels) + 1)):
        raise LogError("schema/channel ids are not 1..n (not written by mcap's writer); "
                       "ids would change", source=src)
    json_schemas = {channels[c].schema_id for c in json_ids}
    if any(ch.schema_id in json_schemas for cid, ch in channels.items() if cid not in json_ids):
        raise LogError("a JSON channel's schema is shared with a non-JSON channel", source=src)
    string_def = md.msgdef_ros2(md.STRING).encode()
    in_place = dst.resolve() == src.resolve()
    with atomic_path(dst, force=force or in_place) as tmp, open(tmp, "wb") as g:
        w = Writer(g, chunk_size=chunk_size, compression=CompressionType[compression.upper()])
        w.start(profile=header.profile, library=header.library)
        for sid in sorted(schemas):
            s = schemas[sid]
            new = (w.register_schema(md.STRING, "ros2msg", string_def) if sid in json_schemas
                   else w.register_schema(s.name, s.encoding, s.data))
            assert new == sid, (new, sid)
        for cid in sorted(channels):
            c = channels[cid]
            new = w.register_channel(c.topic, "cdr" if cid in json_ids else c.message_encoding,
                                     c.schema_id, dict(c.metadata))
            assert new == cid, (new, cid)
        with open(src, "rb") as f:  # pass 2: the messages and the other records, in order
            for rec in StreamReader(f, validate_crcs=True).records:
                if isinstance(rec, Message):
                    data = rec.data
                    if rec.channel_id in json_ids:
                        data = string_msgs([bytes(data)])[0]
                    w.add_message(rec.channel_id, log_time=rec.log_time, data=data,
                                  publish_time=rec.publish_time, sequence=rec.sequence)
                    topic = channels[rec.channel_id].topic
                    out.messages[topic] = out.messages.get(topic, 0) + 1
                elif isinstance(rec, Metadata):
                    w.add_metadata(rec.name, dict(rec.metadata))
                    out.metadata_records += 1
                elif isinstance(rec, Attachment):
                    w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type,
                                     rec.data)
                    out.attachments += 1
        w.finish()
    return out
