"""Reproduce Nguyen, Krishnakumar & Boskovic (2008): ``python papers_repro/nguyen2008/run.py [--quick] [--json] [--out DIR]``.

Thin wrapper around :func:`neuroadapt.repro.reproduce` (the same as ``neuroadapt reproduce nguyen2008``).
Figures go to ``DIR/figures``, every measurement to ``DIR/results.json`` and the claims to
``DIR/claims.json`` (default ``DIR``: ``papers_repro/nguyen2008/out_{quick,full}``).
"""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))  # this checkout's packages

from neuroadapt.repro import reproduce  # noqa: E402

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="quick mode (short runs, coarse steps: the test suite's run)")
    ap.add_argument("--json", action="store_true", help="print the JSON summary as the last line")
    ap.add_argument("--out", default=None, help="output folder (figures/, results.json, claims.json)")
    args = ap.parse_args()
    here = os.path.dirname(os.path.abspath(__file__))
    out = args.out or os.path.join(here, "out_quick" if args.quick else "out_full")
    tic = time.perf_counter()
    code = reproduce("nguyen2008", quick=args.quick, as_json=args.json, out_dir=out)
    print(f"wall time {time.perf_counter() - tic:.1f} s", file=sys.stderr)
    sys.exit(code)
