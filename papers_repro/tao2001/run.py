"""Reproduce Tao (2001), §10.8: ``python papers_repro/tao2001/run.py [--quick] [--json] [--out DIR]``.

Thin wrapper around :func:`neuroadapt.repro.reproduce` (the same as ``neuroadapt reproduce tao2001``);
figures go to ``DIR/figures`` (default ``papers_repro/tao2001``), the measured numbers to
``DIR/results/tao2001_{quick,full}.json``.
"""
import argparse
import os
import sys
import time

from neuroadapt.repro import reproduce

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="quick mode (C1-C4 and a shortened C5; the test suite's run)")
    ap.add_argument("--json", action="store_true", help="print the JSON summary as the last line")
    ap.add_argument("--out", default=os.path.dirname(os.path.abspath(__file__)))
    args = ap.parse_args()
    tic = time.perf_counter()
    code = reproduce("tao2001", quick=args.quick, as_json=args.json, out_dir=args.out)
    print(f"wall time {time.perf_counter() - tic:.1f} s", file=sys.stderr)
    sys.exit(code)
