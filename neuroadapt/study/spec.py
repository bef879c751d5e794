"""The study specification: grid axes, Monte Carlo draws and the seed, parsed and validated.

A study is the Cartesian product of its grid axes (one task per grid point) times ``mc``
Monte Carlo members per task.  Each member draws its uncertain values from the distributions
of the ``draws``, with a generator seeded from ``numpy.random.SeedSequence(seed)`` spawned once
per grid point (:meth:`StudySpec.member_draws`), so a member's values depend only on the seed and
its grid point, never on the worker count or the backend.

Syntax (the CLI's; :class:`StudySpec` accepts the same strings or already-parsed values)::

    --grid KEY=[v1, v2, ...]        KEY a dotted config key as in ``--set``; values in YAML
    --draw 'KEY~normal(mean, std)'  one value per member, per component for a vector
    --draw 'KEY~uniform(lo, hi)'
    --draw 'KEY~loguniform(lo, hi)' (0 < lo < hi)
    --draw 'KEY~*uniform(0.7, 1.3)' a leading ``*``: multiply the config's own value at KEY

Arguments are numbers or lists broadcast against the value at KEY.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from ..errors import ConfigError

#: Distributions a draw may name and their argument names.
DISTRIBUTIONS = {"normal": ("mean", "std"), "uniform": ("lo", "hi"), "loguniform": ("lo", "hi")}

_DRAW_RE = re.compile(r"^\s*(?P<key>[^~]+?)\s*~\s*(?P<rel>\*)?\s*(?P<dist>[A-Za-z_]\w*)\s*\((?P<args>.*)\)\s*$")
_PATH_RE = re.compile(r"([^.\[\]]+)|\[(-?\d+)\]")


def _yaml(text: str, field: str):
    from ..config import loads

    return loads(text, field)


def get_path(cfg: Mapping, dotted: str):
    """Value at ``dotted`` (``"law.terms[1].sigma"``) in a config mapping, or ``None`` where absent."""
    cur: Any = cfg
    for name, idx in _PATH_RE.findall(dotted):
        if name:
            cur = cur.get(name) if isinstance(cur, Mapping) else None
        else:
            i = int(idx)
            cur = cur[i] if isinstance(cur, list) and -len(cur) <= i < len(cur) else None
        if cur is None:
            return None
    return cur


def value_label(v) -> str:
    """Short text of a grid value for a coordinate: ``10``, ``sigma(sigma=0.01)``, ``[1, 0]``."""
    if isinstance(v, Mapping) and "type" in v:
        rest = ", ".join(f"{k}={json.dumps(x)}" for k, x in v.items() if k != "type")
        return f"{v['type']}({rest})"
    if isinstance(v, str):
        return v
    return json.dumps(v)


# ---------------------------------------------------------------------------- grid
@dataclass(frozen=True)
class GridAxis:
    """One grid key and its values (the grid is the Cartesian product of the axes)."""

    key: str
    values: Tuple[Any, ...]

    @property
    def numeric(self) -> bool:
        """All values plain numbers (the coordinate is then numeric, else text labels)."""
        return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in self.values)

    def coordinate(self) -> np.ndarray:
        if self.numeric:
            return np.asarray(self.values, dtype=float)
        return np.asarray([value_label(v) for v in self.values], dtype=object)


def parse_grid(text: str) -> GridAxis:
    """``"law.Gamma=[1, 10, 100]"`` -> ``GridAxis("law.Gamma", (1, 10, 100))``."""
    key, eq, val = str(text).partition("=")
    key = key.strip()
    if not eq or not key:
        raise ConfigError("--grid", f"expected KEY=[v1, v2, ...] (for example law.Gamma=[1,10,100]), got {text!r}")
    return make_axis(key, _yaml(val, f"--grid {key}"))


def make_axis(key: str, values) -> GridAxis:
    if not isinstance(values, (list, tuple)):
        raise ConfigError(f"--grid {key}", f"expected a list of values [v1, v2, ...], got {values!r}")
    if not values:
        raise ConfigError(f"--grid {key}", "the list of values is empty")
    labels = [value_label(v) for v in values]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"--grid {key}", f"values repeat: {list(values)!r}")
    return GridAxis(key, tuple(values))


# ---------------------------------------------------------------------------- draws
@dataclass(frozen=True)
class Draw:
    """``key ~ dist(a, b)``: one value per member (per component for a vector).

    ``relative``: the drawn number multiplies the config's value at ``key`` (``W* × U(0.7, 1.3)``).
    """

    key: str
    dist: str
    args: Tuple[Any, Any]
    relative: bool = False

    def text(self) -> str:
        a, b = (json.dumps(x) for x in self.args)
        return f"{self.key}~{'*' if self.relative else ''}{self.dist}({a}, {b})"

    def sample(self, rng: np.random.Generator, n: int, base) -> np.ndarray:
        """``n`` values, shape ``(n, *shape)``; ``shape`` is that of ``base`` (the config's value) or of the
        arguments where the config has none."""
        a, b = (np.asarray(x, dtype=float) for x in self.args)
        if base is None:
            if self.relative:
                raise ConfigError(f"--draw {self.key}", "has no value in the config to scale (a leading '*'); "
                                                        "write the value in the config or draw absolute values")
            shape = np.broadcast_shapes(a.shape, b.shape)
        else:
            try:
                shape = np.asarray(base, dtype=float).shape
            except (TypeError, ValueError):
                raise ConfigError(f"--draw {self.key}", f"the config's value {base!r} is not numeric") from None
        try:
            a, b = np.broadcast_to(a, shape), np.broadcast_to(b, shape)
        except ValueError:
            raise ConfigError(f"--draw {self.key}", f"arguments of shape {a.shape} / {b.shape} do not fit the "
                                                    f"value's shape {shape}") from None
        size = (n,) + tuple(shape)
        if self.dist == "normal":
            x = rng.normal(a, b, size=size)
        elif self.dist == "uniform":
            x = rng.uniform(a, b, size=size)
        else:
            x = np.exp(rng.uniform(np.log(a), np.log(b), size=size))
        return x * np.asarray(base, dtype=float) if self.relative else x


def parse_draw(text: str) -> Draw:
    """``"plant.x0~normal([1, 0], 0.1)"`` -> :class:`Draw`."""
    m = _DRAW_RE.match(str(text))
    if not m:
        raise ConfigError("--draw", f"expected KEY~normal(mean,std), KEY~uniform(lo,hi) or KEY~loguniform(lo,hi), "
                                    f"got {text!r}")
    key, dist = m["key"], m["dist"]
    if dist not in DISTRIBUTIONS:
        raise ConfigError(f"--draw {key}", f"unknown distribution {dist!r}; one of {', '.join(DISTRIBUTIONS)}")
    args = _yaml(f"[{m['args']}]", f"--draw {key}")
    return make_draw(key, dist, args, relative=bool(m["rel"]))


def make_draw(key: str, dist: str, args: Sequence, relative: bool = False) -> Draw:
    names = DISTRIBUTIONS.get(dist)
    if names is None:
        raise ConfigError(f"--draw {key}", f"unknown distribution {dist!r}; one of {', '.join(DISTRIBUTIONS)}")
    field = f"--draw {key}"
    if not isinstance(args, (list, tuple)) or len(args) != 2:
        raise ConfigError(field, f"{dist} takes 2 arguments ({', '.join(names)}), got {args!r}")
    try:
        a, b = (np.asarray(x, dtype=float) for x in args)
        np.broadcast_shapes(a.shape, b.shape)
    except (TypeError, ValueError):
        raise ConfigError(field, f"{dist} arguments must be numbers or lists of numbers of one shape, "
                                 f"got {args!r}") from None
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ConfigError(field, f"{dist} arguments must be finite, got {args!r}")
    if dist == "normal" and (b < 0).any():
        raise ConfigError(field, f"normal std must be >= 0, got {args[1]!r}")
    if dist == "uniform" and (b < a).any():
        raise ConfigError(field, f"uniform needs lo <= hi, got {args!r}")
    if dist == "loguniform" and ((a <= 0).any() or (b < a).any()):
        raise ConfigError(field, f"loguniform needs 0 < lo <= hi, got {args!r}")
    return Draw(key, dist, (args[0], args[1]), relative)


# ---------------------------------------------------------------------------- the spec
@dataclass(frozen=True)
class StudySpec:
    """Grid axes × ``mc`` Monte Carlo members with ``draws``, seeded by ``seed``.

    Parameters
    ----------
    grid : sequence of GridAxis
        In order: the first axis varies slowest in the task numbering.
    mc : int or None
        Members per task (``sim.batch``); ``None`` keeps the config's own batch (no draws then).
    draws : sequence of Draw
    seed : int
        Entropy of ``numpy.random.SeedSequence``.
    """

    grid: Tuple[GridAxis, ...] = ()
    mc: Optional[int] = None
    draws: Tuple[Draw, ...] = ()
    seed: int = 0

    def __post_init__(self):
        keys = [a.key for a in self.grid] + [d.key for d in self.draws]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise ConfigError(f"--grid {dup[0]}" if dup[0] in [a.key for a in self.grid] else f"--draw {dup[0]}",
                              "is given more than once (a key is either one grid axis or one draw)")
        if self.mc is not None and (isinstance(self.mc, bool) or not isinstance(self.mc, (int, np.integer))
                                    or self.mc < 1):
            raise ConfigError("--mc", f"must be an integer >= 1 (members per grid point), got {self.mc!r}")
        if self.draws and self.mc is None:
            raise ConfigError("--mc", "is required with --draw (how many members draw values)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ConfigError("--seed", f"must be an integer >= 0, got {self.seed!r}")

    @classmethod
    def from_options(cls, grid: Union[Sequence[str], Mapping[str, Sequence]] = (), mc: Optional[int] = None,
                     draws: Union[Sequence[str], Mapping[str, str]] = (), seed: int = 0) -> "StudySpec":
        """From CLI strings (``["law.Gamma=[1,10]"]``, ``["plant.x0~normal(0,0.1)"]``) or mappings
        (``{"law.Gamma": [1, 10]}``, ``{"plant.x0": "normal(0, 0.1)"}``)."""
        if isinstance(grid, Mapping):
            axes = [make_axis(k, list(v) if isinstance(v, (list, tuple, np.ndarray)) else v)
                    for k, v in grid.items()]
        else:
            axes = [parse_grid(g) for g in grid]
        if isinstance(draws, Mapping):
            ds = [parse_draw(f"{k}~{v}") for k, v in draws.items()]
        else:
            ds = [parse_draw(d) for d in draws]
        return cls(tuple(axes), mc, tuple(ds), seed)

    @property
    def shape(self) -> Tuple[int, ...]:
        return tuple(len(a.values) for a in self.grid)

    @property
    def n_tasks(self) -> int:
        return int(np.prod(self.shape, dtype=int)) if self.grid else 1

    def points(self) -> List[Tuple[int, ...]]:
        """Grid indices in task order (row-major, the first axis slowest)."""
        return [tuple(int(i) for i in ix) for ix in np.ndindex(*self.shape)] if self.grid else [()]

    def member_draws(self, task: int, base: Mapping) -> Dict[str, np.ndarray]:
        """The draws of task number ``task`` (its grid point): ``{key: (mc, *shape)}``, from child ``task`` of
        ``SeedSequence(seed).spawn(n_tasks)``, the draws taken in the order of :attr:`draws`."""
        if not self.draws:
            return {}
        child = np.random.SeedSequence(int(self.seed)).spawn(self.n_tasks)[task]
        rng = np.random.default_rng(child)
        return {d.key: d.sample(rng, int(self.mc), get_path(base, d.key)) for d in self.draws}

    def to_dict(self) -> dict:
        """JSON-able form (``study.json``); :meth:`from_dict` reads it back."""
        return {"grid": {a.key: list(a.values) for a in self.grid}, "mc": self.mc,
                "draws": [d.text() for d in self.draws], "seed": int(self.seed)}

    @classmethod
    def from_dict(cls, d: Mapping) -> "StudySpec":
        return cls.from_options(d.get("grid") or {}, d.get("mc"), d.get("draws") or (), d.get("seed", 0))
