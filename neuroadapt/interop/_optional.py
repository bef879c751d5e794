"""Imports of the optional dependencies, with an error that names the extra to install."""
from __future__ import annotations

import importlib
from types import ModuleType

from ..errors import NeuroadaptError


class MissingDependency(NeuroadaptError, ImportError):
    """An optional dependency is not installed; the message names the ``pip install`` extra."""


def require(module: str, extra: str, purpose: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingDependency` naming ``neuroadapt[extra]``.

    Parameters
    ----------
    module : str
        Import name (``"xarray"``).
    extra : str
        The optional-dependency group of ``pyproject.toml`` that provides it (``"data"``).
    purpose : str
        What needs it, for the message (``"Trajectory.to_xarray"``).
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingDependency(f"{purpose} needs {module!r}, which is not installed: "
                                f"pip install \"neuroadapt[{extra}]\" ({exc})") from None
