"""Matplotlib figures of runs (Agg canvas; no display needed, pyplot's state untouched).

>>> from neuroadapt.viz import plot_run, run_title, member_labels, save
>>> fig = plot_run(result.trajectory, title=run_title(cfg), labels=member_labels(cfg), metrics=result.metrics())
>>> save(fig, "run.png")
"""
from .figures import (brief, figures_for_run, law_summary, member_labels, plot_control_comparison, plot_health,
                      plot_run, run_title, save)
from .study import figures_for_study, plot_bands, plot_heatmap, plot_metric_vs_key, plot_study_summary

__all__ = ["plot_run", "plot_control_comparison", "run_title", "member_labels", "law_summary", "brief", "save",
           "figures_for_run", "plot_health", "plot_bands", "plot_metric_vs_key", "plot_heatmap", "plot_study_summary",
           "figures_for_study"]
