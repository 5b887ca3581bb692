"""Explain a detection: temporal saliency through the recurrent model and an evidence package."""

from rapt.explain.evidence import build_evidence, detect, load_evidence
from rapt.explain.groups import BODY_PARTS, body_part
from rapt.explain.physical import physical_checks
from rapt.explain.saliency import Saliency, SaliencyConfig, integrated_gradients

__all__ = ["BODY_PARTS", "Saliency", "SaliencyConfig", "body_part", "build_evidence", "detect",
           "integrated_gradients", "load_evidence", "physical_checks"]
