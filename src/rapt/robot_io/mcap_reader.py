"""Read ROS 2 (CDR) messages from MCAP files with the ``mcap`` package, no ROS install needed."""

from __future__ import annotations

import os

from rapt._deps import require
from rapt.errors import DataError


def iter_mcap(path: str | os.PathLike, topics: list[str] | None = None):
    """(topic, schema name, log time ns, decoded message) in log-time order."""
    mcap_reader = require("mcap.reader", extra="robot", purpose="reading MCAP logs")
    decoder = require("mcap_ros2.decoder", extra="robot", purpose="decoding ROS 2 messages in MCAP")
    with open(path, "rb") as f:
        try:
            reader = mcap_reader.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
            for schema, channel, message, msg in reader.iter_decoded_messages(topics=topics):
                yield channel.topic, schema.name if schema else "?", message.log_time, msg
        except DataError:
            raise
        except Exception as exc:  # the mcap package raises several unrelated types
            raise DataError(
                f"{path}: cannot read MCAP ({type(exc).__name__}: {exc}); is the file "
                "complete and ROS 2 (cdr) encoded?"
            ) from exc


def topic_summary(path: str | os.PathLike) -> dict[str, dict]:
    """topic -> {type, messages} from the MCAP summary (for 'did you mean' messages)."""
    mcap_reader = require("mcap.reader", extra="robot", purpose="reading MCAP logs")
    with open(path, "rb") as f:
        summary = mcap_reader.make_reader(f).get_summary()
    if summary is None:
        return {}
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    return {
        ch.topic: {
            "type": summary.schemas[ch.schema_id].name if ch.schema_id else "?",
            "messages": int(counts.get(cid, 0)),
        }
        for cid, ch in summary.channels.items()
    }
