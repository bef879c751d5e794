"""Experiment files -> resolved configs -> closed loops.

A config is a mapping of sections.  Block sections name a registry entry by ``type``
(or an import path ``"package.module:Name"``) and give its constructor's keyword
arguments; the keys are checked against the constructor's signature, so an unknown
key, a missing required key and a value of the wrong kind are :class:`ConfigError`\\ s
naming the dotted key (``law.terms[1].sigma``) and the value.

:func:`resolve` returns the *resolved* config: every default filled in from the
constructors' signatures, the batch size worked out, plain YAML-safe values only.
Writing it with :func:`dump` and reading it back gives the same run.
:func:`build` turns a config (raw or resolved) into ``(ClosedLoop, sim_kwargs)``.

The format is documented section by section in ``docs/config.md``.
"""
from __future__ import annotations

import copy
import importlib
import inspect
import math
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple

import numpy as np

from .. import registry
from ..errors import BuildError, ConfigError
from . import _yaml

#: Top-level sections, in the order the resolved config lists them.
SECTIONS = ("name", "description", "plant", "network", "law", "controller", "reference", "ref_model",
            "observer", "actuators", "sim")

#: Block sections: section -> registry kind.
BLOCK_KINDS = {"plant": "plant", "network": "network", "controller": "controller", "reference": "reference",
               "ref_model": "ref_model", "observer": "observer"}

#: Law keys (the signature of :class:`~neuroadapt.laws.AdaptiveLaw`) and the config-level defaults.
LAW_DEFAULT_TERMS = [{"type": "gradient"}]

_EMPTY = inspect.Parameter.empty

#: Law-term parameters that may hold one value per batch member.
PER_MEMBER_TERM_KEYS = ("sigma", "mu", "nu")


# ---------------------------------------------------------------------------- small helpers
def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_numeric_array(v) -> bool:
    if _is_number(v):
        return True
    if isinstance(v, (list, tuple)):
        return all(_is_numeric_array(x) for x in v)
    return False


def _show(v) -> str:
    s = repr(v)
    return s if len(s) <= 80 else s[:77] + "..."


def _kind_of(v) -> str:
    return {dict: "mapping", list: "list", str: "string", bool: "bool", int: "integer", float: "number",
            type(None): "null"}.get(type(v), type(v).__name__)


def _ann_kind(ann) -> Optional[str]:
    """What an annotation asks for: bool, int, float, str, array, callable, or None (no opinion)."""
    if ann is _EMPTY:
        return None
    if isinstance(ann, type):
        return {bool: "bool", int: "int", float: "float", str: "str"}.get(ann)
    s = str(ann).replace(" ", "")
    if s.startswith("Optional[") and s.endswith("]"):
        s = s[len("Optional["):-1]
    parts = [p for p in s.split("|") if p not in ("None", "NoneType")]
    if any("Callable" in p for p in parts):
        return "callable"
    if parts and all(p in ("float", "int") for p in parts):
        return "float" if "float" in parts else "int"
    if parts == ["bool"]:
        return "bool"
    if parts == ["str"]:
        return "str"
    seq = [p.split("[")[0] in ("Sequence", "list", "List", "tuple", "Tuple") for p in parts]
    if parts and all(seq):
        return "list"
    if parts and all(q or p in ("float", "int") for p, q in zip(parts, seq)):
        return "array"
    return None


def _allows_none(ann, default) -> bool:
    return default is None or "None" in str(ann) or "Optional" in str(ann)


