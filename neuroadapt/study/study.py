"""The :class:`Study` object: what ``neuroadapt sweep`` runs.

A study directory ``DIR`` is written like a run directory: complete or absent.  While the study
runs, finished tasks land in the hidden work directory ``.DIR.study`` beside it (``task-NNNN.npz``,
the decimated trajectory, then ``task-NNNN.json``, its metrics and info, each written to a temporary
name and renamed); a task counts as finished once its ``.json`` says ``"status": "ok"``.  When every
task has finished or failed twice, the dataset, manifest, configs and figures are written into
``DIR`` through :class:`neuroadapt.outdir.OutputDir` and the work directory is removed.  A study that
is killed leaves the work directory; ``resume=True`` (``--resume``) runs only the tasks not yet
finished there, so nothing finished is lost.
"""
from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, Mapping, Optional, Sequence, Union

from ..errors import ConfigError
from . import dataset as _ds
from .executors import make_executor
from .spec import StudySpec, value_label
from .tasks import RECORD_POINTS, Task, expand, validate

#: Attempts per task (a failed task is retried once).
MAX_ATTEMPTS = 2


@dataclass
class StudyOutput:
    """What :meth:`Study.run` produced."""

    out_dir: str
    dataset: object
    manifest: dict
    files: Dict[str, str] = field(default_factory=dict)

    @property
    def failed(self) -> list:
        return [t["task"] for t in self.manifest["tasks"] if t["status"] != "ok"]


def _write_json(path: Path, obj) -> None:
    from ..runner import jsonable

    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(jsonable(obj), fh, indent=1, allow_nan=False)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _read_json(path: Path):
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


