"""Reproduce Ordóñez & Passino (2001): ``python papers_repro/ordonez2001/run.py [--quick] [--json]``.

Figures and ``results_<mode>.json`` go to ``papers_repro/ordonez2001/figures/``.  Same as
``neuroadapt reproduce ordonez2001``; the experiments live in :mod:`papers_repro.ordonez2001`.
"""
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))  # this checkout's packages

from neuroadapt.repro import reproduce  # noqa: E402

if __name__ == "__main__":
    here = os.path.dirname(os.path.abspath(__file__))
    tic = time.perf_counter()
    code = reproduce("ordonez2001", quick="--quick" in sys.argv, as_json="--json" in sys.argv,
                     out_dir=os.path.join(here, "figures"), progress=False)
    print(f"wall time {time.perf_counter() - tic:.1f} s", file=sys.stderr)
    sys.exit(code)
