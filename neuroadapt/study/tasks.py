"""Task expansion (one task per grid point, its Monte Carlo draws the members of one batched run)
and the function a worker runs for a task.

A task's config is the study's raw config with the grid point's values set at their dotted keys
(:func:`neuroadapt.cli.apply_overrides`' path syntax), each draw's ``(mc, *shape)`` array set at its
key as one value per member, and ``sim.batch = mc``.  Running it is exactly
``build(resolve(config))`` then ``loop.simulate(**kwargs)`` and ``result.metrics(...)``, so a task
gives the same numbers as a direct run of its config.
"""
from __future__ import annotations

import copy
import math
import os
import socket
import time
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Tuple

import numpy as np

from ..errors import ConfigError
from .spec import StudySpec, value_label

#: Trajectory samples kept per task (the saved record is decimated by a stride to at most this many).
RECORD_POINTS = 400


@dataclass
class Task:
    """One grid point.

    Attributes
    ----------
    number : int
        Position in task order (row-major over the grid); names the task's files ``task-NNNN``.
    index : tuple of int
        Index into each grid axis.
    values : dict
        ``{grid key: value}`` of this point.
    draws : dict
        ``{draw key: (mc, *shape) array}``.
    config : dict
        Raw config to run (grid values, draws and ``sim.batch`` set).
    """

    number: int
    index: Tuple[int, ...]
    values: Dict[str, Any]
    draws: Dict[str, np.ndarray] = field(default_factory=dict)
    config: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return f"task-{self.number:04d}"


def _set(cfg: dict, key: str, value) -> None:
    from ..cli import _set_path

    _set_path(cfg, key, value)


def _point_config(raw: Mapping, spec: StudySpec, index: Tuple[int, ...]) -> dict:
    cfg = copy.deepcopy(dict(raw))
    for axis, i in zip(spec.grid, index):
        _set(cfg, axis.key, copy.deepcopy(axis.values[i]))
    return cfg


def _apply_draws(cfg: dict, spec: StudySpec, draws: Mapping[str, np.ndarray]) -> dict:
    for key, x in draws.items():
        _set(cfg, key, x.tolist())
    if spec.mc is not None:
        _set(cfg, "sim.batch", int(spec.mc))
    return cfg


def expand(raw: Mapping, spec: StudySpec) -> List[Task]:
    """Every task of the study, in task order (draws included: they are fixed by the seed here)."""
    from ..config import resolve

    tasks = []
    for n, index in enumerate(spec.points()):
        cfg = _point_config(raw, spec, index)
        draws = spec.member_draws(n, resolve(cfg)) if spec.draws else {}
        values = {a.key: a.values[i] for a, i in zip(spec.grid, index)}
        tasks.append(Task(n, index, values, draws, _apply_draws(cfg, spec, draws)))
    return tasks


def validate(raw: Mapping, spec: StudySpec) -> None:
    """Raise :class:`ConfigError` naming the grid or draw key whose value the config rejects.

    Each grid value is resolved alone on the config, each draw is built alone with one value per member,
    then the first task is built whole.
    """
    from ..config import build, resolve

    if not isinstance(raw, Mapping):
        raise ConfigError("config", "does not hold a mapping")
    for axis in spec.grid:
        for v in axis.values:
            cfg = copy.deepcopy(dict(raw))
            try:
                _set(cfg, axis.key, copy.deepcopy(v))
                resolve(cfg)
            except ConfigError as exc:
                raise ConfigError(f"--grid {axis.key}", f"value {value_label(v)}: {exc}") from None
    first = spec.points()[0]
    base = _point_config(raw, spec, first)
    draws = spec.member_draws(0, resolve(base))
    for key, x in draws.items():
        cfg = copy.deepcopy(base)
        try:
            _set(cfg, key, x.tolist())
            _set(cfg, "sim.batch", int(spec.mc))
            build(cfg)
        except ConfigError as exc:
            raise ConfigError(f"--draw {key}", f"the config does not take one value per member here (an array "
                                               f"of shape {x.shape}): {exc}") from None
    build(_apply_draws(base, spec, draws))


# ---------------------------------------------------------------------------- worker side
def decimate(traj, points: int = RECORD_POINTS):
    """The trajectory with every k-th sample, k the smallest stride leaving at most ``points`` samples."""
    from ..sim.trajectory import Trajectory

    n = len(traj.t)
    k = max(1, math.ceil(n / max(int(points), 1)))
    meta = dict(traj.meta, record_every=int(traj.meta.get("record_every", 1)) * k)
    return Trajectory(np.asarray(traj.t)[::k], {s: np.asarray(traj[s])[::k] for s in traj}, meta)


def run_task(config: Mapping, points: int = RECORD_POINTS) -> dict:
    """Run one task's config (what a worker does).

    Returns
    -------
    dict
        ``metrics`` (lists, one value per member), ``trajectory`` (decimated :class:`Trajectory`),
        ``info`` (engine, compile time and cache hit from ``result.info``, host, pid, wall time), ``config``
        (the resolved config).
    """
    from ..config import build, metrics_kwargs, resolve

    tic = time.perf_counter()
    cfg = resolve(config)
    loop, kw = build(cfg)
    result = loop.simulate(**kw)
    metrics = result.metrics(**metrics_kwargs(cfg))
    info = {k: result.info.get(k) for k in ("engine", "compile_s", "compile_cache", "fallback", "n_steps")}
    info.update(host=socket.gethostname(), pid=os.getpid(), sim_wall_s=float(result.wall_time),
                wall_s=time.perf_counter() - tic)
    return {"metrics": metrics, "trajectory": decimate(result.trajectory, points), "info": info, "config": cfg}


def task_outcome(fn, *args) -> Tuple[bool, Any]:
    """``(True, fn(*args))`` or ``(False, "ErrorType: message")``: a task's error travels as text, so any
    backend can carry it and the manifest can record it."""
    try:
        return True, fn(*args)
    except Exception as exc:  # noqa: BLE001 - recorded in the manifest; the study goes on
        return False, f"{type(exc).__name__}: {exc}"
