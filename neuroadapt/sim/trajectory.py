"""Recorded trajectories: time plus every recorded named signal."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Dict, Iterator

import numpy as np


@dataclass
class Trajectory:
    """A decimated record of a batched run.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample times in seconds.
    signals : dict of str -> ndarray, each shape (N, B, ...)
        Named signals: block states as ``"plant.x"``, ``"ref.x_m"``, ``"ctrl.Theta"``
        (or ``"ctrl.Theta.norm"`` for large states), and loop signals ``"u"``, ``"e"``, ``"r"``...
    meta : dict
        ``dt``, ``record_every``, ``batch`` and anything the loop recorded about the run.
    """

    t: np.ndarray
    signals: Dict[str, np.ndarray]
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
        return int(self.meta.get("batch", next(iter(self.signals.values())).shape[1] if self.signals else 1))

    @property
    def sample_period(self) -> float:
        """Seconds between recorded samples."""
        return float(self.meta["dt"]) * int(self.meta["record_every"])

    def to_numpy(self) -> Dict[str, np.ndarray]:
        """All arrays in one dict, ``"t"`` included."""
        out = {"t": self.t}
        out.update(self.signals)
        return out

    def member(self, b: int) -> "Trajectory":
        """The trajectory of batch member ``b`` alone (batch dimension kept, of size 1)."""
        return Trajectory(self.t, {k: v[:, b:b + 1] for k, v in self.signals.items()}, dict(self.meta, batch=1))

    def save(self, path: str) -> None:
        """Write an ``.npz`` file (signals under their names, meta as JSON)."""
        arrays = {"t": self.t, "__meta__": np.array(json.dumps(self.meta, default=str))}
        arrays.update({f"sig/{k}": v for k, v in self.signals.items()})
        tmp = f"{path}.tmp.npz"
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str) -> "Trajectory":
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["__meta__"]))
            sig = {k[4:]: z[k] for k in z.files if k.startswith("sig/")}
            return cls(z["t"], sig, meta)