def check_value(field: str, value: Any, ann=_EMPTY, default=_EMPTY) -> None:
    """Raise ``ConfigError(field)`` unless ``value`` has the kind the annotation (or, failing that,
    the default) asks for.  Numbers with an unannotated numeric default may also be lists (one
    value per batch member, or a vector)."""
    if value is None:
        if _allows_none(ann, default) or default is _EMPTY:
            return
        raise ConfigError(field, f"must not be null (default {_show(_yaml.plain(default))})")
    kind = _ann_kind(ann)
    if kind is None:
        if isinstance(default, bool):
            kind = "bool"
        elif _is_number(default) or isinstance(default, (tuple, list)):
            kind = "array"
        elif isinstance(default, str):
            kind = "str"
    if kind == "bool" and not isinstance(value, bool):
        raise ConfigError(field, f"expected true or false, got {_show(value)} ({_kind_of(value)})")
    if kind == "int" and not (isinstance(value, int) and not isinstance(value, bool)):
        raise ConfigError(field, f"expected an integer, got {_show(value)} ({_kind_of(value)})")
    if kind == "float" and not _is_number(value):
        raise ConfigError(field, f"expected a number, got {_show(value)} ({_kind_of(value)})")
    if kind == "str" and not isinstance(value, str):
        raise ConfigError(field, f"expected a string, got {_show(value)} ({_kind_of(value)})")
    if kind == "array" and not _is_numeric_array(value):
        raise ConfigError(field, f"expected a number or a (nested) list of numbers, got {_show(value)} "
                                 f"({_kind_of(value)})")
    if kind == "list" and not (isinstance(value, list) and _is_numeric_array(value)):
        raise ConfigError(field, f"expected a list of numbers, got {_show(value)} ({_kind_of(value)})")
    if kind == "callable" and not (isinstance(value, str) and ":" in value):
        raise ConfigError(field, f"expected an import path 'module:function', got {_show(value)}")


