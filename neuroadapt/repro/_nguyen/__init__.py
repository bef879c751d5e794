"""Experiments of the Nguyen, Krishnakumar & Boskovic (2008) reproduction (see :mod:`neuroadapt.repro.nguyen2008`)."""
