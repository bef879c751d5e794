#!/usr/bin/env python
"""The wing-rock benchmark (same as ``neuroadapt bench``): ``python scripts/bench.py [--json] [--quick] ...``."""
import sys

from neuroadapt.bench import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