def _signature(obj: Callable) -> Tuple[Dict[str, inspect.Parameter], bool]:
    """Keyword parameters of a class/factory and whether it also takes ``**kwargs``."""
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return {}, True
    params = {p.name: p for p in sig.parameters.values()
              if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
    var_kw = any(p.kind == p.VAR_KEYWORD for p in sig.parameters.values())
    return params, var_kw


def describe_entry(obj: Callable) -> str:
    """The first sentence of an entry's docstring as plain text (for ``neuroadapt list``)."""
    import re

    doc = inspect.getdoc(obj) or ""
    para = " ".join(doc.strip().split("\n\n")[0].split())
    para = re.sub(r":(?:class|func|meth|mod|attr):`~?([\w.]+)`", lambda m: m.group(1).rsplit(".", 1)[-1], para)
    para = para.replace("``", "").replace("::", ":")
    m = re.search(r"(?<=[a-z0-9)\]`'*][.])\s(?=[A-Z])", para)
    return para[:m.start()] if m else para


def import_object(path: str, field: str) -> Any:
    """The object named by ``"package.module:attr"`` (dotted attributes allowed after the colon)."""
    mod, _, attr = path.partition(":")
    if not mod or not attr:
        raise ConfigError(field, f"expected an import path 'module:name', got {path!r}")
    try:
        obj = importlib.import_module(mod)
    except ImportError as exc:
        raise ConfigError(field, f"cannot import module {mod!r} of {path!r}: {exc}") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ConfigError(field, f"module {mod!r} has no attribute {attr!r} (from {path!r})") from None
    return obj


# ---------------------------------------------------------------------------- resolution
def _as_mapping(spec, path: str, shorthand_type: bool = False) -> dict:
    if shorthand_type and isinstance(spec, str):
        return {"type": spec}
    if not isinstance(spec, Mapping):
        raise ConfigError(path, f"expected a mapping like {{type: ..., ...}}, got {_show(spec)} ({_kind_of(spec)})")
    for k in spec:
        if not isinstance(k, str):
            raise ConfigError(path, f"keys must be strings, got {_show(k)}")
    return dict(spec)


def _resolve_block(kind: str, spec, path: str, injected: Tuple[str, ...] = ()) -> dict:
    """Check a block spec against its constructor and fill in the defaults."""
    spec = _as_mapping(spec, path, shorthand_type=True)
    if "type" not in spec:
        known = ", ".join(sorted(registry.entries(kind)))
        raise ConfigError(f"{path}.type", f"missing; known {kind} types: {known or 'none registered'} "
                                          f"(or an import path 'module:Name')")
    tname = spec["type"]
    obj = registry.lookup(kind, tname, field=f"{path}.type")
    params, var_kw = _signature(obj)
    out = {"type": tname}
    for k in spec:
        if k == "type":
            continue
        if k in injected and k in params:
            raise ConfigError(f"{path}.{k}", f"is set by the loop from the top-level '{k}' section; "
                                             f"remove it here")
        if k not in params and not var_kw:
            allowed = ", ".join(n for n in params if n not in injected) or "none"
            raise ConfigError(f"{path}.{k}", f"unknown key for {kind} {tname!r} (value {_show(spec[k])}); "
                                             f"{tname!r} takes: {allowed}")
    for name, p in params.items():
        if name in injected:
            continue
        if name in spec and _nested(spec[name]) and _ann_kind(p.annotation) is None:
            out[name] = _map_nested(spec[name], f"{path}.{name}",
                                    lambda v, f: _resolve_block(kind, v, f, injected))
        elif name in spec:
            check_value(f"{path}.{name}", spec[name], p.annotation, p.default)
            out[name] = copy.deepcopy(spec[name])
        elif p.default is _EMPTY:
            raise ConfigError(f"{path}.{name}", f"required by {kind} {tname!r} but not given")
        else:
            d = _yaml.plain(p.default)
            if _is_yaml_safe(d):
                out[name] = d
    for k in spec:  # extra keys accepted by **kwargs
        if k not in out and k != "type" and k not in params:
            out[k] = copy.deepcopy(spec[k])
    return out


def _is_block_spec(v) -> bool:
    return isinstance(v, Mapping) and "type" in v and isinstance(v["type"], str)


def _nested(v) -> Optional[str]:
    """Whether a parameter value is itself a block spec (``{type: ...}``), a list of them, or a mapping
    of names to them (for example the members of an observer bank)."""
    if _is_block_spec(v):
        return "block"
    if isinstance(v, list) and v and all(_is_block_spec(x) for x in v):
        return "list"
    if isinstance(v, Mapping) and v and all(_is_block_spec(x) for x in v.values()):
        return "dict"
    return None


def _map_nested(v, path: str, fn):
    shape = _nested(v)
    if shape == "block":
        return fn(v, path)
    if shape == "list":
        return [fn(x, f"{path}[{i}]") for i, x in enumerate(v)]
    return {str(k): fn(x, f"{path}.{k}") for k, x in v.items()}


def _is_yaml_safe(v) -> bool:
    if v is None or isinstance(v, (bool, int, float, str)):
        return True
    if isinstance(v, list):
        return all(_is_yaml_safe(x) for x in v)
    if isinstance(v, dict):
        return all(isinstance(k, str) and _is_yaml_safe(x) for k, x in v.items())
    return False


def _law_params():
    from ..laws import AdaptiveLaw, DeadZone

    return _signature(AdaptiveLaw)[0], _signature(DeadZone)[0]


def _resolve_law(spec) -> dict:
    spec = _as_mapping(spec, "law")
    params, dz_params = _law_params()
    for k in spec:
        if k not in params:
            raise ConfigError(f"law.{k}", f"unknown key (value {_show(spec[k])}); law takes: {', '.join(params)}")
    if "Gamma" not in spec:
        raise ConfigError("law.Gamma", "required: the adaptation gain (a number, one per batch member, "
                                       "or an (m, m) positive definite matrix)")
    out = {}
    G = spec["Gamma"]
    if not _is_numeric_array(G):
        raise ConfigError("law.Gamma", f"expected a number or a (nested) list of numbers, got {_show(G)} "
                                       f"({_kind_of(G)})")
    out["Gamma"] = copy.deepcopy(G)
    terms = spec.get("terms", copy.deepcopy(LAW_DEFAULT_TERMS))
    if not isinstance(terms, list) or not terms:
        raise ConfigError("law.terms", f"expected a non-empty list of terms like [{{type: gradient}}], "
                                       f"got {_show(terms)}")
    out["terms"] = [_resolve_block("law_term", t, f"law.terms[{i}]") for i, t in enumerate(terms)]
    proj = spec.get("projection", None)
    out["projection"] = None if proj is None else _resolve_block("projection", proj, "law.projection")
    dz = spec.get("dead_zone", None)
    if dz is None:
        out["dead_zone"] = None
    else:
        dz = _as_mapping(dz, "law.dead_zone")
        res = {}
        for k in dz:
            if k not in dz_params:
                raise ConfigError(f"law.dead_zone.{k}", f"unknown key (value {_show(dz[k])}); dead_zone takes: "
                                                        f"{', '.join(dz_params)}")
        for name, p in dz_params.items():
            if name in dz:
                check_value(f"law.dead_zone.{name}", dz[name], p.annotation, p.default)
                res[name] = dz[name]
            elif p.default is _EMPTY:
                raise ConfigError(f"law.dead_zone.{name}", "required but not given")
            else:
                res[name] = _yaml.plain(p.default)
        out["dead_zone"] = res
    ex = spec.get("exact", params["exact"].default)
    check_value("law.exact", ex, params["exact"].annotation, params["exact"].default)
    out["exact"] = ex
    return out


def _sim_defaults() -> Dict[str, inspect.Parameter]:
    from ..analysis.metrics import compute_metrics
    from ..sim.loop import ClosedLoop

    p = _signature(ClosedLoop.simulate)[0]
    keys = ("T", "dt", "method", "batch", "control_period", "delay", "bound", "record_every", "final_window",
            "record", "compile", "block_size")
    out = {k: p[k] for k in keys}
    out["hf_cutoff"] = _signature(compute_metrics)[0]["hf_cutoff"]
    out["health_window"] = inspect.Parameter("health_window", inspect.Parameter.KEYWORD_ONLY, default=1.0)
    return out


def _resolve_sim(spec) -> dict:
    from ..sim.integrators import STEPPERS

    spec = _as_mapping(spec, "sim")
    params = _sim_defaults()
    for k in spec:
        if k not in params:
            raise ConfigError(f"sim.{k}", f"unknown key (value {_show(spec[k])}); sim takes: {', '.join(params)}")
    out = {}
    for k, p in params.items():
        if k in spec:
            out[k] = copy.deepcopy(spec[k])
        elif k in ("T", "dt"):
            raise ConfigError(f"sim.{k}", f"required ({'final time' if k == 'T' else 'integration step'}, s)")
        elif k == "batch":
            out[k] = None  # worked out from the per-member values
        else:
            out[k] = _yaml.plain(p.default)

    def pos(k, allow_none=False):
        v = out[k]
        if v is None and allow_none:
            return
        if not _is_number(v) or not math.isfinite(v) or v <= 0:
            raise ConfigError(f"sim.{k}", f"must be a number > 0, got {_show(v)}")

    pos("T")
    pos("dt")
    if out["dt"] > out["T"]:
        raise ConfigError("sim.dt", f"dt = {out['dt']} is larger than T = {out['T']}")
    if out["method"] not in STEPPERS:
        raise ConfigError("sim.method", f"must be one of {', '.join(sorted(STEPPERS))}, got {_show(out['method'])}")
    b = out["batch"]
    if b is not None and (not isinstance(b, int) or isinstance(b, bool) or b < 1):
        raise ConfigError("sim.batch", f"must be an integer >= 1, got {_show(b)}")
    pos("control_period", allow_none=True)
    if out["control_period"] is not None:
        ratio = out["control_period"] / out["dt"]
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio):
            raise ConfigError("sim.control_period", f"must be a positive integer multiple of dt = {out['dt']}, "
                                                    f"got {out['control_period']}")
    d = out["delay"]
    if d is not None:
        if not _is_numeric_array(d) or np.ndim(d) > 1:
            raise ConfigError("sim.delay", f"expected a delay in seconds or one per batch member, got {_show(d)}")
        arr = np.asarray(d, dtype=float)
        if (arr < 0).any() or not np.isfinite(arr).all():
            raise ConfigError("sim.delay", f"delays must be finite and >= 0, got {_show(d)}")
    pos("bound")
    re_ = out["record_every"]
    if not isinstance(re_, int) or isinstance(re_, bool) or re_ < 1:
        raise ConfigError("sim.record_every", f"must be an integer >= 1, got {_show(re_)}")
    fw = out["final_window"]
    if not _is_number(fw) or not (0 < fw <= 1):
        raise ConfigError("sim.final_window", f"must be a fraction in (0, 1], got {_show(fw)}")
    pos("hf_cutoff")
    nyq = math.pi / (out["dt"] * re_)
    if out["hf_cutoff"] >= nyq:
        raise ConfigError("sim.record_every", f"recording every {re_} step(s) of {out['dt']} s resolves up to "
                                              f"{nyq:.4g} rad/s, not the hf_cutoff {out['hf_cutoff']} rad/s; "
                                              f"record more often")
    rec = out["record"]
    if rec is not None and (not isinstance(rec, list) or not all(isinstance(r, str) for r in rec)):
        raise ConfigError("sim.record", f"expected a list of signal names, got {_show(rec)}")
    if out["compile"] not in ("auto", True, False):
        raise ConfigError("sim.compile", f"must be 'auto', true or false, got {_show(out['compile'])}")
    bs = out["block_size"]
    if bs is not None and (isinstance(bs, bool) or not isinstance(bs, int) or bs < 0):
        raise ConfigError("sim.block_size", f"must be an integer >= 0 (0: the batch as one kernel) or null for "
                                            f"the default, got {_show(bs)}")
    hw = out["health_window"]
    if hw is not None and (not _is_number(hw) or not math.isfinite(hw) or hw <= 0):
        raise ConfigError("sim.health_window", f"must be a window in seconds > 0, or null for no adaptation-health "
                                               f"metrics, got {_show(hw)}")
    return out


