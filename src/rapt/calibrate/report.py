"""What a calibration reports, typed: the data it saw, the held-out false-alarm rate and its bound,
the tail model's check, the episode false-alarm rate (``target_far``) and the deployment report
of a calibration on robot logs.

On disk (``calibration.json``, key ``report``) it is one flat JSON object, the layout checkpoints
have always had; :meth:`CalibrationReport.from_dict` and :meth:`CalibrationReport.to_dict` are the
one place that layout is read and written. The fit's own diagnostics (tail parameters, score
quantiles, range-gate details) are kept by name in :attr:`CalibrationReport.fit`.

A report also reads as a mapping of those flat keys (``report["achieved_per_hour"]``), for code
written against the dict it used to be.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from rapt.calibrate.alarms import AlarmRate


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class TailCheck:
    """The tail model's predicted block exceedances at one rate, against those observed."""

    per_hour: float
    threshold: float
    predicted: float
    observed: int


@dataclass(frozen=True)
class EpisodeFalseAlarms:
    """``target_far`` mode: the share of nominal episodes that alarm, with its upper bound."""

    target_far: float
    episodes: int
    alarms: int
    upper_bound: float
    confidence: float
    chosen_on: str
    """``holdout``, or ``calibration (optimistic)`` when no episode was held out."""

    @property
    def achieved(self) -> float:
        return self.alarms / self.episodes if self.episodes else math.nan


@dataclass(frozen=True)
class DeploymentReport:
    """False alarms per hour of a calibration on verified nominal robot logs, cross-validated
    over pieces of the logs (:func:`rapt.robot_io.calibrate_logs.calibrate_from_logs`)."""

    source: str
    segments: int
    chunks: int
    chunk_s: float
    rate: AlarmRate
    target_per_hour: float
    calibration: dict[str, Any] = field(default_factory=dict)
    """The episodes and steps the final calibration was fitted on."""
    warning: str | None = None

    @property
    def minutes(self) -> float:
        return self.rate.hours * 60.0

    @property
    def hours_needed(self) -> float:
        from rapt.calibrate.alarms import exposure_needed

        return exposure_needed(self.target_per_hour, self.rate.confidence)

    def to_dict(self) -> dict[str, Any]:
        out = {
            "source": self.source, "segments": self.segments, "minutes": self.minutes,
            "chunks": self.chunks, "chunk_s": self.chunk_s, "cv_false_alarms": self.rate.events,
            "false_alarms_per_hour": self.rate.per_hour,
            "false_alarms_per_hour_upper": _num(self.rate.upper_bound),
            "confidence": self.rate.confidence, "target_per_hour": self.target_per_hour,
            "hours_needed_for_target": self.hours_needed, "calibration": dict(self.calibration),
            "events_by_gate": dict(self.rate.events_by_gate),
        }  # fmt: skip
        if self.warning:
            out["warning"] = self.warning
        return out

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> DeploymentReport:
        conf = float(d.get("confidence", 0.95))
        rate = AlarmRate(int(d["cv_false_alarms"]), float(d["minutes"]) / 60.0,
                         int(d.get("chunks", 0)), 0, conf,
                         dict(d.get("events_by_gate", {})))  # fmt: skip
        return DeploymentReport(str(d.get("source", "?")), int(d.get("segments", 0)),
                                int(d.get("chunks", 0)), float(d.get("chunk_s", math.nan)), rate,
                                float(d.get("target_per_hour", math.nan)),
                                dict(d.get("calibration", {})), d.get("warning"))  # fmt: skip


_HELD_OUT = ("holdout_episodes", "holdout_hours", "holdout_alarm_events", "holdout_alarm_episodes",
             "achieved_per_hour", "per_hour_upper_bound", "per_hour_confidence",
             "holdout_events_by_gate")  # fmt: skip
_FAR = ("target_far", "far_episodes", "far_alarms", "achieved_far", "far_upper_bound",
        "far_confidence", "far_chosen_on")  # fmt: skip
_TOP = ("mode", "n_episodes", "n_steps", "source", "seconds", "dropped_anomalous",
        "target_per_hour", "hours_needed", "notes", "warning", "adaptation", "deployment",
        "tail_validation")  # fmt: skip


