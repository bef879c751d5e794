"""Short summaries of runs, trajectories, loops and blocks, as text (``repr``) and HTML (Jupyter).

Each ``*_summary`` function returns a title and a few ``(label, text)`` rows; :func:`as_text` and
:func:`as_html` lay them out.  A summary never prints arrays: shapes, names, engine and timing only.
"""
from __future__ import annotations

import html
from typing import Iterable, List, Tuple

import numpy as np

Rows = List[Tuple[str, str]]
#: Longest row of a text summary, characters (longer lists end with "…").
WIDTH = 100


def _shape(s) -> str:
    """``(2, 50)``, ``(2,)``, ``()`` of a shape tuple."""
    s = tuple(s)
    return "(" + ", ".join(str(int(d)) for d in s) + (",)" if len(s) == 1 else ")")


def _names(items: Iterable[str], width: int = WIDTH - 12) -> str:
    out, n = [], 0
    items = list(items)
    for i, it in enumerate(items):
        if n + len(it) + 2 > width:
            out.append(f"… ({len(items) - i} more)")
            break
        out.append(it)
        n += len(it) + 2
    return ", ".join(out)


def _seconds(s: float) -> str:
    s = float(s)
    if s == 0 or not np.isfinite(s):
        return f"{s:g} s"
    return f"{s * 1e3:.3g} ms" if abs(s) < 1 else f"{s:.4g} s"


def as_text(title: str, rows: Rows) -> str:
    return "\n".join([title] + [f"  {k}: {v}" for k, v in rows])


def as_html(title: str, rows: Rows) -> str:
    body = "".join(f"<tr><th style='text-align:left;padding-right:1em'>{html.escape(k)}</th>"
                   f"<td style='text-align:left'>{html.escape(v)}</td></tr>" for k, v in rows)
    return f"<div><b>{html.escape(title)}</b><table>{body}</table></div>"


# ---------------------------------------------------------------------------- summaries
def trajectory_summary(traj) -> Tuple[str, Rows]:
    t = np.asarray(traj.t)
    N = int(t.shape[0])
    span = f"t = {t[0]:g} … {t[-1]:g} s" if N else "no samples"
    meta = traj.meta
    every = ""
    if "dt" in meta and "record_every" in meta:
        every = f", every {_seconds(traj.sample_period)}"
    from ..sim.trajectory import LazySignals

    lazy = isinstance(traj.signals, LazySignals)  # streamed: shapes would read every signal from disk
    sig = [k if lazy else f"{k} {_shape_of(traj.signals, k)}" for k in traj.signals]
    return (f"Trajectory: {N} samples, {span}{every}, B = {traj.batch}",
            [("signals", f"{len(sig)}: " + _names(sig))])


def _shape_of(signals, k) -> str:
    """Per-member shape of a recorded ``(N, B, ...)`` signal."""
    try:
        a = signals[k]
    except KeyError:
        return "(?)"
    return _shape(a.shape[2:])


def result_summary(res) -> Tuple[str, Rows]:
    info, meta = res.info, res.trajectory.meta
    B = int(len(res.diverged))
    n = info.get("n_steps")
    dt = meta.get("dt")
    run = f"{n} steps" if n is not None else "?"
    if dt is not None:
        run += f" of {_seconds(dt)}"
    if meta.get("method"):
        run += f" ({meta['method']})"
    eng = str(info.get("engine", meta.get("engine", "?")))
    if info.get("fallback"):
        eng += f" ({info['fallback']})"
    timing = f"{res.wall_time:.3g} s stepping"
    if info.get("steps_per_s"):
        timing += f", {info['steps_per_s']:.3g} steps/s"
    if info.get("compile_s"):
        timing += f", compile {info['compile_s']:.3g} s"
    nd = int(np.sum(res.diverged))
    div = f"{nd} of {B}"
    if nd:
        first = int(np.argmax(res.diverged))
        div += f" (member {first} at t = {res.diverged_time[first]:g} s: {res.diverged_reason[first]})"
    tt, tr = trajectory_summary(res.trajectory)
    return (f"SimResult: B = {B}, {run}, engine {eng}",
            [("timing", timing), ("diverged", div), ("trajectory", tt[len("Trajectory: "):])] + tr
            + [("final state", _names(f"{k} {_shape(v.shape)}" for k, v in res.final_state.items()))])


def loop_summary(loop) -> Tuple[str, Rows]:
    blocks = ", ".join(f"{slot} {type(b).__name__}" for slot, b in loop.blocks.items())
    rows = [("blocks", blocks)]
    if loop.reference is not None:
        rows.append(("reference", type(loop.reference).__name__))
    cont = [f"{key} {_shape(shape)}" for key, _, _, _, shape, _ in loop.cont]
    rows.append(("continuous", f"{loop.n_cont} entries: " + _names(cont)))
    if loop.disc:
        rows.append(("discrete", _names(f"{key} {_shape(shape)}" for key, _, _, _, shape, _ in loop.disc)))
    return f"ClosedLoop: {len(loop.blocks)} blocks", rows


def block_summary(block) -> Tuple[str, Rows]:
    title = type(block).__name__ + (f" (slot {block.slot!r})" if block.slot else "")
    rows = []
    try:
        decl = block.state_decl()
    except (AttributeError, KeyError, TypeError, ValueError):  # shapes some blocks learn from the loop
        decl = None
        rows.append(("states", "known once the block is in a loop"))
    if decl:
        rows.append(("states", _names(f"{k} {_shape(d.shape)} {d.kind}" for k, d in decl.items())))
    bufs = [f"{k} {_shape(v.shape)}" for k, v in block.named_buffers()]
    if bufs:
        rows.append(("buffers", _names(bufs)))
    subs = [f"{k} {type(m).__name__}" for k, m in block.named_children()]
    if subs:
        rows.append(("modules", _names(subs)))
    return title, rows