def _member_sizes(cfg: dict) -> List[Tuple[str, int]]:
    """``(field, B)`` for every value given per batch member."""
    sizes = []

    def add(field, value, ndim):
        if value is None or not _is_numeric_array(value):
            return
        a = np.asarray(value, dtype=float)
        if a.ndim == ndim:
            sizes.append((field, int(a.shape[0])))

    if "law" in cfg:
        G = np.asarray(cfg["law"]["Gamma"], dtype=float)
        if G.ndim in (1, 3):
            sizes.append(("law.Gamma", int(G.shape[0])))
        for i, t in enumerate(cfg["law"]["terms"]):
            for k in PER_MEMBER_TERM_KEYS:
                if k in t:
                    add(f"law.terms[{i}].{k}", t[k], 1)
    add("plant.x0", cfg["plant"].get("x0"), 2)
    if cfg.get("ref_model"):
        add("ref_model.x_m0", cfg["ref_model"].get("x_m0"), 2)
    add("controller.Theta0", cfg["controller"].get("Theta0"), 3)
    add("sim.delay", cfg["sim"].get("delay"), 1)
    return sizes


def _resolve_batch(cfg: dict) -> None:
    sizes = [(f, n) for f, n in _member_sizes(cfg)]
    given = cfg["sim"]["batch"]
    multi = sorted({n for _, n in sizes if n != 1})
    if given is None:
        if len(multi) > 1:
            detail = ", ".join(f"{f} has {n}" for f, n in sizes if n != 1)
            raise ConfigError("sim.batch", f"per-member values disagree on the batch size: {detail}")
        cfg["sim"]["batch"] = multi[0] if multi else 1
        return
    bad = [(f, n) for f, n in sizes if n not in (1, given)]
    if bad:
        detail = ", ".join(f"{f} has {n}" for f, n in bad)
        raise ConfigError("sim.batch", f"is {given} but {detail} member value(s)")


