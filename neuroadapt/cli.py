"""The ``neuroadapt`` command.

Subcommands::

    neuroadapt run CONFIG --out DIR [--set KEY=VALUE ...] [--overwrite] [--no-figures]
    neuroadapt list [KIND]
    neuroadapt demo [--out DIR]
    neuroadapt reproduce ID [--quick] [--json] [--out DIR]
    neuroadapt bench [ARGS ...]

Exit codes: 0 success; 1 a run whose every member diverged, or outputs that could not be written
(the results are saved elsewhere and the message says where); 2 a usage or configuration error (one
line on stderr, no traceback); 130 on SIGINT, 143 on SIGTERM; ``reproduce`` passes through its own
(0 no FAIL, 1 a FAIL, 2 usage); ``bench`` passes through ``neuroadapt.bench.main``'s.  See
``docs/cli.md``.
"""
from __future__ import annotations

import argparse
import importlib
import inspect
import sys
import textwrap
from typing import List, Optional, Sequence

from .errors import ConfigError, NeuroadaptError

PROG = "neuroadapt"

#: registry kind -> where a config names it
KIND_SECTIONS = {"plant": "plant", "network": "network", "law_term": "law.terms[]", "projection": "law.projection",
                 "controller": "controller", "reference": "reference", "ref_model": "ref_model",
                 "observer": "observer", "actuator": "actuators[]", "sensor": "sensor"}


def _err(cmd: str, msg: str) -> None:
    print(f"{PROG} {cmd}: error: {msg}", file=sys.stderr)


def _tty() -> bool:
    return sys.stdout.isatty() and sys.stderr.isatty()


# ---------------------------------------------------------------------------- --set overrides
def _set_path(cfg: dict, dotted: str, value) -> None:
    """``cfg["law"]["terms"][1]["sigma"] = value`` for ``dotted = "law.terms[1].sigma"``."""
    parts: List[object] = []
    for piece in dotted.split("."):
        while "[" in piece:
            head, _, rest = piece.partition("[")
            if head:
                parts.append(head)
            idx, _, piece = rest.partition("]")
            try:
                parts.append(int(idx))
            except ValueError:
                raise ConfigError(dotted, f"bad index [{idx}] in --set") from None
        if piece:
            parts.append(piece)
    if not parts:
        raise ConfigError("--set", f"empty key in {dotted!r}")
    cur = cfg
    for i, p in enumerate(parts[:-1]):
        nxt = parts[i + 1]
        if isinstance(p, int):
            if not isinstance(cur, list) or p >= len(cur):
                raise ConfigError(dotted, f"no list entry [{p}] to set")
            cur = cur[p]
        else:
            if not isinstance(cur, dict):
                raise ConfigError(dotted, f"{p!r} is not inside a mapping")
            if cur.get(p) is None:
                cur[p] = [] if isinstance(nxt, int) else {}
            cur = cur[p]
    last = parts[-1]
    if isinstance(last, int):
        if not isinstance(cur, list) or last >= len(cur):
            raise ConfigError(dotted, f"no list entry [{last}] to set")
        cur[last] = value
    else:
        if not isinstance(cur, dict):
            raise ConfigError(dotted, "is not inside a mapping")
        cur[last] = value


def apply_overrides(cfg: dict, sets: Sequence[str]) -> dict:
    """Apply ``KEY=VALUE`` strings (VALUE parsed as YAML) to a raw config."""
    from .config import loads

    for s in sets or ():
        key, eq, val = s.partition("=")
        if not eq or not key.strip():
            raise ConfigError("--set", f"expected KEY=VALUE (for example sim.T=5), got {s!r}")
        _set_path(cfg, key.strip(), loads(val, f"--set {key.strip()}"))
    return cfg


