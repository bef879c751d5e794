"""Exceptions raised by neuroadapt.

Every error that comes from user input names the offending field and value, so a
message read without the config beside it still says what to fix.
"""
from __future__ import annotations


class NeuroadaptError(Exception):
    """Base class of every neuroadapt error."""


class ConfigError(NeuroadaptError, ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range.

    Parameters
    ----------
    field : str
        Dotted path of the offending field (``"law.Gamma"``, ``"plant.type"``).
    message : str
        What is wrong with it; the value should be quoted in the message.
    """

    def __init__(self, field: str, message: str):
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}")

    def __reduce__(self):  # picklable across processes (studies, worker pools)
        return (type(self), (self.field, self.message))


class BuildError(NeuroadaptError, ValueError):
    """The blocks of a closed loop do not fit together (shapes, missing signals)."""