def resolve(config) -> dict:
    """Validate a config and fill every default.

    Parameters
    ----------
    config : mapping, or path of a YAML file

    Returns
    -------
    dict
        The resolved config: sections in the order of :data:`SECTIONS`, every block with its
        ``type`` and all its constructor's parameters, ``sim`` with every key and the batch size.
        Resolving a resolved config returns an equal one.

    Raises
    ------
    ConfigError
        Naming the dotted key and the value.
    """
    if isinstance(config, (str, Path)):
        config = _yaml.read(config)
    if config is None:
        raise ConfigError("config", "is empty")
    raw = _as_mapping(config, "config")
    for k in raw:
        if k not in SECTIONS:
            raise ConfigError(k, f"unknown section (value {_show(raw[k])}); sections: {', '.join(SECTIONS)}")
    for k in ("plant", "controller", "sim"):
        if raw.get(k) is None:
            raise ConfigError(k, "required section is missing")
    out: dict = {}
    for k in ("name", "description"):
        if raw.get(k) is not None:
            if not isinstance(raw[k], str):
                raise ConfigError(k, f"expected a string, got {_show(raw[k])}")
            out[k] = raw[k]
    out["plant"] = _resolve_block("plant", raw["plant"], "plant")
    ctrl_spec = _as_mapping(raw["controller"], "controller", shorthand_type=True)
    ctrl_type = ctrl_spec.get("type")
    ctrl_params = {}
    if ctrl_type is not None:
        ctrl_params = _signature(registry.lookup("controller", ctrl_type, field="controller.type"))[0]
        for sec in ("network", "law"):
            if sec in ctrl_params and raw.get(sec) is None and ctrl_params[sec].default is _EMPTY:
                raise ConfigError(sec, f"required by controller {ctrl_type!r} but not given")
            if raw.get(sec) is not None and sec not in ctrl_params:
                raise ConfigError(sec, f"controller {ctrl_type!r} takes no {sec}; remove the section")
    if raw.get("network") is not None:
        out["network"] = _resolve_block("network", raw["network"], "network", injected=("plant",))
    if raw.get("law") is not None:
        out["law"] = _resolve_law(raw["law"])
    out["controller"] = _resolve_block("controller", ctrl_spec, "controller",
                                       injected=("network", "law", "plant"))
    for sec in ("reference", "ref_model", "observer"):
        if raw.get(sec) is not None:
            out[sec] = _resolve_block(BLOCK_KINDS[sec], raw[sec], sec, injected=("plant",))
    acts = raw.get("actuators")
    if acts is not None:
        if isinstance(acts, (Mapping, str)):
            acts = [acts]
        if not isinstance(acts, list):
            raise ConfigError("actuators", f"expected a list of {{type: ...}} mappings, got {_show(acts)}")
        out["actuators"] = [_resolve_block("actuator", a, f"actuators[{i}]", injected=("plant",))
                            for i, a in enumerate(acts)]
    out["sim"] = _resolve_sim(raw["sim"])
    _resolve_batch(out)
    return out


