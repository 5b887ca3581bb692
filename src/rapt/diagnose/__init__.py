"""Diagnose a detection: ranked root causes over a taxonomy, by a provider or offline rules."""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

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

__all__ = ["DEFAULT_TAXONOMY", "PROVIDERS", "SIM_FAULT_TO_CAUSE", "Cause", "Provider",
           "ProviderError", "build_prompt", "diagnose", "diagnose_async", "load_taxonomy",
           "make_provider", "offline_rank", "parse_ranking"]

_POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rapt-diagnose")


def diagnose(evidence: dict[str, Any], provider: Provider | None = None,
             taxonomy: list[Cause] | None = None, images: list | None = None) -> dict[str, Any]:
    """Ranked top-3 causes. ``provider`` None runs the offline rules; a provider that fails or
    answers nothing parseable falls back to them, and the result says so."""
    taxonomy = taxonomy or DEFAULT_TAXONOMY
    result: dict[str, Any] = {"provider": "offline", "ranking": [], "notes": []}
    if provider is not None:
        result["provider"] = provider.name
        prompt = build_prompt(evidence, taxonomy)
        try:
            text = provider.complete(prompt, list(images or []))
            result["raw_answer"] = text
            result["ranking"] = parse_ranking(text, taxonomy)
        except ProviderError as exc:
            result["notes"].append(f"provider failed: {exc}")
        if not result["ranking"]:
            if provider.name != "none":
                result["notes"].append("no parseable ranking; offline rules used instead")
            result["fallback"] = "offline"
    if not result["ranking"]:
        result["ranking"] = offline_rank(evidence, taxonomy)
    return result


def diagnose_async(evidence: dict[str, Any], provider: Provider | None = None,
                   taxonomy: list[Cause] | None = None, images: list | None = None) -> Future:
    """:func:`diagnose` on a background thread, so a control loop never waits on a model."""
    return _POOL.submit(diagnose, evidence, provider, taxonomy, images)
