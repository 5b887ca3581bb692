"""The rubric and the learned classifier combined: a confident physical check is not overruled.

The learned classifier ranks by patterns of its training library; off that library (another
monitor, another simulator, a real robot) it can put a cause first that a direct physical check
contradicts. Some rubric evidence is not a pattern but a broken physical relation: a reading that
repeats exactly (no live sensor does), a sensor vector replayed from a few steps earlier, the
gravity direction turning with no rotation on the gyro, a gyro that reports a scaled or offset
rate, joints that follow their targets later than before. Where such a check names the rubric's
top cause, and the rubric's lead over its runner-up clears :attr:`CombineConfig.margin`, that cause
goes first ("the physical check decided") and the classifier's ranking follows without it.
Otherwise the classifier's ranking stands unchanged ("the classifier decided"). The decision
carries its reason either way.

Nothing here is fitted to labels beyond the two thresholds, which were chosen on a validation
library (docs/explain.md, "Rubric and model combined").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from rapt.errors import ConfigError

Scores = Mapping[str, tuple[float, Sequence[str]]]
"""Cause key -> (score, reasons), as :func:`rapt.diagnose.offline.offline_scores` returns."""

VETO_CAUSES = ("frozen_sensor", "observation_latency", "imu_frame", "sensor_scaling",
               "sensor_bias", "action_latency")  # fmt: skip
"""Causes a direct physical check can name (:func:`rapt.diagnose.offline.direct_check_scores`):
frozen or replayed readings, an IMU frame jump, a scaled or offset gyro, a slower loop."""


@dataclass(frozen=True)
class CombineConfig:
    """When the rubric's top cause replaces the classifier's first place."""

    margin: float = 2.0
    """Lead of the rubric's top cause over its runner-up (rubric points) needed to decide.
    Chosen on the validation library (docs/explain.md); 0 lets every eligible check decide."""
    min_check: float = 4.0
    """Weight the direct physical checks alone must give that cause (a frozen or replayed stream
    scores 6, an IMU frame jump 5, a scaled or offset gyro 4, a lag change of 2.5 steps 3)."""
    veto_causes: tuple[str, ...] = field(default=VETO_CAUSES)
    """Causes the checks may decide; any other rubric top cause leaves the classifier's ranking."""

    def __post_init__(self) -> None:
        if self.margin < 0:
            raise ConfigError(f"margin={self.margin}; must be >= 0 (rubric points, e.g. 2.0)")
        if self.min_check <= 0:
            raise ConfigError(f"min_check={self.min_check}; must be > 0 (e.g. 4.0)")


DEFAULT_COMBINE = CombineConfig()
"""The combination :func:`rapt.diagnose.diagnose` uses by default."""


@dataclass
class Decision:
    """The combined order of cause keys and who decided its first place, and why."""

    keys: list[str]
    decided_by: str
    """``"physical check"`` (the rubric's checked cause went first) or ``"classifier"``."""
    reason: str
    rubric_top: str | None = None
    lead: float = 0.0
    """The rubric's top score minus its runner-up's."""
    check: float = 0.0
    """The direct checks' weight behind the rubric's top cause."""
    check_reasons: list[str] = field(default_factory=list)
    classifier_top: str | None = None

    @property
    def changed(self) -> bool:
        """True when the physical check put another cause above the classifier's first."""
        return self.decided_by == "physical check" and self.keys[0] != self.classifier_top

    def as_dict(self) -> dict[str, Any]:
        return {"decided_by": self.decided_by, "reason": self.reason,
                "rubric_top": self.rubric_top, "rubric_lead": round(self.lead, 3),
                "check_weight": round(self.check, 3), "classifier_top": self.classifier_top}  # fmt: skip


def rubric_order(rubric: Scores, order: Sequence[str] | None = None) -> list[str]:
    """The rubric's keys best first; ties broken by ``order`` (taxonomy order), as
    :func:`rapt.diagnose.offline.offline_rank` does."""
    keys = list(order) if order is not None else list(rubric)
    pos = {k: i for i, k in enumerate(keys)}
    return sorted((k for k in keys if k in rubric), key=lambda k: (-float(rubric[k][0]), pos[k]))


