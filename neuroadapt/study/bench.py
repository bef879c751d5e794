"""``neuroadapt bench --study``: a study against a shell loop of ``neuroadapt run`` processes.

The case is the benchmark's wing rock (7 x 7 RBF + bias, MRAC + σ-modification, RK4, dt = 1 ms) with a
16-point grid ``law.Gamma`` ∈ {1, 10, 100, 1000} × ``law.terms[1].sigma`` ∈ {0, 0.01, 0.1, 1} and
``mc`` Monte Carlo members per point (W* × U(0.7, 1.3) per component, x(0) ~ N([1, 0], 0.2)), T = 2 s.

Timed (wall clock, each from a cold start of its processes):

``local_1_s``, ``local_2_s``
    :class:`~neuroadapt.study.Study` on the local backend with 1 and 2 worker processes.
``dask_2_s``
    the same on a 2-worker Dask ``LocalCluster`` (its start-up included).
``shell_loop_s``
    16 ``neuroadapt run TASK.yaml --no-figures`` processes one after another, each task's config with the
    same members (the shell loop a user would write without the study layer).

Every variant's RMS errors are checked against the 1-worker study (``max_abs_diff_rms``).  Runs use
``sim.health_window: null`` so that ``neuroadapt run`` computes the same metrics as a study task.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Callable, Optional

import numpy as np

from ..errors import NeuroadaptError

GRID = ["law.Gamma=[1, 10, 100, 1000]", "law.terms[1].sigma=[0.0, 0.01, 0.1, 1.0]"]
DRAWS = ["plant.W_true~*uniform(0.7, 1.3)", "plant.x0~normal([1.0, 0.0], 0.2)"]
#: Aim of the issue: local_2_s <= TARGET x shell_loop_s.
TARGET = 0.25


def case(T: float) -> dict:
    from ..bench import CASE, W_TRUE

    cfg = {k: (dict(v) if isinstance(v, dict) else v) for k, v in CASE.items()}
    cfg["plant"] = dict(cfg["plant"], W_true=[[float(w)] for w in W_TRUE])
    cfg["sim"] = dict(cfg["sim"], T=float(T), health_window=None)
    return cfg


def _load() -> Optional[float]:
    try:
        return float(os.getloadavg()[0])
    except OSError:  # pragma: no cover
        return None


def study_bench(T: float = 2.0, mc: int = 64, log: Callable[[str], None] = print) -> dict:
    """Time the four variants; returns the ``"study"`` section of the bench JSON."""
    from ..config import dump
    from .study import Study

    cfg = case(T)
    out = {"tasks": 16, "members": int(mc), "T": float(T), "load_avg_1min_before": _load()}
    rms = {}
    with tempfile.TemporaryDirectory(prefix="neuroadapt-bench-study-") as root:
        for name, backend, workers in (("local_1", "local", 1), ("local_2", "local", 2), ("dask_2", "dask", 2)):
            log(f"  study {name} …")
            tic = time.perf_counter()
            try:
                res = Study(cfg, os.path.join(root, name), grid=GRID, mc=mc, draws=DRAWS, seed=0, backend=backend,
                            workers=workers, figures=False).run()
            except NeuroadaptError as exc:  # dask or xarray not installed
                out[f"{name}_s"] = None
                out[f"{name}_note"] = f"not run: {exc}"
                continue
            out[f"{name}_s"] = time.perf_counter() - tic
            rms[name] = res.dataset["rms_error"].values.reshape(16, -1)
            log(f"    {out[f'{name}_s']:.1f} s")
        log("  shell loop of 16 `neuroadapt run` processes …")
        tasks = Study(cfg, os.path.join(root, "unused"), grid=GRID, mc=mc, draws=DRAWS, seed=0).tasks()
        paths = []
        for t in tasks:
            p = os.path.join(root, f"{t.name}.yaml")
            dump(t.config, p)
            paths.append(p)
        tic = time.perf_counter()
        for t, p in zip(tasks, paths):
            run_dir = os.path.join(root, "runs", t.name)
            subprocess.run([sys.executable, "-m", "neuroadapt.cli", "run", p, "--out", run_dir, "--no-figures"],
                           check=True, stdout=subprocess.DEVNULL)
        out["shell_loop_s"] = time.perf_counter() - tic
        log(f"    {out['shell_loop_s']:.1f} s")
        shell = []
        for t in tasks:
            with open(os.path.join(root, "runs", t.name, "metrics.json"), encoding="utf-8") as fh:
                shell.append(json.load(fh)["rms_error"])
        rms["shell_loop"] = np.asarray(shell, dtype=float)
    ref = rms.get("local_1")
    out["max_abs_diff_rms"] = max(float(np.nanmax(np.abs(v - ref))) for v in rms.values()) if ref is not None else None
    out["load_avg_1min_after"] = _load()
    out["cores"] = os.cpu_count()
    if out.get("local_2_s") and out.get("shell_loop_s"):
        out["local_2_vs_shell_loop"] = out["local_2_s"] / out["shell_loop_s"]
    out["target_local_2_vs_shell_loop"] = TARGET
    return out
