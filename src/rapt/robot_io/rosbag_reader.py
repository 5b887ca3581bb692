"""Read ROS 2 bags (sqlite3 ``.db3`` or ``.mcap`` storage) and ROS 1 ``.bag`` files with
``rosbags``, without ROS. ROS 1 messages are converted in memory to the ROS 2 types (a ROS 1
``Time`` becomes ``sec`` / ``nanosec``), so one mapping reads both.

Types the bag does not describe itself are taken from the ROS 2 Humble set plus rapt's built-in
definitions (``unitree_hg``, ``rapt_msgs``), see :mod:`rapt.robot_io.messages`.
"""

from __future__ import annotations

import os
from pathlib import Path

from rapt._deps import require
from rapt.errors import DataError
from rapt.robot_io.messages import DEFINITIONS


def typestore():
    """The ROS 2 Humble type store with rapt's extra message types registered."""
    require("rosbags", extra="robot", purpose="reading ROS 2 bags")
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict = {}
    for full, (text, _deps) in DEFINITIONS.items():
        if full.split("/")[0] in ("unitree_hg", "rapt_msgs"):
            # rosbags resolves bare names inside the same package
            types.update(get_types_from_msg(text, full))
    store.register(types)
    return store


def iter_rosbag(path: str | os.PathLike, topics: list[str] | None = None):
    """(topic, type name, log time ns, decoded message) from a bag directory, its .db3 file or
    a ROS 1 .bag file."""
    require("rosbags", extra="robot", purpose="reading ROS bags")
    from rosbags.highlevel import AnyReader

    p = Path(path)
    bag = p.parent if p.suffix == ".db3" else p
    if p.suffix == ".bag":
        if not p.is_file():
            raise DataError(f"ROS 1 bag {p} not found")
    elif not (bag / "metadata.yaml").is_file():
        raise DataError(
            f"{bag}: not a ROS 2 bag directory (metadata.yaml missing); give the bag "
            "directory written by 'ros2 bag record'"
        )
    try:
        with AnyReader([bag], default_typestore=typestore()) as reader:
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for conn, t_ns, raw in reader.messages(connections=conns):
                yield conn.topic, conn.msgtype, int(t_ns), reader.deserialize(raw, conn.msgtype)
    except DataError:
        raise
    except Exception as exc:  # rosbags raises its own error types per storage plugin
        kind = "ROS 1 bag" if p.suffix == ".bag" else "ROS 2 bag"
        raise DataError(f"{bag}: cannot read {kind} ({type(exc).__name__}: {exc})") from exc


def copy_bag_to_mcap(w, path: str | os.PathLike) -> int:
    """Write every message of a ROS 1 / ROS 2 bag into the open MCAP writer ``w`` as ROS 2 CDR.

    Each connection becomes a channel whose schema is the type's definition (``ros2msg``), at the
    bag's log time. Returns the number of messages copied.
    """
    require("rosbags", extra="robot", purpose="reading ROS bags")
    from rosbags.highlevel import AnyReader

    p = Path(path)
    bag = p.parent if p.suffix == ".db3" else p
    channels: dict[int, int] = {}
    n = 0
    try:
        with AnyReader([bag], default_typestore=typestore()) as reader:
            store = reader.typestore
            for conn, t_ns, raw in reader.messages():
                key = id(conn)
                if key not in channels:
                    text, _ = store.generate_msgdef(conn.msgtype, ros_version=2)
                    sid = w.register_schema(conn.msgtype, "ros2msg", text.encode())
                    channels[key] = w.register_channel(conn.topic, "cdr", sid)
                data = store.serialize_cdr(reader.deserialize(raw, conn.msgtype), conn.msgtype)
                w.add_message(channels[key], int(t_ns), bytes(data), int(t_ns), n)
                n += 1
    except Exception as exc:  # rosbags raises its own error types per storage plugin
        raise DataError(
            f"{bag}: cannot copy the bag into the MCAP ({type(exc).__name__}: {exc})"
        ) from exc
    return n
