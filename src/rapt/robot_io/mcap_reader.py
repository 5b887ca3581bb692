"""Read MCAP files with the ``mcap`` package, no ROS install needed.

Messages are decoded by the mcap library's decoder factories: ROS 2 CDR (``mcap-ros2-support``),
JSON (a small factory here: JSON needs no schema) and protobuf with the schema in the file
(``mcap-protobuf-support``, used when installed).
"""

from __future__ import annotations

import json
import os

from rapt._deps import require
from rapt.errors import DataError


def _json_factory():
    decoder = require("mcap.decoder", extra="robot", purpose="reading MCAP logs")

    class JsonDecoderFactory(decoder.DecoderFactory):
        """Decodes ``json`` messages into dicts (the mapping's paths index them by key)."""

        def decoder_for(self, message_encoding, schema):
            if message_encoding != "json":
                return None
            return lambda data: json.loads(bytes(data).decode("utf-8"))

    return JsonDecoderFactory()


def decoder_factories() -> list:
    """ROS 2, JSON and (when ``mcap-protobuf-support`` is installed) protobuf decoders."""
    ros2 = require("mcap_ros2.decoder", extra="robot", purpose="decoding ROS 2 messages in MCAP")
    out = [ros2.DecoderFactory(), _json_factory()]
    try:
        from mcap_protobuf.decoder import DecoderFactory as ProtobufFactory
    except ImportError:  # protobuf logs then fail with a hint (see iter_mcap)
        return out
    return [*out, ProtobufFactory()]


def iter_mcap(path: str | os.PathLike, topics: list[str] | None = None):
    """(topic, schema name, log time ns, decoded message) in log-time order."""
    mcap_reader = require("mcap.reader", extra="robot", purpose="reading MCAP logs")
    with open(path, "rb") as f:
        try:
            reader = mcap_reader.make_reader(f, decoder_factories=decoder_factories())
            for schema, channel, message, msg in reader.iter_decoded_messages(topics=topics):
                yield channel.topic, schema.name if schema else "?", message.log_time, msg
        except DataError:
            raise
        except Exception as exc:  # the mcap package raises several unrelated types
            hint = "is the file complete?"
            if type(exc).__name__ == "DecoderNotFoundError":
                hint = (
                    "rapt decodes ROS 2 (cdr), JSON and protobuf messages; for protobuf install "
                    "'mcap-protobuf-support' (pip install 'rapt-monitor[robot]')"
                )
            raise DataError(
                f"{path}: cannot read MCAP ({type(exc).__name__}: {exc}); {hint}"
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