# ---------------------------------------------------------------------------- building
def _reraise(exc: ConfigError, path: str, params) -> ConfigError:
    """Re-key a constructor's ConfigError to the config's dotted path (``law.terms.sigma`` ->
    ``law.terms[1].sigma``)."""
    field = exc.field
    msg = str(exc)
    prefix = f"{field}: "
    msg = msg[len(prefix):] if msg.startswith(prefix) else msg
    last = field.rsplit(".", 1)[-1]
    if last in params:
        return ConfigError(f"{path}.{last}", msg)
    if field.split(".")[0] == path.split(".")[0].split("[")[0] or field == path:
        return ConfigError(field, msg)
    return ConfigError(path, f"{field}: {msg}")


def _construct(kind: str, spec: dict, path: str, inject: Optional[dict] = None):
    """Build one block from its resolved spec."""
    inject = inject or {}
    obj = registry.lookup(kind, spec["type"], field=f"{path}.type")
    params, _ = _signature(obj)
    kwargs = {}
    for k, v in spec.items():
        if k == "type":
            continue
        p = params.get(k)
        if isinstance(v, str) and ":" in v and p is not None and (_ann_kind(p.annotation) == "callable"
                                                                   or k == "fn"):
            v = import_object(v, f"{path}.{k}")
        elif _nested(v) and (p is None or _ann_kind(p.annotation) is None):
            v = _map_nested(v, f"{path}.{k}", lambda sv, f: _construct(kind, sv, f, inject))
        kwargs[k] = copy.deepcopy(v) if not callable(v) and not _holds_module(v) else v
    for k, v in inject.items():
        if k in params:
            kwargs[k] = v
    try:
        return obj(**kwargs)
    except ConfigError as exc:
        raise _reraise(exc, path, params) from None
    except BuildError:
        raise
    except (TypeError, ValueError, RuntimeError, IndexError) as exc:
        raise ConfigError(path, f"{kind} {spec['type']!r} rejected its parameters: {exc}") from None


def _holds_module(v) -> bool:
    from torch import nn

    if isinstance(v, nn.Module):
        return True
    if isinstance(v, (list, tuple)):
        return any(_holds_module(x) for x in v)
    if isinstance(v, dict):
        return any(_holds_module(x) for x in v.values())
    return False


