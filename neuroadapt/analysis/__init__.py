"""Metrics, adaptation health and margins."""
from .health import adaptation_health, health_metrics, window_excitation
from .metrics import compute_metrics, hf_fraction

__all__ = ["compute_metrics", "hf_fraction", "adaptation_health", "health_metrics", "window_excitation"]
