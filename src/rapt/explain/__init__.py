"""Explain a detection: temporal saliency through the recurrent model and an evidence package."""

from rapt.explain.evidence import build_evidence, detect, load_evidence
from rapt.explain.groups import GROUPS, group_of
from rapt.explain.physical import physical_checks
from rapt.explain.saliency import Saliency, SaliencyConfig, integrated_gradients

__all__ = ["GROUPS", "Saliency", "SaliencyConfig", "build_evidence", "detect", "group_of",
           "integrated_gradients", "load_evidence", "physical_checks"]
