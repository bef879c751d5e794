"""Run the Hoseini & Farrokhi reproduction: ``python papers_repro/hoseini_farrokhi/run.py [--quick]``.

Prints the claims table (same as ``neuroadapt reproduce hoseini_farrokhi``) and writes figures
(layout of the paper's Figs. 3-5, 7-8) and ``results.json`` under ``figures_quick/`` or ``figures_full/``.
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))  # this checkout's packages

from neuroadapt.repro import reproduce  # noqa: E402

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    here = os.path.dirname(os.path.abspath(__file__))
    out = os.path.join(here, "figures_quick" if a.quick else "figures_full")
    sys.exit(reproduce("hoseini_farrokhi", quick=a.quick, as_json=a.json, out_dir=out, progress=True))