# ---------------------------------------------------------------------------- commands
def _metric_table(metrics: dict, max_rows: int = 8) -> str:
    from .sim.metrics import METRICS

    keys = [k for k in METRICS.table if k in metrics]
    B = len(metrics["diverged"])
    head = ["member"] + keys + ["diverged"]
    rows = [head]
    for b in range(min(B, max_rows)):
        row = [str(b)]
        for k in keys:
            v = metrics[k][b]
            row.append("nan" if v is None or v != v else f"{v:.4g}")
        d = metrics["diverged"][b]
        row.append(f"yes (t={metrics['diverged_time'][b]:.4g} s: {metrics['diverged_reason'][b]})" if d else "no")
        rows.append(row)
    w = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = ["  " + "  ".join(c.rjust(w[i]) if i else c.ljust(w[i]) for i, c in enumerate(r)) for r in rows]
    if B > max_rows:
        lines.append(f"  ... {B - max_rows} more member(s) in metrics.json")
    return "\n".join(lines)


def read_config(path) -> dict:
    """The mapping a config file holds (a file holding anything else is a :class:`ConfigError`)."""
    from .config import read

    raw = read(path)
    if raw is None:
        raise ConfigError("config", f"{path} is empty; a config is a mapping of sections (plant, controller, "
                                    f"sim, ...)")
    if not isinstance(raw, dict):
        kind = {str: "a string", list: "a list"}.get(type(raw), f"a {type(raw).__name__}")
        raise ConfigError("config", f"{path} holds {kind}, not a mapping of sections (plant, controller, sim, ...)")
    return raw


def cmd_run(args) -> int:
    from .runner import run_to_dir

    raw = read_config(args.config)
    if args.set:
        apply_overrides(raw, args.set)

    def log(msg):
        print(f"{PROG} run: {msg}", flush=True)

    out = run_to_dir(raw, args.out, overwrite=args.overwrite, figures=not args.no_figures,
                     progress=args.progress, log=log)
    names = ", ".join(sorted(__import__("os").path.basename(p) for p in out.files.values()))
    print(f"{PROG} run: wrote {out.out_dir}/ ({names}) in {out.wall_time:.1f} s")
    print(_metric_table(out.metrics))
    div = out.metrics["diverged"]
    if any(div):
        print(f"{PROG} run: {sum(div)} of {len(div)} member(s) diverged (their metrics cover the time before)")
    if div and all(div):
        _err("run", f"every member diverged; outputs written to {out.out_dir} (exit 1)")
        return 1
    return 0


def cmd_list(args) -> int:
    from . import registry
    from .config.core import describe_entry
    from .registry import signature

    kinds = [args.kind] if args.kind else list(registry.KINDS)
    width = 100
    for kind in kinds:
        entries = registry.entries(kind)
        if not entries:
            if args.kind:
                print(f"{kind}: none registered")
            continue
        print(f"{kind}  (config: {KIND_SECTIONS.get(kind, kind)}: {{type: NAME, ...}})")
        for name in sorted(entries):
            obj = entries[name]
            desc = describe_entry(obj)
            lines = textwrap.wrap(desc, width=width - 23) or [""]
            print(f"  {name:<20} {lines[0]}")
            for ln in lines[1:]:
                print(f"  {'':<20} {ln}")
            params, var_kw = signature(obj)
            shown = []
            for pname, p in params.items():
                if pname in ("plant", "network", "law") and kind in ("network", "controller", "observer",
                                                                     "actuator", "ref_model"):
                    continue
                if p.default is inspect.Parameter.empty:
                    shown.append(f"{pname} (required)")
                else:
                    d = p.default
                    shown.append(f"{pname}={d!r}")
            if var_kw:
                shown.append("**kwargs")
            text = "parameters: " + (", ".join(shown) if shown else "none")
            for line in textwrap.wrap(text, width=width - 23, break_on_hyphens=False) or [text]:
                print(f"  {'':<20} {line}")
        print()
    return 0


def cmd_demo(args) -> int:
    from .runner import run_demo

    run_demo(args.out, progress=args.progress, figures=not args.no_figures)
    return 0


