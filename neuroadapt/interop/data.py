"""Runs as labelled data: :class:`xarray.Dataset` of a trajectory, :class:`pandas.DataFrame` of metrics.

Both libraries are the optional extra ``[data]`` (``pip install "neuroadapt[data]"``); they are
imported when a conversion is asked for, and a missing one raises
:class:`~neuroadapt.interop.MissingDependency` naming the extra.
"""
from __future__ import annotations

import json
from typing import Mapping, Optional, Sequence

import numpy as np

from ..errors import ConfigError
from ._optional import require

#: Units of the quantities whose unit the framework itself fixes.
KNOWN_UNITS = {"time": "s", "t": "s"}


def _attr(v):
    """A netCDF-safe attribute value: numbers and strings as they are, anything else as JSON text."""
    if isinstance(v, (str, int, float, np.integer, np.floating)) and not isinstance(v, bool):
        return v
    if isinstance(v, bool):
        return int(v)
    return json.dumps(v, default=str)


def to_xarray(traj, signals: Optional[Sequence[str]] = None, config: Optional[Mapping] = None):
    """A trajectory as an :class:`xarray.Dataset`.

    Parameters
    ----------
    traj : Trajectory
    signals : sequence of str, optional
        Signals to include (every recorded one by default; a streamed trajectory reads only these).
    config : mapping, optional
        Resolved config to store in ``attrs["config"]`` (JSON text); by default the one the
        trajectory holds in ``meta["config"]``, if any.

    Returns
    -------
    xarray.Dataset
        Coordinates ``time`` (N,, seconds) and ``member`` (B,).  A signal recorded as ``(N, B)`` is a
        variable with dims ``(time, member)``; one recorded as ``(N, B, k, …)`` has dims
        ``(time, member, "<name>.component")`` with the per-member entries flattened in C order
        (its per-member shape in the variable's ``attrs["shape"]``).  ``attrs`` hold the run's
        ``meta`` (``dt``, ``method``, ``engine`` …, non-scalar values as JSON text) and, where known,
        each variable's ``units`` (from ``meta["units"]``).
    """
    xr = require("xarray", "data", "Trajectory.to_xarray")
    names = list(traj.signals) if signals is None else list(signals)
    units = dict(traj.meta.get("units") or {})
    t = np.asarray(traj.t, dtype=float)
    data_vars = {}
    B = None
    for nm in names:
        a = np.asarray(traj[nm])
        if a.ndim < 2 or a.shape[0] != t.shape[0]:
            raise ConfigError("signals", f"{nm!r} has shape {a.shape}, expected (N = {t.shape[0]}, B, ...)")
        B = a.shape[1] if B is None else B
        attrs = {"units": units[nm]} if nm in units else {}
        if a.ndim == 2:
            data_vars[nm] = (("time", "member"), a, attrs)
        else:
            attrs["shape"] = list(a.shape[2:])
            data_vars[nm] = (("time", "member", f"{nm}.component"), a.reshape(a.shape[0], a.shape[1], -1), attrs)
    B = traj.batch if B is None else B
    meta = {k: v for k, v in traj.meta.items() if k not in ("config", "units")}
    attrs = {k: _attr(v) for k, v in meta.items() if v is not None}
    cfg = config if config is not None else traj.meta.get("config")
    if cfg is not None:
        attrs["config"] = json.dumps(cfg, default=str)
    return xr.Dataset(data_vars, coords={"time": ("time", t, {"units": "s"}), "member": np.arange(B)}, attrs=attrs)


def _columns(name: str, value, B: int) -> dict:
    """Per-member columns of one metric: a length-B list is a column, a scalar is repeated, a mapping is
    expanded (``name.key``), anything else (a series) is left out."""
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            out.update(_columns(f"{name}.{k}" if name else str(k), v, B))
        return out
    if isinstance(value, (str, bool, int, float, np.integer, np.floating)) or value is None:
        return {name: [value] * B}
    a = np.asarray(value, dtype=object)
    if a.ndim == 1 and a.shape[0] == B:
        return {name: list(value)}
    return {}


def metrics_frame(result, metrics: Optional[Mapping] = None, params: Optional[Mapping] = None, **metric_kwargs):
    """Metrics of a run as a :class:`pandas.DataFrame`, one row per batch member.

    Parameters
    ----------
    result : SimResult
    metrics : mapping, optional
        Metrics to tabulate (``result.metrics(**metric_kwargs)`` by default).
    params : mapping of str -> scalar or (B,), optional
        Parameter columns (the swept ``Gamma``, ``nu`` …), placed first.  The ``"member_params"`` mapping
        that ``neuroadapt run`` puts in its metrics (each member's own value of every per-member field) is
        used the same way.
    **metric_kwargs
        Passed to :meth:`SimResult.metrics` (``hf_cutoff`` …).

    Returns
    -------
    pandas.DataFrame
        Index ``member`` (0 … B−1).  Columns: the parameters, then every metric with one value per
        member (scalars repeated; mappings expanded as ``name.key``; series, such as an adaptation
        -health time series, left out).
    """
    pd = require("pandas", "data", "SimResult.metrics_frame")
    B = int(len(result.diverged))
    m = dict(result.metrics(**metric_kwargs) if metrics is None else metrics)
    cols = {}
    for source in (params or {}, m.pop("member_params", None) or {}):
        for k, v in source.items():
            c = _columns(k, v, B)
            if not c:
                raise ConfigError(f"params.{k}", f"expected a scalar or {B} values, got {np.shape(v)}")
            cols.update(c)
    for k, v in m.items():
        cols.update(_columns(k, v, B))
    frame = pd.DataFrame(cols, index=pd.RangeIndex(B, name="member"))
    return frame
