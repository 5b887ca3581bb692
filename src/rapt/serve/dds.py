"""Cyclone DDS plumbing: a participant on one domain and interface, QoS, raw sample I/O.

Raw I/O skips cyclonedds-python's per-field (de)serialisation for the fixed-size Unitree
structs (see :mod:`rapt.serve.codec`); it uses the same C-layer calls as ``DataReader.take`` and
``DataWriter.write``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from rapt._deps import require
from rapt.errors import ConfigError

require("cyclonedds", extra="dds", purpose="rapt serve (the robot's DDS bus)")

from cyclonedds._clayer import ddspy_take, ddspy_write  # noqa: E402
from cyclonedds.core import (  # noqa: E402
    InstanceState,
    Policy,
    Qos,
    ReadCondition,
    SampleState,
    ViewState,
)
from cyclonedds.domain import Domain, DomainParticipant  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

_IFACE = re.compile(r"[A-Za-z0-9_.:-]{1,64}")
ANY = SampleState.Any | ViewState.Any | InstanceState.Any


def interface_config(interface: str) -> str:
    """A Cyclone DDS configuration that keeps all traffic on one network interface.

    ``lo`` keeps everything on this machine (tests, the simulator); on a G1 it is the interface
    on the robot's 192.168.123.x network (often ``eth0`` or ``enp...``; see ``ip addr``).
    """
    if not _IFACE.fullmatch(interface):
        raise ConfigError(f"--interface {interface!r} is not a network interface name; e.g. lo, eth0")
    multicast = "false" if interface == "lo" else "default"
    peers = "<Discovery><Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery>" if interface == "lo" else ""
    return (
        "<CycloneDDS><Domain Id=\"any\"><General><Interfaces>"
        f"<NetworkInterface name=\"{interface}\"/></Interfaces>"
        f"<AllowMulticast>{multicast}</AllowMulticast></General>{peers}</Domain></CycloneDDS>"
    )


@dataclass
class Bus:
    """One DDS participant; keep the object alive while its readers and writers are used."""

    domain_id: int = 0
    interface: str | None = None
    """None: Cyclone's own choice, or ``CYCLONEDDS_URI`` when set."""

    def __post_init__(self) -> None:
        if not 0 <= self.domain_id <= 232:
            raise ConfigError(f"--domain {self.domain_id}: a DDS domain id is 0-232 (the G1 uses 0)")
        self._domain = None
        if self.interface:
            self._domain = Domain(self.domain_id, interface_config(self.interface))
        self.participant = DomainParticipant(self.domain_id)

    def reader(self, name: str, type_, reliable: bool = False, depth: int = 64) -> DataReader:
        """Best effort by default: it matches a best-effort and a reliable writer alike."""
        rel = Policy.Reliability.Reliable(duration(milliseconds=100)) if reliable else Policy.Reliability.BestEffort
        qos = Qos(rel, Policy.History.KeepLast(depth), Policy.IgnoreLocal.Participant)
        return DataReader(self.participant, Topic(self.participant, name, type_), qos=qos)

    def writer(self, name: str, type_, reliable: bool = True, depth: int = 64,
               transient: bool = False) -> DataWriter:
        pols = [
            Policy.Reliability.Reliable(duration(milliseconds=100)) if reliable else Policy.Reliability.BestEffort,
            Policy.History.KeepLast(depth),
        ]
        if transient:
            pols.append(Policy.Durability.TransientLocal)
        return DataWriter(self.participant, Topic(self.participant, name, type_), qos=Qos(*pols))


def condition(reader: DataReader) -> ReadCondition:
    return ReadCondition(reader, ANY)


def take_raw(reader: DataReader, n: int = 256) -> list[tuple[bytes, int]]:
    """Up to ``n`` samples as (serialized bytes, source timestamp ns), oldest first."""
    ret = ddspy_take(reader._ref, ANY, n)
    if isinstance(ret, int):
        from cyclonedds.core import DDSException

        raise DDSException(ret, f"taking samples from {reader!r}")
    return [(data, info.source_timestamp) for data, info in ret if info.valid_data]


def take_valid(reader: DataReader, n: int = 16) -> list:
    """Decoded samples, leaving out the data-less ones (a writer that went away)."""
    return [s for s in reader.take(n) if s.sample_info.valid_data]


def write_raw(writer: DataWriter, payload: bytes, timestamp_ns: int | None = None) -> None:
    """Write an already serialized sample (4-byte header + CDR body, length a multiple of 4)."""
    if timestamp_ns is None:
        ret = ddspy_write(writer._ref, payload)
    else:
        from cyclonedds._clayer import ddspy_write_ts

        ret = ddspy_write_ts(writer._ref, payload, timestamp_ns)
    if ret < 0:
        from cyclonedds.core import DDSException

        raise DDSException(ret, f"writing to {writer!r}")


def matched(writer: DataWriter) -> int:
    """How many readers this writer currently reaches."""
    return len(writer.get_matched_subscriptions())


def loopback_env(domain_id: int) -> dict[str, str]:
    """Environment for a child process that must stay on loopback (tests, benchmarks)."""
    env = dict(os.environ)
    env["CYCLONEDDS_URI"] = interface_config("lo")
    env["RAPT_DDS_DOMAIN"] = str(domain_id)
    return env