def cmd_reproduce(args) -> int:
    from .repro import reproduce

    progress = _tty() if args.progress is None else args.progress
    stages = not getattr(args, "quiet", 0)  # stage lines on stderr, also into a log file; -q: none
    return int(reproduce(args.id, quick=args.quick, as_json=args.json, out_dir=args.out, progress=progress,
                         stages=stages))


def cmd_bench(argv: Sequence[str]) -> int:
    try:
        mod = importlib.import_module("neuroadapt.bench")
    except ModuleNotFoundError as exc:
        if exc.name == "neuroadapt.bench":
            _err("bench", "the benchmark module neuroadapt.bench is not part of this installation "
                          "(install a version that ships it)")
            return 2
        raise
    fn = getattr(mod, "main", None)
    if not callable(fn):
        _err("bench", "neuroadapt.bench has no main(argv) function")
        return 2
    rc = fn(list(argv))
    return 0 if rc is None else int(rc)


# ---------------------------------------------------------------------------- parser
def _verbosity(p: argparse.ArgumentParser) -> None:
    p.add_argument("-v", "--verbose", action="count", default=0, help="more messages on stderr")
    p.add_argument("-q", "--quiet", action="count", default=0, help="fewer messages on stderr")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = argparse.ArgumentParser(
        prog=PROG,
        description="neuroadapt: neural and classical adaptive control in one batched closed loop.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=textwrap.dedent("""\
            examples:
              neuroadapt demo                                   MRAC vs OCM on wing rock, figures in ./neuroadapt-demo
              neuroadapt run configs/wingrock_sigma.yaml --out runs/sigma
              neuroadapt run configs/wingrock_sigma.yaml --out runs/g100 --set law.Gamma=100 --set sim.T=5
              neuroadapt list plant                             registered plants and their parameters
              neuroadapt reproduce nguyen2008 --quick           a paper's claims, PASS/FAIL

            Config format: docs/config.md; commands: docs/cli.md."""))
    p.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    r = sub.add_parser("run", help="run a YAML config and write its outputs into a directory",
                       description="Run the experiment a YAML config describes and write, atomically, DIR/ with "
                                   "config.yaml (resolved: every default filled), trajectory.npz, metrics.json and "
                                   "run.png. Nothing is created if the config is bad or the run is killed.")
    r.add_argument("config", metavar="CONFIG", help="YAML experiment file (see docs/config.md)")
    r.add_argument("--out", "-o", metavar="DIR", required=True, help="output directory (must not exist unless "
                                                                      "--overwrite)")
    r.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="override one config value, VALUE in YAML (repeatable): --set sim.T=5 "
                        "--set law.terms[1].sigma=0.1")
    r.add_argument("--overwrite", action="store_true", help="replace DIR if it exists")
    r.add_argument("--no-figures", action="store_true", help="skip run.png")
    r.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: on for long runs on a terminal)")
    _verbosity(r)
    r.set_defaults(func=cmd_run)

    ls = sub.add_parser("list", help="list registered plants, networks, law terms, controllers, ... with parameters",
                        description="Print every registered block a config can name, with a one-line description "
                                    "and its parameters with their defaults.")
    from . import registry

    ls.add_argument("kind", nargs="?", choices=registry.KINDS, metavar="KIND",
                    help=f"only this kind ({', '.join(registry.KINDS)})")
    ls.set_defaults(func=cmd_list)

    d = sub.add_parser("demo", help="standard MRAC vs optimal control modification on wing rock (about 10 s)",
                       description="Run the built-in demo: wing rock, 7x7 RBF + bias, Gamma = 1e4, standard MRAC "
                                   "against OCM (nu = 0.02) in one batched run; prints RMS error and HF fraction "
                                   "of the control for both and writes the figures.")
    d.add_argument("--out", "-o", metavar="DIR", default="neuroadapt-demo",
                   help="output directory (default ./neuroadapt-demo; replaced if it holds an earlier demo)")
    d.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    d.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None, help="progress bar")
    _verbosity(d)
    d.set_defaults(func=cmd_demo)

    rp = sub.add_parser("reproduce", help="reproduce a paper's claims (PASS / FAIL table)",
                        description="Run a paper's reproduction and print each claim with the paper's value, ours "
                                    "and a status. Exit 0 when no claim is FAIL, 1 when one is, 2 on usage errors.")
    from .repro import PAPERS

    rp.add_argument("id", metavar="ID", help=f"paper id: {', '.join(PAPERS)}")
    rp.add_argument("--quick", action="store_true", help="short experiments (what the test suite runs)")
    rp.add_argument("--json", action="store_true", help="also print one JSON object on the last line")
    rp.add_argument("--out", "-o", metavar="DIR", default=None, help="write figures and results here")
    rp.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                    help="progress bars (default: on a terminal); the stage lines and claims are printed on "
                         "stderr as they come unless -q")
    _verbosity(rp)
    rp.set_defaults(func=cmd_reproduce)

    from .study.cli import add_plot_parser, add_sweep_parser

    add_sweep_parser(sub)
    add_plot_parser(sub)
    sub.add_parser("bench", help="benchmarks (arguments go to neuroadapt.bench; see 'neuroadapt bench --help')",
                   add_help=False)
    return p


class Terminated(BaseException):
    """Raised in the main thread when the process receives SIGTERM."""


def _on_sigterm(signum, frame):  # pragma: no cover - exercised in a subprocess test
    raise Terminated()


def _setup_logging(verbosity: int) -> None:
    """``neuroadapt: message`` lines on stderr for the library's log records and warnings."""
    import logging
    import warnings

    level = {0: logging.WARNING, 1: logging.INFO}.get(verbosity, logging.DEBUG if verbosity > 1 else logging.ERROR)
    logger = logging.getLogger("neuroadapt")
    logger.setLevel(level)
    if not any(getattr(h, "_neuroadapt_cli", False) for h in logger.handlers):
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter(f"{PROG}: %(message)s"))
        h._neuroadapt_cli = True
        logger.addHandler(h)
    logger.propagate = False

    def one_line(message, category, filename, lineno, file=None, line=None):
        text = str(message)
        text = text if text.startswith(PROG) else f"{PROG}: {text}"
        print(text.splitlines()[0] if text else text, file=file or sys.stderr)

    warnings.showwarning = one_line


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of the ``neuroadapt`` console script; returns the exit code.

    Exit codes: 0 success; 1 a run whose every member diverged, a reproduction with a FAIL claim, or
    outputs that could not be written (the message says where the results went); 2 a usage or
    configuration error; 130 interrupted (SIGINT); 143 terminated (SIGTERM).  Errors are one line on
    stderr, never a traceback.
    """
    import signal
    import threading

    argv = list(sys.argv[1:] if argv is None else argv)
    if threading.current_thread() is threading.main_thread():
        try:
            signal.signal(signal.SIGTERM, _on_sigterm)
        except (ValueError, OSError):  # pragma: no cover
            pass
    command = argv[0] if argv and not argv[0].startswith("-") else PROG
    try:
        return _main(argv)
    except KeyboardInterrupt:
        _err(command, "interrupted")
        return 130
    except Terminated:
        _err(command, "terminated")
        return 143


def _main(argv: list) -> int:
    if argv and argv[0] == "bench":
        return cmd_bench(argv[1:])
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    if args.command is None:
        parser.print_help()
        return 2
    _setup_logging(getattr(args, "verbose", 0) - getattr(args, "quiet", 0))
    from .runner import OutputError

    try:
        return int(args.func(args) or 0)
    except OutputError as exc:
        _err(args.command, str(exc))
        return 1
    except NeuroadaptError as exc:
        _err(args.command, str(exc))
        return 2
    except RecursionError:
        _err(args.command, "input nested too deeply to process")
        return 2
    except BrokenPipeError:  # output piped into a command that stopped reading (| head)
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
