"""YAML reading and writing for experiment files.

Differences from plain ``yaml.safe_load``, each a :class:`ConfigError` naming the source:

* ``1e-3`` is a float (YAML 1.1, which PyYAML follows, reads it as the string ``"1e-3"``);
* a key given twice in one mapping is an error naming the key, not a silent overwrite;
* a mapping key must be a string (a list or number as a key is refused);
* a file must be UTF-8 text without control characters (tab, newline and carriage return allowed);
* nesting deeper than :data:`MAX_DEPTH` and documents that expand (through ``&anchor`` / ``*alias``)
  to more than :data:`MAX_NODES` values are refused before they are built, so an alias bomb costs
  neither time nor memory.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import ConfigError

#: Deepest nesting of lists and mappings a config may have.
MAX_DEPTH = 64
#: Most values (scalars, lists, mappings) a document may expand to, aliases counted at every use.
MAX_NODES = 1_000_000
#: Largest config file read, bytes.
MAX_BYTES = 16 * 2 ** 20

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
        if not isinstance(key_node, yaml.ScalarNode):
            raise ConfigError("config", f"a mapping key on line {key_node.start_mark.line + 1} is a "
                                        f"{'list' if isinstance(key_node, yaml.SequenceNode) else 'mapping'}; "
                                        f"keys must be names")
        key = loader.construct_object(key_node, deep=deep)
        if not isinstance(key, str):
            raise ConfigError("config", f"mapping key {str(key)[:40]!r} on line {key_node.start_mark.line + 1} is a "
                                        f"{type(key).__name__}; keys must be names (quote it: '{key}')")
        if key in seen:
            raise ConfigError(str(key), f"given twice in one mapping (lines {seen[key] + 1} and "
                                        f"{key_node.start_mark.line + 1})")
        seen[key] = key_node.start_mark.line
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _check_tree(root, source: str) -> None:
    """Refuse a composed document deeper than :data:`MAX_DEPTH` or larger than :data:`MAX_NODES` once
    aliases are expanded (linear time: a shared node's expanded size is computed once)."""
    size: dict = {}
    depth: dict = {}
    stack = [(root, False)]
    while stack:  # iterative post-order, so a deep document cannot exhaust the Python stack
        node, done = stack.pop()
        key = id(node)
        if key in size:
            continue
        children = []
        if isinstance(node, yaml.SequenceNode):
            children = list(node.value)
        elif isinstance(node, yaml.MappingNode):
            children = [n for kv in node.value for n in kv]
        if not done:
            stack.append((node, True))
            stack.extend((c, False) for c in children if id(c) not in size)
            continue
        size[key] = 1 + sum(size.get(id(c), 1) for c in children)
        depth[key] = 1 + max((depth.get(id(c), 1) for c in children), default=0)
        if depth[key] > MAX_DEPTH:
            raise ConfigError(source, f"nesting deeper than {MAX_DEPTH} levels (line {node.start_mark.line + 1})")
        if size[key] > MAX_NODES:
            raise ConfigError(source, f"expands to more than {MAX_NODES:,} values (through &anchors and *aliases?); "
                                      f"refusing to build it")


def loads(text: str, source: str = "<string>") -> Any:
    """Parse YAML text; syntax errors become :class:`ConfigError` naming ``source`` and the line."""
    for i, line in enumerate(text.splitlines()):
        bad = next((c for c in line if (ord(c) < 32 and c not in "\t\r") or ord(c) == 127), None)
        if bad is not None:
            raise ConfigError(source, f"control character {bad!r} on line {i + 1}: not a text config file")
    loader = _Loader(text)
    try:
        try:
            node = loader.get_single_node()
        except RecursionError:
            raise ConfigError(source, f"nesting too deep to read (more than {MAX_DEPTH} levels)") from None
        if node is None:
            return None
        _check_tree(node, source)
        return loader.construct_document(node)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark is not None else "unknown position"
        raise ConfigError(source, f"YAML syntax error at {where}: {exc.problem}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(source, f"not a YAML document: {str(exc).splitlines()[0] if str(exc) else exc}") from None
    finally:
        loader.dispose()


def read(path) -> Any:
    """Read a YAML file (see :func:`loads`)."""
    p = Path(path)
    try:
        if p.is_dir():
            raise ConfigError(str(path), "is a directory, not a config file")
        with open(p, "rb") as fh:
            data = fh.read(MAX_BYTES + 1)
    except OSError as exc:
        raise ConfigError(str(path), f"cannot read config file: {exc.strerror or exc}") from None
    if len(data) > MAX_BYTES:
        raise ConfigError(str(path), f"is larger than {MAX_BYTES // 2 ** 20} MiB; not a config file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise ConfigError(str(path), f"is not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line})") from None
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
