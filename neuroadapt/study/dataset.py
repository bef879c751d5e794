"""The study's results as one :class:`xarray.Dataset` (``study.nc``).

Layout: every metric of :meth:`SimResult.metrics` is a variable with dimensions
``(grid key 1, ..., grid key k, member)``; each grid key is a coordinate (numbers, or text labels
such as ``sigma(sigma=0.01)`` for mapping values); each drawn key is a coordinate with dimensions
``(grid keys..., member, KEY.dim0, ...)`` holding the value every member drew; ``status``
(grid keys) is ``"ok"`` or ``"failed"``.  Boolean metrics (``diverged``) are stored as 0/1 floats so
that a failed task can be NaN and ``ds.diverged.mean("member")`` is the fraction diverged.  The
study spec and the base config are attributes (JSON and YAML text).

Why netCDF (``engine="scipy"``): the dataset is small (one number per member and metric), written once
at the end of a study by one process, and a single netCDF file is read by xarray, netCDF tools, MATLAB
and R alike; scipy (already a dependency) writes it, where zarr would need its own package and is
made for many concurrent writers of large arrays.  The large data, the trajectories, are one ``.npz``
per task, written as each task finishes, so no file is ever shared between writers.
"""
from __future__ import annotations

import json
from typing import Mapping, Sequence

import numpy as np

from ..errors import NeuroadaptError
from .spec import StudySpec

FILENAME = "study.nc"


def require_xarray():
    """The ``xarray`` module, or a one-line error saying how to install it."""
    try:
        import xarray
    except ImportError:
        raise NeuroadaptError("the study dataset (study.nc) needs xarray: pip install 'neuroadapt[data]' "
                              "(or xarray)") from None
    return xarray


def assemble(spec: StudySpec, tasks: Sequence, records: Mapping[str, dict], attrs: Mapping = ()):
    """Dataset of a study.

    Parameters
    ----------
    spec : StudySpec
    tasks : sequence of Task
        Every task, in task order.
    records : mapping
        ``{task name: record}`` for the tasks that finished; a record has ``"metrics"`` (one list per
        metric, one value per member).  Missing tasks are NaN (``status`` ``"failed"``).
    attrs : mapping
        Extra dataset attributes (text or numbers).
    """
    xr = require_xarray()
    grid_dims = [a.key for a in spec.grid]
    shape = spec.shape
    ok = [t for t in tasks if t.name in records]
    if not ok:
        raise NeuroadaptError("no task of the study finished; see manifest.json for the errors")
    first = records[ok[0].name]["metrics"]
    B = len(first["diverged"])
    dims = grid_dims + ["member"]
    data = {}
    for key, v0 in first.items():
        text = any(isinstance(x, str) for x in v0)
        arr = np.full(shape + (B,), "" if text else np.nan, dtype=object if text else float)
        for t in ok:
            vals = records[t.name]["metrics"][key]
            arr[t.index] = [("" if x is None else x) if text else (np.nan if x is None else float(x)) for x in vals]
        data[key] = (dims, arr)
    status = np.full(shape, "failed", dtype=object)
    for t in ok:
        status[t.index] = "ok"
    data["status"] = (grid_dims, status)
    coords = {a.key: a.coordinate() for a in spec.grid}
    coords["member"] = np.arange(B, dtype=np.int32)
    for d in spec.draws:
        x0 = tasks[0].draws[d.key]
        arr = np.empty(shape + x0.shape, dtype=float)
        for t in tasks:
            arr[t.index] = t.draws[d.key]
        coords[d.key] = (dims + [f"{d.key}.dim{j}" for j in range(x0.ndim - 1)], arr)
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update({"study": json.dumps(spec.to_dict()), **dict(attrs)})
    return ds


def write(ds, path) -> str:
    """Write ``ds`` as netCDF (scipy engine); returns the path."""
    ds.to_netcdf(str(path), engine="scipy")
    return str(path)


def load(path):
    """Read a ``study.nc`` into memory."""
    return require_xarray().load_dataset(str(path), engine="scipy")
