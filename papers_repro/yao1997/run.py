"""Reproduce Yao & Tomizuka (1997): ``python papers_repro/yao1997/run.py [--quick] [--json] [--out DIR]``.

Thin wrapper around :func:`neuroadapt.repro.reproduce` (the same as ``neuroadapt reproduce yao1997``);
figures go to ``DIR/figures`` (default ``papers_repro/yao1997``), the measured numbers to
``DIR/results/yao1997_{quick,full}.json``.
"""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))  # this checkout's packages

from neuroadapt.repro import reproduce  # noqa: E402

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="quick mode (RK4 at 2 ms, the test suite's run)")
    ap.add_argument("--json", action="store_true", help="print the JSON summary as the last line")
    ap.add_argument("--out", default=os.path.dirname(os.path.abspath(__file__)))
    args = ap.parse_args()
    tic = time.perf_counter()
    code = reproduce("yao1997", quick=args.quick, as_json=args.json, out_dir=args.out)
    print(f"wall time {time.perf_counter() - tic:.1f} s", file=sys.stderr)
    sys.exit(code)
