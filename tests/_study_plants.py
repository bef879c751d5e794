"""A wing-rock plant that fails on purpose inside study workers (for tests/test_study.py).

``FaultOnce(fault=..., marker=DIR)`` behaves exactly like ``wing_rock``, except that when it is built in a
worker process (not the main process, where the study validates its config) it counts its builds in
``marker`` and, at build number ``after + 1`` (once) or at every build (``fault: always``), does
``fault``: ``raise`` (an exception), ``exit`` (the worker process dies) or ``kill_parent`` (SIGKILL to the
study's process, then the worker exits).
"""
import multiprocessing
import os
import signal
import uuid

from neuroadapt.plants.library import WingRock


class FaultOnce(WingRock):
    def __init__(self, W_true=None, x0=(1.0, 0.0), fault: str = "none", marker: str = "", after: int = 0):
        super().__init__(W_true, x0)
        if fault == "none" or multiprocessing.current_process().name == "MainProcess":
            return
        if fault == "always":
            raise RuntimeError("this task always fails")
        os.makedirs(marker, exist_ok=True)
        builds = len([f for f in os.listdir(marker) if f.startswith("build-")])
        open(os.path.join(marker, f"build-{uuid.uuid4().hex}"), "w").close()
        if builds != after or os.path.exists(os.path.join(marker, "done")):
            return
        open(os.path.join(marker, "done"), "w").close()
        if fault == "raise":
            raise RuntimeError("injected failure")
        if fault == "kill_parent":
            os.kill(os.getppid(), signal.SIGKILL)
        os._exit(3)