class Study:
    """A grid sweep × Monte Carlo study of one config.

    Parameters
    ----------
    config : mapping or path
        Raw config (YAML mapping or file).
    out : path
        Study directory (must not exist, unless ``resume`` and it is being completed).
    grid : sequence of str or mapping
        ``["law.Gamma=[1,10,100]"]`` or ``{"law.Gamma": [1, 10, 100]}``; the grid is their Cartesian product.
    mc : int, optional
        Members per grid point (``sim.batch``); required with ``draws``.
    draws : sequence of str or mapping
        ``["plant.x0~normal([1,0],0.1)"]`` or ``{"plant.x0": "normal([1,0],0.1)"}`` (see
        :mod:`neuroadapt.study.spec`).
    seed : int
        Seed of ``numpy.random.SeedSequence``; the draws of grid point ``k`` come from its ``k``-th child.
    backend : {"local", "dask"}
    workers : int, optional
        Local processes or LocalCluster workers (default: the cores available).
    address : str, optional
        Dask scheduler address (``tcp://host:8786``); with it no LocalCluster is started.
    resume : bool
        Continue an interrupted study of ``out``: finished tasks are not run again.
    figures : bool
        Write the study's PNG figures.
    threads : int, optional
        Torch threads per worker (default 1; ``None`` leaves torch's default).
    record_points : int
        Trajectory samples kept per task.
    log : callable, optional
        Called with one-line progress messages.
    """

    def __init__(self, config: Union[Mapping, str, os.PathLike], out: Union[str, os.PathLike],
                 grid: Union[Sequence[str], Mapping] = (), mc: Optional[int] = None,
                 draws: Union[Sequence[str], Mapping] = (), seed: int = 0, backend: str = "local",
                 workers: Optional[int] = None, address: Optional[str] = None, resume: bool = False,
                 figures: bool = True, threads: Optional[int] = 1, record_points: int = RECORD_POINTS,
                 log: Optional[Callable[[str], None]] = None):
        from ..config import read

        self.raw = read(config) if isinstance(config, (str, os.PathLike)) else dict(config)
        self.spec = StudySpec.from_options(grid, mc, draws, seed)
        self.out = Path(os.path.abspath(out))
        self.backend, self.workers, self.address, self.threads = backend, workers, address, threads
        self.resume, self.figures, self.record_points = bool(resume), bool(figures), int(record_points)
        self.log = log or (lambda msg: None)
        validate(self.raw, self.spec)
        _ds.require_xarray()

    # ------------------------------------------------------------------ paths
    @property
    def work_dir(self) -> Path:
        """Hidden directory of the finished tasks while the study runs."""
        return self.out.parent / f".{self.out.name}.study"

    def tasks(self) -> list:
        """Every task of the study (task order; draws fixed by the seed)."""
        return expand(self.raw, self.spec)

    def _identity(self) -> dict:
        return {"spec": self.spec.to_dict(), "config": self.raw, "record_points": self.record_points}

    def _prepare_work_dir(self) -> None:
        from ..outdir import _pid_alive, check_out_dir
        from ..runner import jsonable

        w = self.work_dir
        ident = json.loads(json.dumps(jsonable(self._identity())))
        lock = w / "owner.pid"
        if w.exists():
            if lock.exists():
                try:
                    pid = int(lock.read_text().strip() or 0)
                except ValueError:
                    pid = 0
                if pid and pid != os.getpid() and _pid_alive(pid):
                    raise ConfigError("--out", f"a study into {self.out} is running (process {pid})")
            if not self.resume:
                raise ConfigError("--out", f"an interrupted study of {self.out} is in {w}: pass --resume to continue "
                                           f"it, or remove that directory")
            if (w / "study.json").exists() and _read_json(w / "study.json") != ident:
                raise ConfigError("--resume", f"the interrupted study in {w} has another config or spec; "
                                              f"remove it or use another --out")
        if self.out.exists():
            raise ConfigError("--out", f"{self.out} already exists; choose another directory")
        check_out_dir(self.out)  # the name and the parent's permissions
        w.mkdir(parents=True, exist_ok=True)
        lock.write_text(str(os.getpid()))
        _write_json(w / "study.json", ident)

    def _finished(self, task: Task) -> Optional[dict]:
        p = self.work_dir / f"{task.name}.json"
        if not p.exists():
            return None
        rec = _read_json(p)
        return rec if rec.get("status") == "ok" and (self.work_dir / f"{task.name}.npz").exists() else None

    def _record(self, task: Task, status: str, attempts: int, value) -> dict:
        """Write a task's files into the work directory; returns its manifest entry."""
        entry = {"task": task.name, "index": list(task.index),
                 "values": {k: value_label(v) for k, v in task.values.items()}, "status": status,
                 "attempts": attempts}
        if status == "ok":
            value["trajectory"].save(str(self.work_dir / f"{task.name}.npz"))
            entry.update(value["info"])
            entry["metrics"] = value["metrics"]
        else:
            entry["error"] = value
        _write_json(self.work_dir / f"{task.name}.json", entry)
        return entry

    # ------------------------------------------------------------------ running
    def run(self) -> StudyOutput:
        """Run every unfinished task, then write the study directory; returns its contents."""
        if self.resume and (self.out / "manifest.json").exists():
            shutil.rmtree(self.work_dir, ignore_errors=True)  # left only if killed between the rename and here
            self.log(f"{self.out} is a finished study; nothing to run")
            return load_output(self.out)
        tic = time.perf_counter()
        self._prepare_work_dir()
        tasks = self.tasks()
        entries: Dict[str, dict] = {}
        for t in tasks:
            rec = self._finished(t)
            if rec is not None:
                entries[t.name] = rec
        todo = [t for t in tasks if t.name not in entries]
        self.log(f"{len(tasks)} task(s) of {self.spec.mc or 'the config batch'} member(s); "
                 f"{len(entries)} finished before, {len(todo)} to run")
        by_name = {t.name: t for t in tasks}
        attempts = {t.name: 0 for t in todo}
        errors: Dict[str, str] = {}
        with make_executor(self.backend, self.workers, self.address, self.threads) as ex:
            ex.job_env = study_compile_env(len(todo))
            desc = ex.describe()
            queue = todo
            while queue:  # first attempts, all at once; a broken pool's queued tasks go round again
                retry = []
                for name, status, value in ex.run((t.name, t.config, self.record_points) for t in queue):
                    t = by_name[name]
                    if status == "ok":
                        attempts[name] += 1
                        entries[name] = self._record(t, "ok", attempts[name], value)
                        self.log(f"{name} {dict(entries[name]['values'])}: done in {value['info']['wall_s']:.2f} s")
                    elif status == "error":
                        attempts[name] += 1
                        errors[name] = value
                        self.log(f"{name}: attempt {attempts[name]} failed: {value}")
                    else:
                        retry.append(t)
                queue = retry
            for name in [n for n in errors if n not in entries]:  # retries, one at a time
                for _name, status, value in ex.run([(name, by_name[name].config, self.record_points)]):
                    attempts[name] += 1
                    if status == "ok":
                        entries[name] = self._record(by_name[name], "ok", attempts[name], value)
                        self.log(f"{name}: attempt {attempts[name]} succeeded")
                    else:
                        entries[name] = self._record(by_name[name], "failed", attempts[name], value)
                        self.log(f"{name}: failed after {attempts[name]} attempts: {value}")
        return self._finish(tasks, entries, desc, time.perf_counter() - tic)

    def _finish(self, tasks, entries, executor: dict, wall: float) -> StudyOutput:
        from ..config import dump, resolve
        from ..outdir import OutputDir

        records = {n: e for n, e in entries.items() if e["status"] == "ok"}
        ds = _ds.assemble(self.spec, tasks, records, attrs={"config": dump(resolve(self.raw)),
                                                             "name": str(self.raw.get("name", ""))})
        manifest = {"study": self.spec.to_dict(), "executor": executor, "wall_s": wall,
                    "n_tasks": len(tasks), "n_ok": len(records), "n_failed": len(tasks) - len(records),
                    "tasks": [{k: v for k, v in entries[t.name].items() if k != "metrics"} for t in tasks]}
        files = {}
        with OutputDir(self.out, command="sweep") as tmp:
            files["dataset"] = _ds.write(ds, tmp / _ds.FILENAME)
            _write_json(tmp / "manifest.json", manifest)
            _write_json(tmp / "study.json", self.spec.to_dict())
            dump(resolve(self.raw), tmp / "config.yaml")
            for name in records:
                src, dst = self.work_dir / f"{name}.npz", tmp / f"{name}.npz"
                try:
                    os.link(src, dst)
                except OSError:
                    shutil.copy2(src, dst)
            if self.figures:
                from ..viz.study import figures_for_study

                files.update(figures_for_study(ds, str(tmp), trajectories=[tmp / f"{n}.npz" for n in records]))
        shutil.rmtree(self.work_dir, ignore_errors=True)
        files = {k: str(self.out / os.path.basename(v)) for k, v in files.items()}
        self.log(f"wrote {self.out}/ ({len(records)} of {len(tasks)} task(s) ok) in {wall:.1f} s")
        return StudyOutput(str(self.out), ds, manifest, files)


