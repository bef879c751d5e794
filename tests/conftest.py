"""Suite-wide settings.

The engine ``"auto"`` picks must not depend on the measured step time (a test's bits would depend on
the machine's load), so the suite fixes both thresholds: ``NEUROADAPT_CKERNEL_MIN_S=0`` — an
``"auto"`` run of up to 8 members and 20 steps or more runs on the C kernel from its first step (built
before it, so its bits do not depend on whether an earlier test built the kernel), a larger batch
after its first 20 eager steps; what a user's runs longer than a few seconds get, at 0.3–1 s of trace
and build per loop shape — and ``NEUROADAPT_COMPILE_MIN_S`` out of reach (an
AOTInductor package costs 25–65 s per shape, more than the suite's runs gain).  A test that needs
another rule sets the variables itself; ``tests/test_engine.py`` and ``tests/test_ckernel.py`` choose
their engines explicitly (``compile=True``, ``"c"``, ``False``, or ``"auto"`` with the thresholds set)
and check them against the eager one.  A background
compile that outlives its run is stopped (``NEUROADAPT_COMPILE_DETACH=0``), so no compile keeps running
after the test that started it.

With ``pytest -n 2`` (pytest-xdist) each worker uses one torch thread, so two workers do not
oversubscribe two cores; the suite's tensors are small, where one thread is also the fastest.
"""
import os

import torch

os.environ.setdefault("NEUROADAPT_COMPILE_MIN_S", "1e12")
os.environ.setdefault("NEUROADAPT_CKERNEL_MIN_S", "0")
os.environ.setdefault("NEUROADAPT_COMPILE_DETACH", "0")
if os.environ.get("PYTEST_XDIST_WORKER"):
    torch.set_num_threads(1)