def _build_law(spec: dict):
    from ..laws import AdaptiveLaw, DeadZone

    terms = [_construct("law_term", t, f"law.terms[{i}]") for i, t in enumerate(spec["terms"])]
    proj = None if spec["projection"] is None else _construct("projection", spec["projection"], "law.projection")
    dz = None
    if spec["dead_zone"] is not None:
        try:
            dz = DeadZone(**spec["dead_zone"])
        except ConfigError as exc:
            raise _reraise(exc, "law.dead_zone", _signature(DeadZone)[0]) from None
    try:
        return AdaptiveLaw(spec["Gamma"], terms, projection=proj, dead_zone=dz, exact=spec["exact"])
    except ConfigError:
        raise
    except (TypeError, ValueError, RuntimeError) as exc:
        raise ConfigError("law", f"rejected: {exc}") from None


def sim_kwargs(cfg: dict) -> dict:
    """Keyword arguments of :meth:`ClosedLoop.simulate` from a resolved config's ``sim`` section."""
    s = cfg["sim"]
    return {k: s[k] for k in ("T", "dt", "batch", "method", "control_period", "delay", "bound", "record_every",
                              "final_window", "record", "compile", "block_size")}


def metrics_kwargs(cfg: dict) -> dict:
    """Keyword arguments of :meth:`SimResult.metrics` from a resolved config."""
    return {"hf_cutoff": cfg["sim"]["hf_cutoff"]}


def build(config):
    """Build the closed loop a config describes.

    Parameters
    ----------
    config : mapping or path
        Raw or resolved config (resolved first, see :func:`resolve`).

    Returns
    -------
    loop : ClosedLoop
    sim_kwargs : dict
        ``T, dt, batch, method, control_period, delay, bound, record_every, final_window, record``,
        for ``loop.simulate(**sim_kwargs)``.
    """
    from ..sim.loop import ClosedLoop

    cfg = resolve(config)
    plant = _construct("plant", cfg["plant"], "plant")
    inject = {"plant": plant}
    if "network" in cfg:
        inject["network"] = _construct("network", cfg["network"], "network", {"plant": plant})
    if "law" in cfg:
        inject["law"] = _build_law(cfg["law"])
    net = inject.get("network")
    n_states = getattr(plant, "n_states", None)
    feeds_other_signal = bool(cfg["controller"].get("input_signal"))
    if net is not None and n_states is not None and not feeds_other_signal \
            and getattr(net, "n_inputs", n_states) != n_states:
        raise ConfigError("network", f"network input size {net.n_inputs} != plant state size {n_states} "
                                     f"({cfg['network']['type']} vs {cfg['plant']['type']})")
    controller = _construct("controller", cfg["controller"], "controller", inject)
    reference = _construct("reference", cfg["reference"], "reference") if "reference" in cfg else None
    ref_model = _construct("ref_model", cfg["ref_model"], "ref_model", {"plant": plant}) if "ref_model" in cfg \
        else None
    observer = _construct("observer", cfg["observer"], "observer", {"plant": plant}) if "observer" in cfg else None
    actuators = [_construct("actuator", a, f"actuators[{i}]", {"plant": plant})
                 for i, a in enumerate(cfg.get("actuators", []))]
    try:
        loop = ClosedLoop(plant, controller, reference=reference, ref_model=ref_model, observer=observer,
                          actuators=actuators or None)
    except ConfigError as exc:
        raise _rekey_bind_error(exc, cfg) from None
    return loop, sim_kwargs(cfg)


def _rekey_bind_error(exc: ConfigError, cfg: dict) -> ConfigError:
    """A block's ``bind`` may name a bare parameter (``Q``); give it its section (``controller.Q``)."""
    field = exc.field
    if "." in field or field in SECTIONS:
        return exc
    msg = str(exc)
    msg = msg[len(field) + 2:] if msg.startswith(f"{field}: ") else msg
    for sec in ("controller", "ref_model", "plant", "network", "observer"):
        if sec in cfg and field in cfg[sec]:
            return ConfigError(f"{sec}.{field}", msg)
    return exc


def load(path) -> dict:
    """Read and resolve a YAML config file."""
    return resolve(_yaml.read(path))


def dump(cfg: Mapping, path=None) -> str:
    """YAML text of a (resolved) config; written to ``path`` when given."""
    text = _yaml.dumps(dict(cfg))
    if path is not None:
        Path(path).write_text(text, encoding="utf-8")
    return text
