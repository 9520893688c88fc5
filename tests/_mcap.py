"""Reading lapkit's own JSON-row topics (``/lapkit/controller``, ``/lapkit/truth``) out of an
MCAP with the mcap library and mcap-ros2-support, not lapkit's readers: each message is a
ROS 2 ``std_msgs/msg/String`` carrying one JSON row, or (older logs) a raw JSON channel."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def message_row(schema, channel, message, factory: DecoderFactory) -> dict[str, Any]:
    """One message's JSON row, whichever way it was written."""
    if schema is not None and schema.encoding == "ros2msg":
        decode = factory.decoder_for(channel.message_encoding, schema)
        return json.loads(decode(message.data).data)
    return json.loads(message.data)


def lapkit_rows(path: str | Path, topic: str) -> list[dict[str, Any]]:
    """Every row of ``topic`` in the MCAP at ``path``, in log-time order."""
    factory = DecoderFactory()
    with open(path, "rb") as f:
        return [message_row(s, c, m, factory)
                for s, c, m in make_reader(f).iter_messages(topics=[topic])]


def copy_messages(writer, path: str | Path, keep=None) -> None:
    """Copy the messages of the MCAP at ``path`` into ``writer`` (an started
    ``mcap.writer.Writer``), each schema and channel registered once with its metadata;
    ``keep(channel, n)`` (``n``: the message's index on its topic) selects (default: all)."""
    schemas, channels, seen = {}, {}, {}
    with open(path, "rb") as f:
        for schema, ch, msg in make_reader(f).iter_messages():
            n = seen[ch.topic] = seen.get(ch.topic, -1) + 1
            if keep is not None and not keep(ch, n):
                continue
            if ch.id not in channels:
                if schema.id not in schemas:
                    schemas[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                                schema.data)
                channels[ch.id] = writer.register_channel(ch.topic, ch.message_encoding,
                                                          schemas[schema.id], ch.metadata)
            writer.add_message(channels[ch.id], log_time=msg.log_time, data=msg.data,
                               publish_time=msg.publish_time)
