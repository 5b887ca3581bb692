"""Write the monitor's output into MCAP beside the robot data, for Foxglove.

Topics added (log time = the monitor tick):

* ``/rapt/verdict`` (``rapt_msgs/Verdict``): risk, each gate's risk, the triggered dimensions
  and the per-dimension scores (NLL), one message per scored step.
* ``/rapt/status`` (``diagnostic_msgs/DiagnosticStatus``): OK below ``warn_risk``, WARN up to the
  decision boundary (risk 1), ERROR on an alarm or bad input, STALE at the first tick of a gap.
* ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``) with the same status, for Foxglove's
  diagnostics panels.

The input log's own channels are copied unchanged when the input is an MCAP file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rapt._deps import require
from rapt.monitor.verdict import Verdict
from rapt.robot_io.messages import encoder, schema_text, short_name

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = ("OK", "WARN", "ERROR", "STALE")
VERDICT_TOPIC, STATUS_TOPIC, DIAG_TOPIC = "/rapt/verdict", "/rapt/status", "/diagnostics"


def level_of(v: Verdict, warn_risk: float = 0.7) -> int:
    """OK / WARN / ERROR for one verdict."""
    if v.is_anomaly or v.data_quality is not None:
        return ERROR
    return WARN if v.risk >= warn_risk else OK


def _finite(x: float) -> float:
    return float(x) if np.isfinite(x) else 1e30


def _status(level: int, message: str, values: dict[str, str], name: str) -> dict:
    return {
        "level": level,
        "name": name,
        "message": message,
        "hardware_id": "rapt-monitor",
        "values": [{"key": k, "value": v} for k, v in values.items()],
    }


def write_annotated(
    out: str | os.PathLike,
    verdicts: list[list[Verdict]],
    tick_ns: list[np.ndarray],
    dim_names: list[str],
    copy_from: str | os.PathLike | None = None,
    gap_ns: list[int] | None = None,
    warn_risk: float = 0.7,
    name: str = "rapt monitor",
) -> Path:
    """Write ``verdicts`` (per segment, per step) at ``tick_ns``; copy ``copy_from`` first.

    ``copy_from`` is the scored log: an MCAP is copied record by record; a ROS 1 or ROS 2 bag is
    written as ROS 2 CDR with each type's definition, so Foxglove shows it beside the verdicts.
    """
    mcap_writer = require("mcap.writer", extra="robot", purpose="writing MCAP files")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with open(tmp, "wb") as f:
        w = mcap_writer.Writer(f)
        w.start(profile="ros2", library="rapt-monitor")
        if copy_from is not None and Path(copy_from).suffix == ".mcap":
            _copy(w, copy_from)
        elif copy_from is not None:
            from rapt.robot_io.rosbag_reader import copy_bag_to_mcap

            copy_bag_to_mcap(w, copy_from)
        types = {
            VERDICT_TOPIC: "rapt_msgs/msg/Verdict",
            STATUS_TOPIC: "diagnostic_msgs/msg/DiagnosticStatus",
            DIAG_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
        }
        chan, enc = {}, {}
        for topic, full in types.items():
            sid = w.register_schema(short_name(full), "ros2msg", schema_text(full).encode())
            chan[topic], enc[topic] = w.register_channel(topic, "cdr", sid), encoder(full)

        def emit(t: int, seq: int, status: dict) -> None:
            w.add_message(chan[STATUS_TOPIC], t, enc[STATUS_TOPIC](status), t, seq)
            arr = {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": ""},
                "status": [status],
            }
            w.add_message(chan[DIAG_TOPIC], t, enc[DIAG_TOPIC](arr), t, seq)

        seq = 0
        for seg, ticks in zip(verdicts, tick_ns, strict=True):
            for v, t in zip(seg, ticks, strict=True):
                t = int(t)
                gate = v.gate or ""
                msg = {
                    "step": v.t,
                    "is_anomaly": v.is_anomaly,
                    "warmup": v.warmup,
                    "risk": _finite(v.risk),
                    "local": v.gates.get("local", 0.0),
                    "global": v.gates.get("global", 0.0),
                    "range": v.gates.get("range", 0.0),
                    "gate": gate,
                    "triggered": list(v.triggered),
                    "data_quality": v.data_quality or "",
                    "dim_names": dim_names if seq == 0 else [],
                    "scores": np.nan_to_num(v.scores, posinf=1e30).astype(np.float32).tolist(),
                }
                w.add_message(chan[VERDICT_TOPIC], t, enc[VERDICT_TOPIC](msg), t, seq)
                lvl = level_of(v, warn_risk)
                text = f"risk {v.risk:.2f}"
                if lvl == ERROR:
                    fired = f": {', '.join(v.triggered[:5])}" if v.triggered else ""
                    text = "alarm: " + (v.data_quality or f"{gate} gate{fired}")
                emit(
                    t,
                    seq,
                    _status(
                        lvl,
                        text,
                        {
                            "risk": f"{v.risk:.4f}",
                            "gate": gate,
                            **{k: f"{x:.4f}" for k, x in v.gates.items()},
                        },
                        name,
                    ),
                )
                seq += 1
        for t in gap_ns or []:
            emit(int(t), seq, _status(STALE, "gap in the robot data: not scored", {}, name))
            seq += 1
        w.finish()
    os.replace(tmp, out)
    return out


def _copy(w, src: str | os.PathLike) -> None:
    """Copy every schema, channel and message of ``src`` into the open writer ``w``."""
    from mcap.reader import make_reader

    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    with open(src, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if channel.id not in channel_ids:
                sid = 0
                if schema is not None:
                    if schema.id not in schema_ids:
                        schema_ids[schema.id] = w.register_schema(
                            schema.name, schema.encoding, schema.data
                        )
                    sid = schema_ids[schema.id]
                channel_ids[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, sid, dict(channel.metadata)
                )
            w.add_message(
                channel_ids[channel.id],
                message.log_time,
                message.data,
                message.publish_time,
                message.sequence,
            )


def read_verdicts(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read ``/rapt/verdict`` back as arrays, one entry per verdict.

    time_ns, step, risk, the gate risks local / global / range, is_anomaly, warmup, scores;
    gate (the deciding gate, "" when nominal), triggered (the channels that fired, a list per
    verdict), data_quality (why the input could not be scored, "" when it could); level from
    ``/rapt/status``.
    """
    from rapt.robot_io.mcap_reader import iter_mcap

    cols: dict[str, list] = {
        k: []
        for k in (
            "time_ns",
            "step",
            "risk",
            "local",
            "global",
            "range",
            "is_anomaly",
            "warmup",
            "scores",
            "gate",
            "triggered",
            "data_quality",
        )
    }
    levels = []
    for topic, _type, t, msg in iter_mcap(path, [VERDICT_TOPIC, STATUS_TOPIC]):
        if topic == STATUS_TOPIC:
            levels.append(int(msg.level))
            continue
        cols["time_ns"].append(t)
        for k in ("step", "risk", "local", "global", "range", "is_anomaly", "warmup"):
            cols[k].append(getattr(msg, k))
        cols["scores"].append(np.asarray(msg.scores, np.float32))
        cols["gate"].append(str(msg.gate))
        cols["triggered"].append([str(c) for c in msg.triggered])
        cols["data_quality"].append(str(msg.data_quality))
    triggered = np.empty(len(cols["triggered"]), dtype=object)
    triggered[:] = cols.pop("triggered")
    out = {k: np.asarray(v) for k, v in cols.items()}
    out["triggered"] = triggered
    out["level"] = np.asarray(levels)
    return out
