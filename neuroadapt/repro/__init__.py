"""Paper reproductions: the contract behind ``neuroadapt reproduce <id> [--quick] [--json]``.

Each paper is a module ``neuroadapt.repro.<id>`` exposing

    ``run(quick: bool, out_dir: str | None, progress: bool) -> list[Claim]``

that runs the paper's experiments (short ones in quick mode), writes figures under
``out_dir`` when given, and returns one :class:`Claim` per claim of the paper's sheet,
with the sheet's ids.  ``papers_repro/<id>/`` holds the configs, a script and
``REPORT.md``.

Statuses: ``PASS``, ``FAIL``, ``NOT REPRODUCED`` (REPORT.md shows why, with
measurements), ``FULL ONLY`` (quick mode cannot judge it), ``INFO`` (reported, not judged).
Exit code: 0 when no claim is FAIL, 1 when one is, 2 on usage errors.
"""
from __future__ import annotations

import importlib
import json
import sys
from dataclasses import asdict, dataclass
from typing import List, Optional

STATUSES = ("PASS", "FAIL", "NOT REPRODUCED", "FULL ONLY", "INFO")

#: paper id -> module path
PAPERS = {
    "nguyen2008": "neuroadapt.repro.nguyen2008",
    "yao1997": "neuroadapt.repro.yao1997",
    "hoseini_farrokhi": "neuroadapt.repro.hoseini_farrokhi",
    "annaswamy2001": "neuroadapt.repro.annaswamy2001",
    "tao2001": "neuroadapt.repro.tao2001",
    "ordonez2001": "neuroadapt.repro.ordonez2001",
    "adaptive_classics": "papers_repro.adaptive_classics",
}


@dataclass
class Claim:
    """One row of a reproduction table; every field a string."""

    id: str
    claim: str
    paper_value: str
    measured: str
    status: str

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"Claim {self.id}: status must be one of {STATUSES}, got {self.status!r}")
        for f in ("id", "claim", "paper_value", "measured"):
            setattr(self, f, str(getattr(self, f)))


def verdict(ok: bool) -> str:
    """``PASS`` or ``FAIL``."""
    return "PASS" if ok else "FAIL"


def available() -> List[str]:
    """Paper ids whose module is installed."""
    out = []
    for pid, mod in PAPERS.items():
        try:
            importlib.util.find_spec(mod)
        except ModuleNotFoundError:
            continue
        if importlib.util.find_spec(mod) is not None:
            out.append(pid)
    return out


def format_table(claims: List[Claim]) -> str:
    cols = ["id", "claim", "paper_value", "measured", "status"]
    heads = ["id", "claim", "paper", "measured", "status"]
    rows = [[getattr(c, k) for k in cols] for c in claims]
    width = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(heads)]
    width = [min(w, 60) for w in width]

    def fmt(r):
        return "  ".join((s if len(s) <= w else s[: w - 1] + "…").ljust(w) for s, w in zip(r, width))

    lines = [fmt(heads), "  ".join("-" * w for w in width)] + [fmt(r) for r in rows]
    return "\n".join(lines)


def reproduce(paper: str, quick: bool = False, as_json: bool = False, out_dir: Optional[str] = None,
              progress: bool = True, stream=None) -> int:
    """Run a paper's reproduction, print its claims table; returns the exit code."""
    stream = stream or sys.stdout
    if paper not in PAPERS:
        print(f"neuroadapt reproduce: unknown paper id {paper!r}; known: {', '.join(PAPERS)}", file=sys.stderr)
        return 2
    try:
        mod = importlib.import_module(PAPERS[paper])
    except ModuleNotFoundError as exc:
        if exc.name == PAPERS[paper]:
            print(f"neuroadapt reproduce: {paper} is not implemented in this version; available: "
                  f"{', '.join(available()) or 'none'}", file=sys.stderr)
            return 2
        raise
    claims = mod.run(quick=quick, out_dir=out_dir, progress=progress)
    print(f"{paper} ({'quick' if quick else 'full'} mode)", file=stream)
    print(format_table(claims), file=stream)
    if out_dir:
        print(f"figures and results in {out_dir}", file=stream)
    code = 1 if any(c.status == "FAIL" for c in claims) else 0
    if as_json:
        obj = {"paper": paper, "mode": "quick" if quick else "full", "claims": [asdict(c) for c in claims]}
        print(json.dumps(obj), file=stream)
    return code