def combine(
    classifier: Sequence[str],
    rubric: Scores,
    direct: Scores,
    cfg: CombineConfig | None = None,
    order: Sequence[str] | None = None,
    known: Sequence[str] | None = None,
) -> Decision:
    """Combine the classifier's ranking (keys, best first) with the rubric's scores and the
    direct checks' scores. ``order``: the taxonomy's key order (ties); ``known``: the keys a
    ranking may hold (a cause outside it is never inserted)."""
    cfg = cfg or DEFAULT_COMBINE
    ranked = rubric_order(rubric, order)
    if known is not None:
        ranked = [k for k in ranked if k in set(known)]
    clf = list(classifier)
    if not ranked:
        return Decision(clf, "classifier", "the classifier decided: the rubric scored nothing",
                        classifier_top=clf[0] if clf else None)
    top = ranked[0]
    lead = float(rubric[top][0]) - (float(rubric[ranked[1]][0]) if len(ranked) > 1 else 0.0)
    check, why = (float(direct[top][0]), list(direct[top][1])) if top in direct else (0.0, [])
    d = Decision(clf, "classifier", "", top, lead, check, why, clf[0] if clf else None)
    if top not in cfg.veto_causes:
        d.reason = f"the classifier decided: the rubric's top cause {top} has no direct physical check"
    elif check < cfg.min_check:
        d.reason = (f"the classifier decided: the physical checks give the rubric's top cause {top} "
                    f"{check:.1f} < {cfg.min_check:g}")  # fmt: skip
    elif lead < cfg.margin:
        d.reason = (f"the classifier decided: the rubric's lead for {top} is {lead:.1f} < "
                    f"{cfg.margin:g}")  # fmt: skip
    else:
        d.decided_by = "physical check"
        d.keys = [top] + [k for k in clf if k != top]
        evidence = "; ".join(why[:2])
        if clf and clf[0] == top:
            d.reason = f"the classifier and the physical check agree on {top}: {evidence}"
        else:
            place = f"placed it #{clf.index(top) + 1}" if top in clf else "does not know it"
            d.reason = (f"the physical check decided {top} (rubric lead {lead:.1f} >= "
                        f"{cfg.margin:g}; the classifier {place}): {evidence}")  # fmt: skip
    return d


def combined_rank(evidence: dict[str, Any], model: Any, taxonomy: list | None = None,
                  top: int = 3, cfg: CombineConfig | None = None
                  ) -> tuple[list[dict[str, Any]], Decision]:  # fmt: skip
    """The classifier's ranking of ``evidence`` (:func:`rapt.diagnose.classifier_rank`) combined
    with the rubric's: the ``top`` causes (each with ``probability``, ``reasoning`` and
    ``decided_by``) and the :class:`Decision`."""
    from rapt.diagnose import classifier_rank
    from rapt.diagnose.features import READS
    from rapt.diagnose.offline import direct_check_scores, offline_scores
    from rapt.diagnose.taxonomy import DEFAULT_TAXONOMY

    taxonomy = taxonomy or DEFAULT_TAXONOMY
    ev = {k: evidence[k] for k in READS if k in evidence}  # what the features read, no labels
    ev.setdefault("checks", {})
    ev.setdefault("signatures", [])
    full = classifier_rank(evidence, model, taxonomy, top=len(model.classes))
    by_key = {r["key"]: r for r in full}
    direct = direct_check_scores(ev)
    d = combine([r["key"] for r in full], offline_scores(ev), direct, cfg,
                order=[c.key for c in taxonomy], known=[c.key for c in taxonomy])  # fmt: skip
    out = []
    for k in d.keys[:top]:
        if k in by_key:
            r = dict(by_key[k])
        else:  # a cause the classifier does not know
            c = next(c for c in taxonomy if c.key == k)
            r = {"id": c.id, "key": c.key, "name": c.name, "probability": 0.0, "reasoning": ""}
        r["decided_by"] = "classifier"
        if k == d.keys[0] and d.decided_by == "physical check":
            r["decided_by"] = "physical check"
            r["reasoning"] = "; ".join([*d.check_reasons, r["reasoning"]]).strip("; ")
        out.append(r)
    return out, d
