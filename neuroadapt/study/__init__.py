"""Studies: a grid sweep × Monte Carlo set of one config, on this machine or a Dask cluster.

>>> from neuroadapt.study import Study
>>> out = Study("configs/wingrock_sigma.yaml", "studies/gamma", grid=["law.Gamma=[1,10,100]"], mc=64,
...             draws=["plant.x0~normal([1,0],0.2)"], seed=1, workers=2).run()
>>> out.dataset.rms_error.median("member")

``neuroadapt sweep`` is the same from the command line; see ``docs/studies.md``.
"""
from .spec import Draw, GridAxis, StudySpec, parse_draw, parse_grid
from .study import Study, StudyOutput, load_output
from .tasks import Task, expand, run_task

__all__ = ["Study", "StudyOutput", "StudySpec", "GridAxis", "Draw", "parse_grid", "parse_draw", "Task", "expand",
           "run_task", "load_output"]
