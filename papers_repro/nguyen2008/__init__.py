"""Reproduction of Nguyen, Krishnakumar & Boskovic (2008), optimal control modification.

``neuroadapt reproduce nguyen2008`` calls :func:`run` (``run(quick, out_dir, progress) -> list[Claim]``,
in :mod:`.claims`); ``run.py`` is the script, ``REPORT.md`` the report.
"""
from .claims import run

__all__ = ["run"]
