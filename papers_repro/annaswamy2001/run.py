"""Reproduce Annaswamy et al. (2001): ``python papers_repro/annaswamy2001/run.py [--quick] [--json]``.

Thin wrapper around ``neuroadapt.repro.reproduce("annaswamy2001")``; full mode writes the
figures (layout of Figs. 9.5–9.7) and ``friction_full.json`` under ``results/``.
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
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results"))
    a = ap.parse_args()
    sys.exit(reproduce("annaswamy2001", quick=a.quick, as_json=a.json, out_dir=a.out))
