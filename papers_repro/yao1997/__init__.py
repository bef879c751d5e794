"""Reproduction of Yao & Tomizuka (1997), adaptive robust control of semi-strict-feedback systems.

``neuroadapt reproduce yao1997`` calls :func:`run` (``run(quick, out_dir, progress) -> list[Claim]``,
in :mod:`.claims`); ``run.py`` is the script, ``REPORT.md`` the report.
Importing the package registers the paper's blocks (:mod:`.blocks`) under their config names.
"""
from . import blocks  # noqa: F401  (registers the blocks)
from .claims import run

__all__ = ["run"]
