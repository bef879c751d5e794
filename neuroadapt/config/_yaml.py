"""YAML reading and writing for experiment files.

Two differences from plain ``yaml.safe_load``:

* ``1e-3`` is a float (YAML 1.1, which PyYAML follows, reads it as the string ``"1e-3"``);
* a key given twice in one mapping is an error naming the key, not a silent overwrite.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import ConfigError

_FLOAT = re.compile(r"""^(?:
     [-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X)


class _Loader(yaml.SafeLoader):
    """Safe loader with scientific-notation floats and duplicate-key detection."""


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


def _construct_mapping(loader, node, deep=False):
    loader.flatten_mapping(node)
    seen = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise ConfigError(str(key), f"given twice in one mapping (lines {seen[key] + 1} and "
                                        f"{key_node.start_mark.line + 1})")
        seen[key] = key_node.start_mark.line
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def loads(text: str, source: str = "<string>") -> Any:
    """Parse YAML text; syntax errors become :class:`ConfigError` naming ``source`` and the line."""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark is not None else "unknown position"
        raise ConfigError(source, f"YAML syntax error at {where}: {exc.problem}") from None


def read(path) -> Any:
    """Read a YAML file (see :func:`loads`)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(str(path), f"cannot read config file: {exc.strerror or exc}") from None
    return loads(text, str(path))


def plain(value: Any) -> Any:
    """``value`` as plain YAML-safe Python (tuples -> lists, tensors/arrays -> nested lists)."""
    try:
        import torch

        if isinstance(value, torch.Tensor):
            return plain(value.detach().cpu().tolist())
    except ImportError:  # pragma: no cover
        pass
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return plain(value.item())
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, float) and math.isnan(value):
        return float("nan")
    return value


class _Dumper(yaml.SafeDumper):
    pass


def _repr_list(dumper, data):
    # leaf lists (of scalars or of scalar lists) in flow style: A_m: [[0.0, 1.0], [-1.0, -1.414]]
    def leafy(v, depth=0):
        if isinstance(v, list):
            return depth < 3 and all(leafy(x, depth + 1) for x in v)
        return not isinstance(v, dict)

    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=leafy(data))


_Dumper.add_representer(list, _repr_list)


def dumps(obj: Any) -> str:
    """YAML text of ``obj`` with keys in insertion order and leaf lists in flow style."""
    return yaml.dump(plain(obj), Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=100)
