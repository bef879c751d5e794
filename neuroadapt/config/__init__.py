"""Experiment files: YAML configs naming registry entries, resolved and built into closed loops.

>>> from neuroadapt.config import build, resolve, dump
>>> cfg = resolve("configs/wingrock_sigma.yaml")      # every default filled, batch size worked out
>>> loop, sim_kwargs = build(cfg)
>>> result = loop.simulate(**sim_kwargs)

or, resolved and built once with the run options as checked spec objects:

>>> from neuroadapt.config import prepare
>>> exp = prepare("configs/wingrock_sigma.yaml")
>>> result = exp.run()

The format (sections ``plant``, ``network``, ``law``, ``controller``, ``reference``, ``ref_model``,
``observer``, ``actuators``, ``sim``) is documented in ``docs/config.md``.
"""
from ..errors import BuildError, ConfigError
from ._yaml import dumps, loads, read
from .core import (SECTIONS, Experiment, build, build_resolved, dump, import_object, load, metrics_kwargs, prepare,
                   resolve, run_specs, sim_kwargs)

__all__ = ["prepare", "Experiment", "build", "build_resolved", "run_specs", "resolve", "load", "dump", "dumps", "loads", "read", "sim_kwargs", "metrics_kwargs",
           "import_object", "SECTIONS", "ConfigError", "BuildError"]
