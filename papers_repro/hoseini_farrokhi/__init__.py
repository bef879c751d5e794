"""Reproduction of Hoseini & Farrokhi, neuro-adaptive output feedback of non-minimum-phase systems.

``neuroadapt reproduce hoseini_farrokhi`` calls :func:`run` (``run(quick, out_dir, progress) -> list[Claim]``,
in :mod:`.claims`); ``run.py`` is the script, ``REPORT.md`` the report.
Importing the package registers the paper's blocks (:mod:`.blocks`) under their config names.
"""
from . import blocks  # noqa: F401  (registers the blocks)
from .claims import run

__all__ = ["run"]