def study_compile_env(n_tasks: int) -> Dict[str, str]:
    """The environment a study's tasks run with: ``compile="auto"`` weighs the eager time of the whole
    study, not of one task.

    A task compiles when its eager steps left exceed ``NEUROADAPT_COMPILE_MIN_S`` / ``n_tasks`` (the
    tasks of a grid share their shape, so one package serves them all); a compile a task starts is
    left to finish when the task ends (``NEUROADAPT_COMPILE_DETACH``), and the other tasks wait for it
    rather than compiling it again (the package's lock file).  The C kernel is built once too, but each
    task traces its own step (seconds): a task runs it when its eager steps left exceed
    ``NEUROADAPT_CKERNEL_MIN_S`` / ``n_tasks``, and at least :data:`~neuroadapt.sim.runners.CKERNEL_TRACE_S`
    (never more than the single-run threshold).  One task: the single-run rule.
    """
    if n_tasks <= 1:
        return {}
    from ..sim.runners import CKERNEL_TRACE_S, auto_min_remaining_s, ckernel_min_remaining_s

    ck = ckernel_min_remaining_s()
    return {"NEUROADAPT_COMPILE_MIN_S": repr(auto_min_remaining_s() / n_tasks),
            "NEUROADAPT_CKERNEL_MIN_S": repr(max(min(CKERNEL_TRACE_S, ck), ck / n_tasks)),
            "NEUROADAPT_COMPILE_DETACH": "1"}


def load_output(out_dir) -> StudyOutput:
    """Read a finished study directory."""
    out = Path(out_dir)
    return StudyOutput(str(out), _ds.load(out / _ds.FILENAME), _read_json(out / "manifest.json"))
