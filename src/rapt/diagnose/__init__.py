"""Diagnose a detection: ranked root causes over a taxonomy.

Who ranks, in order of preference:

* a language model (``provider``), given the evidence and the classifier's ranking, constrained to
  answer in :func:`rapt.diagnose.constrained.answer_schema`; a failure falls back below;
* the learned classifier (:mod:`rapt.diagnose.classifier`): the shipped model
  (:data:`DEFAULT_MODEL`) when present and scikit-learn + skops are installed, or ``model=PATH``;
  combined by default with the rubric's direct physical checks (:mod:`rapt.diagnose.combine`): a
  confident frozen / replayed / IMU / lag check puts its cause first, the classifier ranks the rest;
* the offline rubric (:func:`offline_rank`), hand-written physics-of-failure rules: the
  explainable fallback, and a feature of the classifier.

Whenever a physical check could not run for lack of a declared channel role, the result says
``confidence: reduced`` and which checks and roles were missing.
"""

from __future__ import annotations

import threading
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

from rapt.diagnose.combine import DEFAULT_COMBINE, CombineConfig, combined_rank
from rapt.diagnose.offline import offline_rank
from rapt.diagnose.providers import (
    PROVIDERS,
    Provider,
    ProviderError,
    build_prompt,
    make_provider,
    parse_ranking,
)
from rapt.diagnose.taxonomy import DEFAULT_TAXONOMY, SIM_FAULT_TO_CAUSE, Cause, load_taxonomy

__all__ = ["DEFAULT_COMBINE", "DEFAULT_MODEL", "DEFAULT_TAXONOMY", "PROVIDERS",
           "SIM_FAULT_TO_CAUSE", "Cause", "CombineConfig", "Provider", "ProviderError",
           "build_prompt", "classifier_rank", "combined_rank", "diagnose", "diagnose_async",
           "load_taxonomy", "make_provider", "offline_rank", "parse_ranking"]

DEFAULT_MODEL = Path(__file__).parent / "models" / "g1-v2"
"""The shipped diagnosis model (trained on the G1 fault library, see docs/explain.md)."""

_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()
_MODELS: dict[str, Any] = {}


def _pool() -> ThreadPoolExecutor:
    """The single diagnosis worker thread, started on first use (never at import)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rapt-diagnose")
        return _POOL


def _load_model(model: str | Path | None) -> tuple[Any, str | None]:
    """(model or None, note). ``"default"`` quietly uses the shipped model when it can."""
    if model is None or model == "none":
        return None, None
    path = DEFAULT_MODEL if model == "default" else Path(model)
    if model == "default" and not (path / "manifest.json").exists():
        return None, None
    key = str(path.resolve())
    if key not in _MODELS:
        from rapt.diagnose.classifier import DiagnosisModel
        from rapt.errors import MissingDependencyError

        try:
            _MODELS[key] = DiagnosisModel.load(path)
        except MissingDependencyError as exc:
            if model != "default":
                raise
            return None, f"learned classifier not used ({exc})"
    return _MODELS[key], None


def classifier_rank(evidence: dict[str, Any], model: Any, taxonomy: list[Cause] | None = None,
                    top: int = 3) -> list[dict[str, Any]]:
    """The learned model's ``top`` causes: ``{"id", "key", "name", "probability", "reasoning"}``;
    the reasons are the features that point most at each cause, then the rubric's reasons."""
    from rapt.diagnose.features import evidence_features
    from rapt.diagnose.offline import offline_scores

    taxonomy = taxonomy or DEFAULT_TAXONOMY
    by_key = {c.key: c for c in taxonomy}
    rubric = offline_scores(evidence)
    out = []
    for key, p, why in model.rank(evidence_features(evidence), top=len(model.classes)):
        c = by_key.get(key)
        if c is None:
            continue
        rules = [r for r in rubric.get(key, (0.0, []))[1]][:2]
        out.append({"id": c.id, "key": c.key, "name": c.name, "probability": round(p, 4),
                    "reasoning": "; ".join(why + rules) or "no distinctive feature"})  # fmt: skip
        if len(out) == top:
            break
    return out


def _confidence(evidence: dict[str, Any]) -> list[str]:
    roles = (evidence.get("checks") or {}).get("roles") or {}
    return [f"confidence reduced: check '{k}' could not run ({why})"
            for k, why in (roles.get("not_run") or {}).items()]  # fmt: skip


def diagnose(evidence: dict[str, Any], provider: Provider | None = None,
             taxonomy: list[Cause] | None = None, images: list | None = None,
             model: str | Path | None = "default",
             combine: CombineConfig | None = DEFAULT_COMBINE) -> dict[str, Any]:
    """Ranked top-3 causes (see the module docstring for who ranks). ``model``: ``"default"``
    (the shipped classifier when usable), a model directory, or None for the rubric only.
    ``combine``: how a confident physical check overrides the classifier's first place
    (:class:`CombineConfig`; None: the classifier's ranking alone). With a classifier the result
    holds ``combination``: who decided the first place and why."""
    taxonomy = taxonomy or DEFAULT_TAXONOMY
    result: dict[str, Any] = {"provider": "offline", "ranking": [], "notes": []}
    clf, note = _load_model(model)
    if note:
        result["notes"].append(note)
    base: list[dict[str, Any]] = []
    if clf is not None and combine is not None:
        base, decision = combined_rank(evidence, clf, taxonomy, cfg=combine)
        result["combination"] = decision.as_dict()
    elif clf is not None:
        base = classifier_rank(evidence, clf, taxonomy)
    result["classifier"] = "learned" if base else "rubric"
    if not base:
        base = offline_rank(evidence, taxonomy)
    if provider is not None:
        result["provider"] = provider.name
        prompt = build_prompt(evidence, taxonomy, base)
        try:
            text = provider.complete(prompt, list(images or []))
            result["raw_answer"] = text
            result["ranking"] = parse_ranking(text, taxonomy)
        except ProviderError as exc:
            result["notes"].append(f"provider failed: {exc}")
        if not result["ranking"]:
            if provider.name != "none":
                result["notes"].append(f"no parseable ranking; the {result['classifier']} "
                                       "classifier's ranking is used instead")  # fmt: skip
            result["fallback"] = result["classifier"]
        elif len(result["ranking"]) < 3:  # a repeated key: fill from the classifier
            seen = {r["key"] for r in result["ranking"]}
            result["ranking"] += [r for r in base if r["key"] not in seen][: 3 - len(result["ranking"])]
    if not result["ranking"]:
        result["ranking"] = base
    reduced = _confidence(evidence)
    result["confidence"] = "reduced" if reduced else "normal"
    result["notes"] += reduced
    return result


def diagnose_async(evidence: dict[str, Any], provider: Provider | None = None,
                   taxonomy: list[Cause] | None = None, images: list | None = None,
                   model: str | Path | None = "default",
                   combine: CombineConfig | None = DEFAULT_COMBINE) -> Future:
    """:func:`diagnose` on a background thread, so a control loop never waits on a model."""
    return _pool().submit(diagnose, evidence, provider, taxonomy, images, model, combine)
