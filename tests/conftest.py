"""Suite-wide settings.

Runs with ``compile="auto"`` use the eager engine in the suite (``NEUROADAPT_COMPILE_MIN_S`` and
``NEUROADAPT_CKERNEL_MIN_S`` are set out of reach unless the caller sets them): a cold compilation of a
new step costs minutes on a 2-core machine, more than the short runs of the suite gain from it, and
the engine ``"auto"`` picks depends on the measured step time, which would make a test's bits depend on
the machine's load.  ``tests/test_engine.py`` and ``tests/test_ckernel.py`` choose their engines
explicitly (``compile=True``, ``"c"``, or ``"auto"`` with the thresholds set) and check them against the
eager one.  A background
compile that outlives its run is stopped (``NEUROADAPT_COMPILE_DETACH=0``), so no compile keeps running
after the test that started it.

With ``pytest -n 2`` (pytest-xdist) each worker uses one torch thread, so two workers do not
oversubscribe two cores; the suite's tensors are small, where one thread is also the fastest.
"""
import os

import torch

os.environ.setdefault("NEUROADAPT_COMPILE_MIN_S", "1e12")
os.environ.setdefault("NEUROADAPT_CKERNEL_MIN_S", "1e12")
os.environ.setdefault("NEUROADAPT_COMPILE_DETACH", "0")
if os.environ.get("PYTEST_XDIST_WORKER"):
    torch.set_num_threads(1)