@dataclass(frozen=True)
class CalibrationReport(Mapping):
    """What :func:`rapt.calibrate.fit_calibration` and the commands around it found."""

    mode: str = ""
    n_episodes: int = 0
    """Nominal episodes the thresholds were fitted on."""
    n_steps: int = 0
    """Scored steps of those episodes (after warm-up)."""
    source: str | None = None
    seconds: float | None = None
    """Length of all the nominal data given (fitted and held out)."""
    dropped_anomalous: int = 0
    target_per_hour: float | None = None
    """``per_hour`` mode: the promised false alarms per hour."""
    hours_needed: float | None = None
    """Hours of held-out nominal operation without an alarm that would show the target."""
    held_out: AlarmRate | None = None
    """Alarm events on held-out nominal episodes (``per_hour`` mode)."""
    tail_check: tuple[TailCheck, ...] | None = None
    far: EpisodeFalseAlarms | None = None
    deployment: DeploymentReport | None = None
    adaptation: dict[str, Any] | None = None
    """Adaptation to deployment data (:mod:`rapt.calibrate.adapt`)."""
    notes: tuple[str, ...] = ()
    warning: str | None = None
    fit: dict[str, Any] = field(default_factory=dict)
    """The fit's diagnostics by name (tail parameters, score quantiles, range-gate details)."""

    def with_(self, **changes: Any) -> CalibrationReport:
        """A copy with ``changes`` (a field, or a key of :attr:`fit`)."""
        names = set(self.__dataclass_fields__)
        fit = {**self.fit, **{k: v for k, v in changes.items() if k not in names}}
        return replace(self, **{k: v for k, v in changes.items() if k in names}, fit=fit)

    # ---------------------------------------------------------------- the file's layout
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"mode": self.mode, "n_episodes": self.n_episodes,
                               "n_steps": self.n_steps, **self.fit}  # fmt: skip
        for k in ("source", "seconds", "target_per_hour", "hours_needed", "adaptation",
                  "warning"):  # fmt: skip
            if getattr(self, k) is not None:
                out[k] = getattr(self, k)
        if self.dropped_anomalous or self.source is not None:
            out["dropped_anomalous"] = self.dropped_anomalous
        if self.notes or self.mode == "per_hour":
            out["notes"] = list(self.notes)
        if self.held_out is not None:
            h = self.held_out
            out.update(holdout_episodes=h.episodes, holdout_hours=h.hours,
                       holdout_alarm_events=h.events, holdout_alarm_episodes=h.episodes_alarmed,
                       achieved_per_hour=h.per_hour, per_hour_upper_bound=_num(h.upper_bound),
                       per_hour_confidence=h.confidence,
                       holdout_events_by_gate=dict(h.events_by_gate))  # fmt: skip
        if self.tail_check is not None:
            out["tail_validation"] = [vars(r).copy() for r in self.tail_check]
        if self.far is not None:
            f = self.far
            out.update(target_far=f.target_far, far_episodes=f.episodes, far_alarms=f.alarms,
                       achieved_far=f.achieved, far_upper_bound=f.upper_bound,
                       far_confidence=f.confidence, far_chosen_on=f.chosen_on)  # fmt: skip
        if self.deployment is not None:
            out["deployment"] = self.deployment.to_dict()
        return out

    @staticmethod
    def from_dict(d: Mapping[str, Any] | None) -> CalibrationReport:
        """Read the flat layout (every key optional: older files load too)."""
        if isinstance(d, CalibrationReport):
            return d
        d = dict(d or {})
        held = None
        if "holdout_alarm_events" in d and "holdout_hours" in d:
            held = AlarmRate(int(d["holdout_alarm_events"]), float(d["holdout_hours"]),
                             int(d.get("holdout_episodes", 0)),
                             int(d.get("holdout_alarm_episodes", 0)),
                             float(d.get("per_hour_confidence", 0.95)),
                             dict(d.get("holdout_events_by_gate", {})))  # fmt: skip
        far = None
        if "far_alarms" in d and "far_episodes" in d:
            far = EpisodeFalseAlarms(float(d.get("target_far", math.nan)), int(d["far_episodes"]),
                                     int(d["far_alarms"]), float(d.get("far_upper_bound", 1.0)),
                                     float(d.get("far_confidence", 0.95)),
                                     str(d.get("far_chosen_on", "holdout")))  # fmt: skip
        checks = d.get("tail_validation")
        dep = d.get("deployment")
        opt = lambda k, t: None if d.get(k) is None else t(d[k])  # noqa: E731
        fit = {k: v for k, v in d.items() if k not in (*_TOP, *_HELD_OUT, *_FAR)}
        return CalibrationReport(
            mode=str(d.get("mode", "")), n_episodes=int(d.get("n_episodes", 0)),
            n_steps=int(d.get("n_steps", 0)), source=opt("source", str),
            seconds=opt("seconds", float), dropped_anomalous=int(d.get("dropped_anomalous", 0)),
            target_per_hour=opt("target_per_hour", float),
            hours_needed=opt("hours_needed", float), held_out=held,
            tail_check=None if checks is None else tuple(TailCheck(**r) for r in checks),
            far=far, deployment=None if not dep else DeploymentReport.from_dict(dep),
            adaptation=d.get("adaptation"), notes=tuple(d.get("notes", ())),
            warning=d.get("warning"), fit=fit,
        )  # fmt: skip

    # ---------------------------------------------------------------- read as the flat dict
    def __getitem__(self, key: str) -> Any:
        return self.to_dict()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.to_dict())

    def __len__(self) -> int:
        return len(self.to_dict())

    __hash__ = None  # type: ignore[assignment]


__all__ = ["CalibrationReport", "DeploymentReport", "EpisodeFalseAlarms", "TailCheck"]
