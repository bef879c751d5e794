"""Recorded trajectories: time plus every recorded named signal."""
from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Dict, Iterator

import numpy as np


class LazySignals(Mapping):
    """Read-only mapping ``name -> ndarray`` that reads a signal from its file on first access.

    Used for streamed runs (:class:`~neuroadapt.sim.recorder.StreamRecorder`): only the
    signals asked for are brought into memory.  ``cache=False`` re-reads on every access.
    """

    def __init__(self, path: str, names, reader, cache: bool = True):
        self.path = path
        self._names = list(names)
        self._reader = reader
        self._cache: Dict[str, np.ndarray] = {}
        self._use_cache = cache

    def __getitem__(self, name):
        if name not in self._names:
            raise KeyError(name)
        if name in self._cache:
            return self._cache[name]
        a = self._reader(name)
        if self._use_cache:
            self._cache[name] = a
        return a

    def __iter__(self):
        return iter(self._names)

    def __len__(self):
        return len(self._names)


#: Version of the trajectory file layout (``t``, ``sig/<name>``, ``__meta__``); files without one are version 1.
FORMAT_VERSION = 1


def _check_format(meta: dict, path) -> None:
    """Refuse a file written in a newer layout than this version reads."""
    from ..errors import ConfigError

    v = meta.get("format_version", 1)
    if not isinstance(v, int) or v > FORMAT_VERSION:
        raise ConfigError("trajectory", f"{path} has format version {v!r}; this neuroadapt reads versions up to "
                                        f"{FORMAT_VERSION} (upgrade neuroadapt to read it)")


@dataclass
class Trajectory:
    """A decimated record of a batched run.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample times in seconds.
    signals : mapping of str -> ndarray, each shape (N, B, ...)
        Named signals: block states as ``"plant.x"``, ``"ref.x_m"``, ``"ctrl.Theta"``
        (or ``"ctrl.Theta.norm"`` for large states), and loop signals ``"u"``, ``"e"``, ``"r"``...
        For a streamed run (``simulate(..., stream_to=path)``) a :class:`LazySignals`
        mapping that reads each signal from the file when first asked for.
    meta : dict
        ``dt``, ``record_every``, ``batch`` and anything the loop recorded about the run.
    """

    t: np.ndarray
    signals: Mapping
    meta: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no signal {name!r} in trajectory; recorded: {sorted(self.signals)}") from None

    def __contains__(self, name: str) -> bool:
        return name in self.signals

    def __iter__(self) -> Iterator[str]:
        return iter(self.signals)

    @property
    def batch(self) -> int:
        if "batch" in self.meta:
            return int(self.meta["batch"])
        return int(next(iter(self.signals.values())).shape[1]) if len(self.signals) else 1

    @property
    def sample_period(self) -> float:
        """Seconds between recorded samples."""
        return float(self.meta["dt"]) * int(self.meta["record_every"])

    def to_numpy(self) -> Dict[str, np.ndarray]:
        """All arrays in one dict, ``"t"`` included."""
        out = {"t": self.t}
        out.update({k: self.signals[k] for k in self.signals})
        return out

    def to_xarray(self, signals=None, config=None):
        """The run as an :class:`xarray.Dataset` (dims ``time``, ``member``, ``<name>.component``; extra
        ``[data]``); see :func:`neuroadapt.interop.data.to_xarray`."""
        from ..interop.data import to_xarray

        return to_xarray(self, signals, config)

    def to_timeresponse(self, outputs="y", states="plant.x", inputs="u_plant", title=None):
        """The run as :class:`control.TimeResponseData`, one trace per member; see
        :func:`neuroadapt.interop.control.to_timeresponse`."""
        from ..interop.control import to_timeresponse

        return to_timeresponse(self, outputs, states, inputs, title)

    def __repr__(self) -> str:
        from ..interop.display import as_text, trajectory_summary

        return as_text(*trajectory_summary(self))

    def _repr_html_(self) -> str:
        from ..interop.display import as_html, trajectory_summary

        return as_html(*trajectory_summary(self))

    def member(self, b: int) -> "Trajectory":
        """The trajectory of batch member ``b`` alone (batch dimension kept, of size 1)."""
        return Trajectory(self.t, {k: self.signals[k][:, b:b + 1] for k in self.signals}, dict(self.meta, batch=1))

    def save(self, path: str) -> None:
        """Write an ``.npz`` file (signals under their names, meta as JSON with the file format version
        :data:`FORMAT_VERSION`).

        The arrays are stored, not deflated: float64 signals shrink by about 9 % under zlib, at some 25
        times the write time (20 000 steps of the wing-rock case: 11.0 MB in 0.03 s, against 10.1 MB in
        0.76 s with :func:`numpy.savez_compressed`).  :func:`numpy.load` reads both."""
        meta = dict(self.meta, format_version=FORMAT_VERSION)
        arrays = {"t": self.t, "__meta__": np.array(json.dumps(meta, default=str))}
        arrays.update({f"sig/{k}": self.signals[k] for k in self.signals})
        tmp = f"{path}.tmp.npz"
        np.savez(tmp, **arrays)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str) -> "Trajectory":
        """Read a trajectory written by :meth:`save` or streamed by a run (npz or HDF5) into memory."""
        tr = cls.open(path)
        return cls(tr.t, {k: tr.signals[k] for k in tr.signals}, tr.meta)

    @classmethod
    def open(cls, path: str) -> "Trajectory":
        """Open a trajectory file lazily: ``t`` and ``meta`` now, each signal when first accessed."""
        low = str(path).lower()
        if low.endswith((".h5", ".hdf5")):
            from ..interop._optional import require

            h5py = require("h5py", "hdf5", "reading an HDF5 trajectory")

            with h5py.File(path, "r") as f:
                meta = json.loads(f.attrs["meta"])
                t = f["t"][()]
                names = list(f["sig"].keys()) if "sig" in f else []

            def read_h5(name):
                with h5py.File(path, "r") as f:
                    return f["sig/" + name][()]

            n = meta.get("n_samples")
            return cls(t if n is None else t[:n], LazySignals(path, names, read_h5), meta)
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["__meta__"]))
            t = z["t"]
            names = [k[4:] for k in z.files if k.startswith("sig/")]

        def read_npz(name):
            with np.load(path, allow_pickle=False) as z:
                return z["sig/" + name]

        _check_format(meta, path)
        n = meta.get("n_samples")
        return cls(t if n is None else t[:n], LazySignals(path, names, read_npz), meta)
