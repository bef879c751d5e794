"""Reproduce Tao (2001), §10.8: ``python papers_repro/tao2001/run.py [--quick] [--json] [--out DIR]``.

Thin wrapper around :func:`neuroadapt.repro.reproduce` (the same as ``neuroadapt reproduce tao2001``);
figures go to ``DIR/figures`` (default ``papers_repro/tao2001``), the measured numbers to
``DIR/results/tao2001_{quick,full}.json``.

Full mode runs its four experiments in worker processes (``NEUROADAPT_TAO2001_JOBS``, default
``min(3, CPUs)``); each writes ``DIR/results/tao2001_full_<experiment>.json`` when it finishes.
``--from-results DIR`` judges C1–C10 from those files (experiments run separately; a missing
one leaves its claims NOT REPRODUCED), with the same table, JSON line and exit code.
"""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))  # this checkout's packages

from neuroadapt.repro import reproduce  # noqa: E402

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="quick mode (C1-C4 and a shortened C5; the test suite's run)")
    ap.add_argument("--json", action="store_true", help="print the JSON summary as the last line")
    ap.add_argument("--out", default=os.path.dirname(os.path.abspath(__file__)))
    ap.add_argument("--from-results", metavar="DIR", help="judge the claims from DIR/results/tao2001_full_*.json")
    args = ap.parse_args()
    tic = time.perf_counter()
    if args.from_results:
        import json
        from dataclasses import asdict

        from neuroadapt.repro import format_table
        from papers_repro.tao2001.claims import claims_from_results
        claims = claims_from_results(args.from_results)
        print("tao2001 (full mode, from per-experiment results)")
        print(format_table(claims))
        if args.json:
            print(json.dumps({"paper": "tao2001", "mode": "full", "claims": [asdict(c) for c in claims]}))
        sys.exit(1 if any(c.status == "FAIL" for c in claims) else 0)
    code = reproduce("tao2001", quick=args.quick, as_json=args.json, out_dir=args.out)
    print(f"wall time {time.perf_counter() - tic:.1f} s", file=sys.stderr)
    sys.exit(code)
