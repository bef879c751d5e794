"""Interoperability: python-control in and out, xarray / pandas out, notebook displays, gymnasium.

Modules (each imports its optional dependency only when used):

* :mod:`neuroadapt.interop.control` — state-space objects to :class:`~neuroadapt.plants.LinearPlant`,
  ``control.nlsys`` to a plant and a plant to ``control.nlsys``, trajectories to
  ``control.TimeResponseData``;
* :mod:`neuroadapt.interop.data` — ``xarray.Dataset`` and ``pandas.DataFrame`` views of a run
  (extra ``[data]``);
* :mod:`neuroadapt.interop.display` — short text and HTML summaries of runs, trajectories, loops
  and blocks;
* :mod:`neuroadapt.interop.gym` — a batched ``gymnasium.vector.VectorEnv`` over a plant and a
  reference model (extra ``[gym]``).
"""
from ._optional import MissingDependency, require

__all__ = ["MissingDependency", "require"]
