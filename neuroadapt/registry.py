"""Registry of named blocks, so configs can say ``plant: {type: wing_rock}``.

Each built-in class or factory registers itself with :func:`register` in its own module.
A config ``type`` may also be an import path ``"package.module:Name"``, which is how a
user's own block plugs in with no edit to neuroadapt.

Kinds: ``plant``, ``network``, ``law_term``, ``projection``, ``controller``, ``reference``,
``ref_model``, ``observer``, ``actuator``.
"""
from __future__ import annotations

import importlib
import inspect
from typing import Callable, Dict

from .errors import ConfigError

KINDS = ("plant", "network", "law_term", "projection", "controller", "reference", "ref_model", "observer",
         "actuator")

_REGISTRY: Dict[str, Dict[str, Callable]] = {k: {} for k in KINDS}


def register(kind: str, name: str):
    """Class/function decorator: make ``obj`` available to configs as ``{type: name}`` under ``kind``."""
    if kind not in _REGISTRY:
        raise ValueError(f"unknown registry kind {kind!r}; kinds: {KINDS}")

    def deco(obj):
        _REGISTRY[kind][name] = obj
        return obj

    return deco


def _load_builtins() -> None:
    # importing the packages runs their @register decorators
    from . import approximators, controllers, laws, plants, reference  # noqa: F401
    for opt in ("observers", "actuators"):
        try:
            importlib.import_module(f"{__package__}.{opt}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__package__}.{opt}":
                raise


def entries(kind: str) -> Dict[str, Callable]:
    """All registered entries of ``kind`` (name -> class or factory)."""
    _load_builtins()
    return dict(_REGISTRY[kind])


def lookup(kind: str, name: str, field: str = "type") -> Callable:
    """The class or factory registered as ``name``, or imported from ``"module:attr"``."""
    if not isinstance(name, str):
        raise ConfigError(field, f"expected a type name (string), got {name!r}")
    if ":" in name:
        mod, _, attr = name.partition(":")
        try:
            obj = getattr(importlib.import_module(mod), attr)
        except (ImportError, AttributeError) as exc:
            raise ConfigError(field, f"cannot import {name!r}: {exc}") from None
        return obj
    _load_builtins()
    table = _REGISTRY[kind]
    if name not in table:
        raise ConfigError(field, f"unknown {kind} type {name!r}; known: {', '.join(sorted(table))} "
                                 f"(or an import path 'module:Name')")
    return table[name]


def parameters(obj: Callable) -> Dict[str, object]:
    """Constructor/factory parameters with their defaults (``inspect.Parameter.empty`` if required)."""
    sig = inspect.signature(obj)
    return {p.name: p.default for p in sig.parameters.values()
            if p.name not in ("self",) and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
