"""Metrics and margins."""
from .metrics import compute_metrics, hf_fraction

__all__ = ["compute_metrics", "hf_fraction"]
