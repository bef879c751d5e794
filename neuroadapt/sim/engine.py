"""The stepping engine of the closed loop: one functional step, run eagerly or compiled.

:class:`StepProgram` holds everything one integration step of a :class:`~neuroadapt.sim.ClosedLoop`
does — block outputs, ZOH sampling, the per-member delay ring buffer, every RK4 stage,
exact updates, discrete updates, the divergence guard (freeze + step + reason code) and
the metric accumulators — as a pure function ``carry -> carry`` of tensors.  The same
Python code serves both engines:

* **eager** (the reference): the step is called in a Python loop with the step index
  ``k`` as a Python ``int``; sampling and record instants are Python branches.
* **compiled**: the step is traced once with ``k`` as a 0-d tensor (every branch on
  ``k`` becomes a tensor select, so nothing recompiles per step), the block tensors it
  reads are lifted to graph inputs, constant sub-expressions are folded, small matrix
  products are rewritten as fusable reductions, and the traced step is run inside
  ``torch._higher_order_ops.while_loop`` under ``torch.compile`` (inductor).  One
  compiled call advances a whole chunk of steps (from one record instant to the
  next, at most ``chunk_steps``); on CPU inductor's C++ wrapper runs the loop itself,
  so there is no Python between steps.

Caches
------
In one process, a compiled chunk is reused for every run whose traced step has the
same graph and the same input shapes, dtypes and devices (block values are inputs,
so changing a gain or an initial condition does not recompile).  Across processes,
torch.compile's own caches apply: the AOTAutograd and Inductor FX-graph caches and the
compiled C++ kernels under ``torch._inductor`` 's cache directory (by default
``/tmp/torchinductor_<user>``); a warm start then costs the trace and the cache lookup
only.  :func:`compile_cache_info` reports where they live.

What compiles
-------------
A block compiles when its ``output``/``derivative``/``discrete_update``/``exact_update``
are tensor operations whose control flow does not depend on tensor *values*.  A Python
branch on a tensor value or ``.item()`` stops the trace; the loop then falls back to
the eager engine with one warning (see :func:`warn_once`).  ``discrete_update`` is
evaluated at every step in the compiled engine and selected at the sample instants,
so it must be a pure function of its arguments.
"""
from __future__ import annotations

import math
import operator
import os
import time as _time
import warnings
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import torch

from .metrics import METRICS, both, where

Tensor = torch.Tensor

#: Divergence reason codes recorded per member.
REASONS = {0: "", 1: "non-finite state", 2: "plant state exceeded bound"}

#: The metric accumulators of the carry (:data:`neuroadapt.sim.metrics.METRICS`).
ACC_NAMES = METRICS.accumulators

_WARNED: set = set()


def warn_once(key: str, message: str) -> None:
    """Emit ``message`` as a ``RuntimeWarning`` the first time ``key`` is seen in this process."""
    if key in _WARNED:
        return
    _WARNED.add(key)
    warnings.warn(message, RuntimeWarning, stacklevel=3)


_where, _and = where, both


@dataclass
class RunPlan:
    """Static description of one run (what the step needs besides the state)."""

    B: int
    dtype: torch.dtype
    device: torch.device
    method: str
    dt: float
    n_steps: int
    ns: int  # control samples every ns steps
    held: bool
    L: int  # ring buffer length (max delay in steps + 1)
    d_steps: Tensor  # (B,) long
    bound: float
    k_final: int
    has_e: bool
    p_u: int
    #: how the tracking error is formed: ``"e"`` (the controller's ``e``, no observer) or ``"e+x-xhat"``
    #: (an observer in the loop: the controller's ``e`` is of the estimate, ``e + x − x̂`` is of the plant)
    track: str = "e"
    #: an observer estimates the plant state: accumulate the estimation error ``x̂ − x`` too
    has_est: bool = False
    rec_states: List[Tuple[str, bool]] = field(default_factory=list)  # (key, as_norm)
    rec_sig: List[str] = field(default_factory=list)
    rec_shapes: Dict[str, Tuple[tuple, torch.dtype]] = field(default_factory=dict)


class StepProgram:
    """One step of a :class:`~neuroadapt.sim.ClosedLoop` as a function of a flat carry.

    The carry is an ordered ``dict`` of tensors:

    ``y`` (B, N) continuous state; ``disc/<key>`` discrete states; ``u_hold`` (B, p) the held
    command and ``buf`` (L, B, p) the delay ring buffer (sampled / delayed modes); ``alive``
    (B,) bool, ``div_step`` (B,) long (step after which a member was frozen, −1 if never),
    ``div_reason`` (B,) long (:data:`REASONS`); ``acc/<name>`` (B,) metric accumulators and
    ``u_prev`` (B, p); ``rec/<signal>`` the signals captured at the chunk's first step, for
    recording; ``d_steps`` (B,) the per-member delays in steps (delayed mode); ``k_final`` (B,) the
    first step of the final metric window.  Every entry holds
    its members along dim 0 except ``buf`` (dim 1), see :func:`member_dim`.
    """

    def __init__(self, loop, plan: RunPlan):
        from .integrators import STEPPERS

        self.loop = loop
        self.plan = plan
        self.stepper = STEPPERS[plan.method]
        self.ar = torch.arange(plan.B, device=plan.device)
        self.lidx = torch.arange(plan.L, device=plan.device).reshape(plan.L, 1, 1)
        self.cont = loop.cont
        self.disc_keys = [d[0] for d in loop.disc]

    # ------------------------------------------------------------------ helpers
    def time(self, k):
        P = self.plan
        if isinstance(k, int):
            return torch.tensor(k * P.dt, dtype=torch.float64, device=P.device).to(P.dtype)
        return (k.to(torch.float64) * P.dt).to(P.dtype)

    def per_from(self, y, disc):
        per = self.loop.unpack(y)
        for key, slot, name, *_ in self.loop.disc:
            per[slot][name] = disc[key]
        return per

    def record_states(self, y, disc) -> Dict[str, Tensor]:
        """The recorded states of a (y, disc) pair: ``{name: tensor}`` (norms for large states)."""
        B = self.plan.B
        per = self.per_from(y, disc)
        out = {}
        for key, as_norm in self.plan.rec_states:
            slot, name = key.split(".", 1)
            v = per[slot][name]
            if as_norm:
                out[key + ".norm"] = torch.linalg.vector_norm(v.reshape(B, -1), dim=1)
            else:
                out[key] = v
        return out

    def initial_carry(self, y0: Tensor, disc0: Dict[str, Tensor], u0: Tensor) -> Dict[str, Tensor]:
        P = self.plan
        B, dt_, dev = P.B, P.dtype, P.device
        c: Dict[str, Tensor] = {"y": y0.clone()}
        for key in self.disc_keys:
            c["disc/" + key] = disc0[key].clone()
        if P.held:
            c["u_hold"] = u0.clone()
            if P.L > 1:
                c["buf"] = u0.unsqueeze(0).repeat(P.L, 1, 1)
                c["d_steps"] = P.d_steps.clone()  # per-member delays travel with the members
        c["alive"] = torch.ones(B, dtype=torch.bool, device=dev)
        # an input rather than a constant of the traced step, so one compiled chunk serves every T
        c["k_final"] = torch.full((B,), P.k_final, dtype=torch.long, device=dev)
        c["div_step"] = torch.full((B,), -1, dtype=torch.long, device=dev)
        c["div_reason"] = torch.zeros(B, dtype=torch.long, device=dev)
        for n in ACC_NAMES:
            c["acc/" + n] = torch.zeros(B, dtype=dt_, device=dev)
        c["u_prev"] = u0.clone()
        for s in P.rec_sig:
            shape, dtype = P.rec_shapes[s]
            c["rec/" + s] = torch.zeros(shape, dtype=dtype, device=dev)
        return c

    # ------------------------------------------------------------------ metrics
    def accumulate(self, acc: Dict[str, Tensor], k, sig, u_applied, mask, u_prev, k_final=None):
        """Step-accurate metric accumulators (:meth:`neuroadapt.sim.metrics.MetricsContract.update`, the same
        arithmetic in both engines); returns the new ``u_prev``."""
        return METRICS.update(acc, k, sig, u_applied, mask, u_prev, self.plan, k_final)

    # ------------------------------------------------------------------ the step
    def step(self, k, k0, c: Dict[str, Tensor]) -> Dict[str, Tensor]:
        """Advance the carry ``c`` from step ``k`` to ``k + 1``.

        ``k`` is a Python int (eager engine) or a 0-d int64 tensor (traced); ``k0`` is the
        chunk's first step, at which the recorded signals are captured.
        """
        P = self.plan
        loop = self.loop
        B, dt = P.B, P.dt
        traced = not isinstance(k, int)
        t = self.time(k)
        y = c["y"]
        disc = {key: c["disc/" + key] for key in self.disc_keys}
        per = self.per_from(y, disc)
        sig1 = loop.outputs(t, per, None)
        out = dict(c)
        sample = True if P.ns == 1 else (k % P.ns == 0)
        u_now = None
        if P.held:
            u_hold = _where(sample, sig1["u"].reshape(B, P.p_u), c["u_hold"])
            if P.L > 1:
                slot = k % P.L
                if traced:
                    buf = torch.where(self.lidx == slot, u_hold.unsqueeze(0), c["buf"])
                else:
                    buf = c["buf"]
                    buf[slot] = u_hold
                u_now = buf[(k - c["d_steps"]) % P.L, self.ar]
                out["buf"] = buf
            else:
                u_now = u_hold
            out["u_hold"] = u_hold
            # the plant (through the actuators) receives the held / delayed command
            sig1["u_cmd"] = u_now
            sig1["u_plant"] = u_now
            for slot_name, blk in loop.blocks.items():
                if slot_name.startswith("act"):
                    sig1.update(blk.output(t, per[slot_name], sig1))
        new_disc = None
        if self.disc_keys and sample is not False:
            new_disc = {}
            for slot_name, blk in loop.blocks.items():
                for name, v in blk.discrete_update(t, per[slot_name], sig1).items():
                    new_disc[f"{slot_name}.{name}"] = v

        # record capture (signals at the chunk's first step)
        first = k == k0
        for s in P.rec_sig:
            shape, dtype = P.rec_shapes[s]
            out["rec/" + s] = _where(first, sig1[s].reshape(shape).to(dtype), c["rec/" + s])

        acc = {n: c["acc/" + n] for n in ACC_NAMES}
        out["u_prev"] = self.accumulate(acc, k, sig1, sig1["u_cmd"], c["alive"], c["u_prev"],
                                        c["k_final"] if traced else None)
        for n in ACC_NAMES:
            out["acc/" + n] = acc[n]

        stage = [True]

        def f(tt, yy):
            if stage[0]:
                stage[0] = False
                return loop.derivatives(tt, per, sig1, B), sig1
            p2 = self.per_from(yy, disc)
            s2 = loop.outputs(tt, p2, u_now)
            return loop.derivatives(tt, p2, s2, B), s2

        y_new, _ = self.stepper(f, t, y, dt)

        if loop.exact_blocks:
            p_new = loop.unpack(y_new)
            cols = {}
            for slot_name, blk in loop.exact_blocks:
                upd = blk.exact_update(t, dt, p_new[slot_name], sig1)
                if upd:
                    for key, s_, name, off, shape, size in self.cont:
                        if s_ == slot_name and name in upd:
                            cols[off] = upd[name].reshape(B, -1).to(y_new.dtype)
            if cols:
                y_new = torch.cat([cols.get(off, y_new[:, off:off + size])
                                   for key, s_, name, off, shape, size in self.cont], dim=1)

        # --- divergence guard: freeze, flag with the step and the reason
        bad = ~torch.isfinite(y_new).all(1)
        reason = torch.where(bad, 1, 0)
        if loop._plant_slice is not None:
            a, b = loop._plant_slice
            over = (y_new[:, a:b].abs() > P.bound).any(1) & ~bad
            reason = torch.where(over, 2, reason)
            bad = bad | over
        alive = c["alive"]
        newly = alive & bad
        if traced:
            out["div_step"] = torch.where(newly, k + 1, c["div_step"])
            out["div_reason"] = torch.where(newly, reason, c["div_reason"])
            alive = alive & ~bad
            out["y"] = torch.where(alive.unsqueeze(1), y_new, y)
            if new_disc is not None:
                keep = _and(sample, alive)
                for key, v in new_disc.items():
                    mk = keep.reshape((B,) + (1,) * (v.ndim - 1))
                    out["disc/" + key] = torch.where(mk, v.to(c["disc/" + key].dtype), c["disc/" + key])
        else:
            if bool(newly.any()):
                out["div_step"] = torch.where(newly, k + 1, c["div_step"])
                out["div_reason"] = torch.where(newly, reason, c["div_reason"])
                alive = alive & ~bad
            all_alive = bool(alive.all())
            out["y"] = y_new if all_alive else torch.where(alive.unsqueeze(1), y_new, y)
            if new_disc is not None:
                for key, v in new_disc.items():
                    v = v.to(c["disc/" + key].dtype)
                    if all_alive:
                        out["disc/" + key] = v
                    else:
                        mk = alive.reshape((B,) + (1,) * (v.ndim - 1))
                        out["disc/" + key] = torch.where(mk, v, c["disc/" + key])
        out["alive"] = alive
        return out


# ====================================================================== graph passes
_aten = torch.ops.aten


def _mm_small(a, b):
    """``a @ b`` as a broadcast product + sum when the inner dimension is small or it is a
    matrix–vector product: inductor then fuses it with its neighbours instead of calling BLAS."""
    if a.shape[1] <= 16 or a.shape[0] == 1 or b.shape[1] == 1:
        return (a.unsqueeze(2) * b.unsqueeze(0)).sum(1)
    return NotImplemented


def _bmm_small(a, b):
    if a.shape[2] <= 16 or a.shape[1] == 1 or b.shape[2] == 1:
        return (a.unsqueeze(3) * b.unsqueeze(1)).sum(2)
    return NotImplemented


def _addmm_small(c, a, b, beta=1, alpha=1):
    if a.shape[1] <= 16 or a.shape[0] == 1 or b.shape[1] == 1:
        return beta * c + alpha * (a.unsqueeze(2) * b.unsqueeze(0)).sum(1)
    return NotImplemented


def _mv_small(a, v):
    return (a * v.unsqueeze(0)).sum(1)


#: Decompositions applied while tracing the step.
DECOMPOSITIONS = {_aten.mm.default: _mm_small, _aten.bmm.default: _bmm_small,
                  _aten.addmm.default: _addmm_small, _aten.mv.default: _mv_small}

_VIEW_OPS = {_aten.view.default, _aten._unsafe_view.default, _aten.reshape.default, _aten.slice.Tensor,
             _aten.select.int, _aten.expand.default, _aten.permute.default, _aten.t.default,
             _aten.transpose.int, _aten.squeeze.dim, _aten.squeeze.dims, _aten.squeeze.default,
             _aten.unsqueeze.default, _aten.alias.default, _aten.diagonal.default, _aten.as_strided.default,
             _aten.unbind.int, _aten.split.Tensor, _aten.split_with_sizes.default, _aten.detach.default}


def _pure(target) -> bool:
    if target is operator.getitem:
        return True
    if not isinstance(target, torch._ops.OpOverload):
        return False
    if target._schema.is_mutable:
        return False
    if torch.Tag.nondeterministic_seeded in target.tags:
        return False
    if target in (_aten.empty.memory_format, _aten.empty_strided.default, _aten.empty_like.default):
        return False
    return True


def _numel(v) -> int:
    if isinstance(v, torch.Tensor):
        return v.numel()
    return -1


def lift_and_fold(gm: torch.fx.GraphModule, fold_limit: int = 4096) -> Tuple[torch.fx.GraphModule, List[Tensor]]:
    """Turn the tensor constants of a traced step into inputs, folding constant sub-expressions.

    Every ``get_attr`` tensor becomes a placeholder; every node computed from constants
    only (transposes, dtype casts, ``c * c`` sums, Γ-scalings …) is evaluated once here,
    contiguous, and passed as an input instead, unless it is larger than its inputs and
    than ``fold_limit`` elements (a broadcast is cheaper to recompute than to stream).
    Returns the rewritten module (inputs: the original placeholders, then the constants)
    and the constant values, each a distinct contiguous tensor (no two inputs alias).
    """
    g = gm.graph
    placeholders = [n for n in g.nodes if n.op == "placeholder"]
    last = placeholders[-1]
    values: Dict[torch.fx.Node, object] = {}
    const_ph = []
    for n in list(g.nodes):
        if n.op == "get_attr":
            val = operator.attrgetter(n.target)(gm)
            if not isinstance(val, torch.Tensor):
                continue
            with g.inserting_after(last):
                ph = g.placeholder(f"const_{len(const_ph)}")
            last = ph
            ph.meta.update(n.meta)
            n.replace_all_uses_with(ph)
            g.erase_node(n)
            values[ph] = val
            const_ph.append(ph)
    const = set(const_ph)
    for n in g.nodes:
        if n.op != "call_function" or not _pure(n.target):
            continue
        ins = n.all_input_nodes
        if not all(i in const for i in ins):
            continue
        val = n.meta.get("val")
        if n.target is operator.getitem:
            const.add(n)
            continue
        if not isinstance(val, torch.Tensor):
            if isinstance(val, (tuple, list)):
                const.add(n)
            continue
        lim = max([fold_limit] + [_numel(i.meta.get("val")) for i in ins])
        if val.numel() <= lim:
            const.add(n)
    # evaluate the constant subgraph
    for n in g.nodes:
        if n in const and n.op == "call_function":
            args = torch.fx.node.map_arg(n.args, lambda a: values[a])
            kwargs = torch.fx.node.map_arg(n.kwargs, lambda a: values[a])
            values[n] = n.target(*args, **kwargs)
    boundary = [n for n in g.nodes if n in const and isinstance(values.get(n), torch.Tensor)
                and any(u not in const for u in n.users)]
    new_vals: List[Tensor] = []
    last = [n for n in g.nodes if n.op == "placeholder"][-1]
    for i, n in enumerate(boundary):
        with g.inserting_after(last):
            ph = g.placeholder(f"folded_{i}")
        last = ph
        ph.meta.update(n.meta)
        n.replace_all_uses_with(ph, delete_user_cb=lambda u: u not in const)
        new_vals.append(values[n])
    # drop the now unused constant nodes and placeholders
    g.eliminate_dead_code()
    for ph in const_ph:
        if not ph.users:
            g.erase_node(ph)
    # every input a distinct, contiguous storage (while_loop rejects aliasing inputs)
    out_vals = []
    storages = set()
    for v in new_vals:
        v = v.contiguous()
        sid = (v.device, v.untyped_storage().data_ptr())
        if sid in storages:
            v = v.clone()
            sid = (v.device, v.untyped_storage().data_ptr())
        storages.add(sid)
        out_vals.append(v)
    # outputs must not alias inputs or each other
    outn = next(n for n in g.nodes if n.op == "output")
    new_args = []
    used = set()
    for a in outn.args[0]:
        if isinstance(a, torch.fx.Node) and (a.op == "placeholder" or a.target in _VIEW_OPS or a in used):
            with g.inserting_before(outn):
                a = g.call_function(_aten.clone.default, (a,))
        used.add(a)
        new_args.append(a)
    outn.args = (tuple(new_args),)
    g.lint()
    gm.recompile()
    return gm, out_vals


class Packer:
    """Packs a dict of tensors into one flat 1-D tensor per dtype (and back, as views).

    The compiled chunk carries a handful of pools instead of dozens of tensors: every
    loop-carried tensor costs the C++ driver a handle per iteration.
    """

    def __init__(self, example: Dict[str, Tensor]):
        self.names = list(example)
        self.shapes = {n: tuple(v.shape) for n, v in example.items()}
        self.dtypes: List[torch.dtype] = []
        self.groups: Dict[torch.dtype, List[str]] = {}
        for n, v in example.items():
            if v.dtype not in self.groups:
                self.groups[v.dtype] = []
                self.dtypes.append(v.dtype)
            self.groups[v.dtype].append(n)
        self.sizes = {dt: [math.prod(self.shapes[n]) for n in names] for dt, names in self.groups.items()}

    def pack(self, d: Dict[str, Tensor]) -> List[Tensor]:
        return [torch.cat([d[n].reshape(-1) for n in self.groups[dt]]) for dt in self.dtypes]

    def unpack(self, pools: Sequence[Tensor]) -> Dict[str, Tensor]:
        out = {}
        for dt, pool in zip(self.dtypes, pools):
            off = 0
            for n in self.groups[dt]:
                shape = self.shapes[n]
                size = 1
                for sz in shape:
                    size *= int(sz)
                out[n] = pool[off:off + size].view(shape)
                off += size
        return out

    def views(self, pools: Sequence[Tensor]) -> Dict[str, Tensor]:
        """:meth:`unpack` for concrete pools, in fewer calls (one split per pool; not for tracing)."""
        out = {}
        for dt, pool in zip(self.dtypes, pools):
            for n, part in zip(self.groups[dt], pool.split_with_sizes(self.sizes[dt])):
                out[n] = part.view(self.shapes[n])
        return out


class PoolCarry(dict):
    """A carry returned by a compiled chunk: its entries are views of the chunk's output pools.

    Handed back to the same chunk unchanged, the pools are used as they are (no re-packing);
    in-place writes into an entry land in the pools (views share memory), and replacing an entry
    marks the carry ``dirty`` so that it is packed again.
    """

    def __init__(self, entries: Dict[str, Tensor], pools: Sequence[Tensor], owner: object):
        super().__init__(entries)
        self.pools = list(pools)
        self.owner = owner
        self.dirty = False

    def __setitem__(self, key, value):
        self.dirty = True
        super().__setitem__(key, value)

    def __delitem__(self, key):
        self.dirty = True
        super().__delitem__(key)

    def pools_for(self, owner: object) -> Optional[List[Tensor]]:
        """The pools, when this carry came from ``owner`` and was not changed since."""
        return self.pools if (self.owner is owner and not self.dirty) else None


def pool_constants(gm: torch.fx.GraphModule, n_lead: int, values: List[Tensor]):
    """Replace the constant placeholders (after the first ``n_lead``) by views of one pool per dtype."""
    g = gm.graph
    phs = [n for n in g.nodes if n.op == "placeholder"]
    lead, cph = phs[:n_lead], phs[n_lead:]
    assert len(cph) == len(values)
    groups: Dict[tuple, list] = {}
    order = []
    for ph, v in zip(cph, values):
        key = (v.dtype, str(v.device))
        if key not in groups:
            groups[key] = []
            order.append(key)
        groups[key].append((ph, v))
    pools = []
    last = lead[-1]
    for gi, key in enumerate(order):
        with g.inserting_after(last):
            pph = g.placeholder(f"const_pool_{gi}")
        last = pph
        vals = [v.reshape(-1) for _, v in groups[key]]
        pool = torch.cat(vals) if vals else torch.zeros(0)
        pools.append(pool)
        off = 0
        for ph, v in groups[key]:
            n = v.numel()
            with g.inserting_before(next(iter(ph.users)) if ph.users else ph):
                sl = g.call_function(_aten.slice.Tensor, (pph, 0, off, off + n))
                vw = g.call_function(_aten.view.default, (sl, list(v.shape)))
            ph.replace_all_uses_with(vw)
            off += n
    # users may precede the insertion point of later views: sort topologically by rebuilding
    for ph in cph:
        g.erase_node(ph)
    _topo_sort(g)
    g.lint()
    gm.recompile()
    return gm, pools


def _topo_sort(g: torch.fx.Graph) -> None:
    """Reorder ``g`` so that every node follows its inputs (placeholders first)."""
    nodes = list(g.nodes)
    placed = set()
    order = []

    def visit(n):
        if n in placed:
            return
        for i in n.all_input_nodes:
            visit(i)
        placed.add(n)
        order.append(n)

    for n in nodes:
        if n.op == "placeholder":
            visit(n)
    for n in nodes:
        visit(n)
    prev = None
    for n in order:
        if prev is not None and prev.next is not n:
            prev.append(n)
        prev = n


# ====================================================================== compiled runner
_COMPILED: Dict[tuple, Callable] = {}
#: Bump when the generated chunk's calling convention changes (part of the cache key).
ENGINE_VERSION = "2"
#: Inductor settings of the CPU kernels (part of the cache key).  No vectorised loop tails: the
#: per-member (B, 2) arrays of a second-order plant would otherwise run as 8-lane masked vectors
#: holding 2 values (a masked load/store is a copy through a temporary); ``fp-contract=fast`` lets
#: the compiler fuse multiply-adds (results differ from the eager engine by rounding only).  On the
#: wing-rock benchmark, one block of 256 members on one thread: 542 k run-steps/s with inductor's
#: defaults, 605 k without tail vectorisation, 684 k with both settings.
CPU_INDUCTOR_CONFIGS = {"cpp.enable_loop_tail_vec": False, "cpp.enable_floating_point_contract_flag": "fast"}


def _meta(v: Tensor) -> tuple:
    return (tuple(v.shape), str(v.dtype), str(v.device), tuple(v.stride()))


def cache_dir() -> str:
    """Directory of the compiled-chunk cache (``NEUROADAPT_CACHE_DIR``, default ``<inductor cache>/neuroadapt``)."""
    d = os.environ.get("NEUROADAPT_CACHE_DIR")
    if not d:
        try:
            from torch._inductor.runtime.cache_dir_utils import cache_dir as _icd

            d = os.path.join(_icd(), "neuroadapt")
        except Exception:  # pragma: no cover - private API moved
            import tempfile

            d = os.path.join(tempfile.gettempdir(), "neuroadapt_cache")
    return d


def compile_cache_info() -> dict:
    """What the compiled engine caches and where (see the module docstring)."""
    d = cache_dir()
    n = len([f for f in os.listdir(d) if f.endswith(".pt2")]) if os.path.isdir(d) else 0
    return {"cache_dir": d, "packages_on_disk": n, "in_process_entries": len(_COMPILED)}


def compile_available(device: torch.device) -> Optional[str]:
    """``None`` when the compiled engine can be tried on ``device``, else the reason it cannot."""
    if os.environ.get("NEUROADAPT_COMPILE", "").lower() in ("0", "false", "no", "off"):
        return "disabled by NEUROADAPT_COMPILE"
    try:
        import torch._inductor  # noqa: F401
        from torch._higher_order_ops import while_loop  # noqa: F401
        from torch.fx.experimental.proxy_tensor import make_fx  # noqa: F401
        if not hasattr(torch._inductor, "aoti_compile_and_package"):
            return "torch._inductor.aoti_compile_and_package is not available in this torch"
    except Exception as exc:
        return f"torch compilation stack not importable ({type(exc).__name__}: {exc})"
    if device.type == "cpu":
        import shutil

        cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++") or shutil.which("clang++")
        if not cxx:
            return "no C++ compiler found for inductor's CPU backend"
    return None


class _Chunk(torch.nn.Module):
    """``forward(k0, k1, *carry, *consts)``: the traced step run for k = k0 .. k1 − 1 in a while loop."""

    def __init__(self, gm: torch.fx.GraphModule, n_carry: int):
        super().__init__()
        self.gm = gm
        self.n_carry = n_carry

    def forward(self, k0, k1, *args):
        from torch._higher_order_ops import while_loop

        n = self.n_carry
        carry, consts = args[:n], args[n:]

        def cond(k, *c):
            return k < k1

        def body(k, *c):
            return tuple(self.gm(k, k0, *c, *consts))

        out = while_loop(cond, body, (k0.clone(),) + tuple(carry))
        return tuple(out[1:])


class CompiledChunk:
    """A compiled ``chunk(k0, k1, carry) -> carry`` running steps ``k0 .. k1 - 1`` of a program.

    The step is traced with :func:`torch.fx.experimental.proxy_tensor.make_fx` (fake tensors, so a
    branch on a tensor value fails the trace instead of being baked in), rewritten by
    :func:`lift_and_fold`, exported with :func:`torch.export.export` and compiled ahead of time by
    AOTInductor (``torch._inductor.aoti_compile_and_package``): C++ kernels and a C++ driver that
    runs the while loop, for CPU; Triton kernels for CUDA.  Packages are kept under
    :func:`cache_dir`, keyed by a hash of the traced graph, the input shapes/dtypes/devices, the
    thread count and the torch version, and loaded on a later run with the same key (inductor's
    own FX-graph cache does not take graphs with a ``while_loop``).

    The loop-carried state travels as one flat pool per dtype (:class:`Packer`) and the lifted
    constants likewise (:func:`pool_constants`): the C++ driver of the while loop assigns a tensor
    handle per carried tensor per iteration, so three pools instead of a few dozen tensors cut the
    fixed per-step cost (about 1.3x more steps/s at B = 1 on the wing-rock case, bit-identical
    results).
    """

    def __init__(self, program: StepProgram, carry0: Dict[str, Tensor], threads: Optional[int] = None,
                 runners: int = 1, forbid_size: Optional[int] = None):
        from torch.fx.experimental.proxy_tensor import make_fx

        self.threads = int(threads) if threads else torch.get_num_threads()
        self.runners = max(1, int(runners))
        self.names = list(carry0)
        dev = program.plan.device
        self.packer = packer = Packer(carry0)
        n_pools = len(packer.dtypes)

        def flat_step(k, k0, *pools):
            c = packer.unpack(pools)
            out = program.step(k, k0, c)
            return (k + 1,) + tuple(packer.pack(out))

        k_ex = torch.zeros((), dtype=torch.long, device=dev)
        pools0 = packer.pack(carry0)
        tic = _time.perf_counter()
        with torch.no_grad():
            gm = make_fx(flat_step, tracing_mode="fake", decomposition_table=DECOMPOSITIONS,
                         _allow_non_fake_inputs=True)(k_ex, k_ex.clone(), *pools0)
            if forbid_size is not None:
                _check_no_member_constants(gm, forbid_size)
            gm, consts = lift_and_fold(gm)
            gm, self.consts = pool_constants(gm, 2 + n_pools, consts)
        self.trace_s = _time.perf_counter() - tic
        self.n_carry = n_pools
        self._like = [torch.empty(v.shape, dtype=v.dtype, device="meta") for v in pools0]
        import hashlib

        h = hashlib.sha256()
        for part in (ENGINE_VERSION, torch.__version__, gm.code, str(dev), str(self.threads), repr(CPU_INDUCTOR_CONFIGS),
                     repr([_meta(v) for v in pools0]), repr([_meta(v) for v in self.consts])):
            h.update(part.encode())
            h.update(b"\0")
        self.key = h.hexdigest()[:32]
        self.gm = gm
        self.cached: Optional[str] = None
        self.compile_s = 0.0
        self.n_calls = 0
        self.fn = None

    def load_or_compile(self, carry: Dict[str, Tensor]) -> None:
        """Load the package from the in-process or on-disk cache, or export and compile it."""
        mkey = (self.key, self.runners)
        if mkey in _COMPILED:
            self.fn, self.cached = _COMPILED[mkey], "memory"
            return
        d = cache_dir()
        path = os.path.join(d, f"chunk-{self.key}.pt2")
        tic = _time.perf_counter()
        if not os.path.exists(path):
            os.makedirs(d, exist_ok=True)
            dev = carry["y"].device
            k0 = torch.zeros((), dtype=torch.long, device=dev)
            args = (k0, k0 + 1, *self.packer.pack(carry), *self.consts)
            with torch.no_grad(), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ep = torch.export.export(_Chunk(self.gm, self.n_carry), args, strict=False)
                tmp = os.path.join(d, f".chunk-{self.key}-{os.getpid()}.pt2")
                configs = dict(CPU_INDUCTOR_CONFIGS, **{"cpp.threads": self.threads}) if dev.type == "cpu" else {}
                torch._inductor.aoti_compile_and_package(ep, package_path=tmp, inductor_configs=configs)
            os.replace(tmp, path)
        else:
            self.cached = "disk"
        self.fn = None
        if self.runners > 1 and carry["y"].device.type == "cpu":
            self.fn = self._c_runner(path)
        if self.fn is None:
            self.fn = torch._inductor.aoti_load_package(path)
        _COMPILED[mkey] = self.fn
        self.compile_s = _time.perf_counter() - tic

    def _c_runner(self, path: str) -> Optional[Callable]:
        """The package run through AOTInductor's C interface (concurrent calls from several threads;
        the Python loader holds the GIL), or ``None`` (with one warning) where that is unavailable."""
        from .aoti_c import ContainerRunner, UnsupportedPackage, extract_library

        so = path[:-4] + ".so"
        try:
            if not os.path.exists(so):
                extract_library(path, so)
            runner = ContainerRunner(so, self.runners)
        except (UnsupportedPackage, OSError) as exc:
            warn_once("aoti-c:" + type(exc).__name__,
                      f"neuroadapt: member blocks run one at a time ({exc}); the Python loader of "
                      f"AOTInductor packages holds the GIL")
            return None
        like = self._like
        return lambda *args: runner(args, like)

    def __call__(self, k0: int, k1: int, carry: Dict[str, Tensor]) -> Dict[str, Tensor]:
        if self.fn is None:
            self.load_or_compile(carry)
        dev = carry["y"].device
        a = torch.tensor(k0, dtype=torch.long, device=dev)
        b = torch.tensor(k1, dtype=torch.long, device=dev)
        pools = carry.pools_for(self) if isinstance(carry, PoolCarry) else None
        if pools is None:
            pools = self.packer.pack(carry)
        with torch.no_grad():
            out = self.fn(a, b, *pools, *self.consts)
        self.n_calls += 1
        return PoolCarry(self.packer.views(out), out, self)

    def close(self) -> None:
        """Nothing to release (the runner protocol of ``ClosedLoop._run``; see :meth:`BlockedChunk.close`)."""


# ====================================================================== member blocks (CPU)
#: Continuous-state entries per compiled block on CPU (members x state width) when
#: ``ClosedLoop.simulate(block_size=None)``: small enough for a block's working set to stay in the
#: core's L2 cache over a whole chunk, large enough that the driver's fixed cost per step (≈ 30 µs)
#: is a small part of a block-step.  On the wing-rock benchmark (54 states per member),
#: single-threaded, B = 128 / 256 / 512 / 1024 ran at 458 k / 520 k / 479 k / 393 k run-steps/s:
#: 256 members x 54 states.
DEFAULT_BLOCK_ELEMENTS = 256 * 54
#: Most members per block.
MAX_BLOCK = 1024
#: Fewest members per block when a batch is split only to occupy every thread.
MIN_BLOCK = 16


class NotBatchGeneric(RuntimeError):
    """The traced step reads a tensor with one entry per member, so it cannot run on member blocks."""


def member_dim(name: str) -> int:
    """The dimension of carry entry ``name`` that indexes the members (``buf`` is ``(L, B, p)``)."""
    return 1 if name == "buf" else 0


def block_plan(plan: RunPlan, b: int) -> RunPlan:
    """``plan`` for a block of ``b`` members (the per-member delays travel in the carry)."""
    import dataclasses

    shapes = {k: ((b,) + tuple(shape[1:]), dt) for k, (shape, dt) in plan.rec_shapes.items()}
    return dataclasses.replace(plan, B=b, d_steps=plan.d_steps[:b], rec_shapes=shapes)


def default_block_size(width: int) -> int:
    """Members per block for a continuous state of ``width`` entries per member."""
    return max(MIN_BLOCK, min(MAX_BLOCK, DEFAULT_BLOCK_ELEMENTS // max(1, int(width))))


def plan_blocks(B: int, threads: int, block_size: Optional[int] = None, width: int = 54) -> int:
    """Number of member blocks for a CPU run of ``B`` members on ``threads`` threads.

    ``ceil(B / block_size)`` blocks (``block_size`` default :func:`default_block_size` of the state
    ``width``: 256 members for the 54 states of the wing-rock benchmark; ``0`` disables blocking),
    at least one per thread when every block keeps :data:`MIN_BLOCK` members, and a multiple of
    ``threads`` so that the threads get equal shares.
    """
    bs = default_block_size(width) if block_size is None else int(block_size)
    if bs <= 0 or B < 2:
        return 1
    nb = -(-B // bs)
    if threads > 1 and B >= MIN_BLOCK * threads:
        nb = max(nb, threads)
    if nb > 1 and threads > 1:
        nb = -(-nb // threads) * threads
    return max(1, min(nb, B))


def _check_no_member_constants(gm: torch.fx.GraphModule, B: int) -> None:
    """Raise :class:`NotBatchGeneric` when a tensor the traced step reads has a dimension of size ``B``.

    Per-member parameters of blocks are ``(B, ...)`` tensors; a block trace would read the whole
    batch's values, so such a step runs as one kernel over all members instead.  A shared tensor
    that merely has a dimension of size ``B`` is refused as well (safe, only slower).
    """
    for n in gm.graph.nodes:
        if n.op != "get_attr":
            continue
        v = operator.attrgetter(n.target)(gm)
        if isinstance(v, torch.Tensor) and B in tuple(v.shape):
            raise NotBatchGeneric(f"the step reads a tensor of shape {tuple(v.shape)} (a per-member "
                                  f"parameter of the {B} members?)")


class BlockCarry(dict):
    """The carry of a blocked run: the blocks' :class:`PoolCarry` s, joined entry by entry when read.

    Handed back to the same :class:`BlockedChunk` unchanged, the blocks continue from their own
    pools (no split, no join, no packing); replacing an entry marks it ``dirty``.  A joined entry
    is a copy: written into in place, it does not reach the blocks (replace it instead).
    """

    def __init__(self, parts: List["PoolCarry"], owner: "BlockedChunk"):
        super().__init__()
        self.parts = parts
        self.owner = owner
        self.dirty = False

    def __missing__(self, name):
        if name not in self.owner.names:
            raise KeyError(name)
        v = self.owner.join_entry(self.parts, name)
        dict.__setitem__(self, name, v)
        return v

    def __contains__(self, name) -> bool:
        return name in self.owner.names

    def __iter__(self):
        return iter(self.owner.names)

    def __len__(self) -> int:
        return len(self.owner.names)

    def keys(self):
        return list(self.owner.names)

    def items(self):
        return [(n, self[n]) for n in self.owner.names]

    def values(self):
        return [self[n] for n in self.owner.names]

    def get(self, name, default=None):
        return self[name] if name in self.owner.names else default

    def __setitem__(self, key, value):
        self.dirty = True
        dict.__setitem__(self, key, value)

    def parts_for(self, owner: "BlockedChunk") -> Optional[List["PoolCarry"]]:
        return self.parts if (self.owner is owner and not self.dirty) else None


class BlockedChunk:
    """The members of a CPU run in blocks of ``b``: one single-threaded compiled chunk, the blocks
    spread over a pool of threads.

    Members never interact, so each block runs its whole chunk (the ``while_loop`` over steps) on one
    thread with its state in that core's cache: no thread synchronisation inside a step, and no
    per-step pass over the whole batch.  This is the member-major loop order: time loop inside the
    parallel loop over member blocks.  A batch that does not divide into blocks is padded with
    copies of member 0 whose results are dropped.  Built only when the step is batch-generic (no
    per-member tensor constants, see :func:`_check_no_member_constants`).
    """

    def __init__(self, program: StepProgram, carry0: Dict[str, Tensor], n_blocks: int, threads: int):
        P = program.plan
        self.B = B = P.B
        self.n_blocks = n_blocks
        self.b = b = -(-B // n_blocks)
        self.pad = n_blocks * b - B
        self.threads = max(1, min(int(threads), n_blocks))
        self.names = list(carry0)
        prog_b = StepProgram(program.loop, block_plan(P, b))
        self.inner = CompiledChunk(prog_b, self.split(carry0)[0], threads=1, runners=self.threads,
                                   forbid_size=B)
        self._pool = None

    # the runner protocol of ClosedLoop._run
    @property
    def cached(self):
        return self.inner.cached

    @property
    def trace_s(self) -> float:
        return self.inner.trace_s

    def split(self, carry: Dict[str, Tensor]) -> List[Dict[str, Tensor]]:
        """The carry as ``n_blocks`` dicts of ``b`` members each (views; padded with member 0)."""
        out: List[Dict[str, Tensor]] = [{} for _ in range(self.n_blocks)]
        for name in self.names:
            v, d = carry[name], member_dim(name)
            if self.pad:
                idx = torch.cat([torch.arange(self.B, device=v.device),
                                 torch.zeros(self.pad, dtype=torch.long, device=v.device)])
                v = v.index_select(d, idx)
            for i in range(self.n_blocks):
                out[i][name] = v.narrow(d, i * self.b, self.b)
        return out

    def join_entry(self, parts: Sequence[Dict[str, Tensor]], name: str) -> Tensor:
        """Entry ``name`` of the whole batch from the blocks' carries ``parts`` (padding dropped)."""
        d = member_dim(name)
        v = torch.cat([p[name] for p in parts], dim=d)
        return v.narrow(d, 0, self.B) if self.pad else v

    def __call__(self, k0: int, k1: int, carry: Dict[str, Tensor]) -> Dict[str, Tensor]:
        blocks = carry.parts_for(self) if isinstance(carry, BlockCarry) else None
        if blocks is None:
            blocks = self.split(carry)
        inner = self.inner
        if inner.fn is None:
            inner.load_or_compile(blocks[0])
        if self.threads == 1:
            return BlockCarry([inner(k0, k1, blk) for blk in blocks], self)
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="neuroadapt-block")

        def work(ids):
            return [(i, inner(k0, k1, blocks[i])) for i in ids]

        futures = [self._pool.submit(work, list(range(j, self.n_blocks, self.threads)))
                   for j in range(self.threads)]
        done = dict(pair for f in futures for pair in f.result())
        return BlockCarry([done[i] for i in range(self.n_blocks)], self)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def compiled_runner(program: StepProgram, carry: Dict[str, Tensor], block_size: Optional[int] = None):
    """The compiled runner of a run: ``(runner, layout)``.

    On CPU, kernels are compiled single-threaded and the threads (``torch.get_num_threads()``) run
    member blocks (:class:`BlockedChunk`, see :func:`plan_blocks`); a batch small enough for one
    block runs on one thread.  When the step cannot run on blocks (per-member tensor constants) the
    whole batch is one kernel parallelised inside by OpenMP over the threads.  On CUDA the whole
    batch is one kernel launch per step.  ``layout`` describes the choice for ``SimResult.info``:
    ``{"blocks", "block_size", "threads", "blocking"}`` (``blocking``: why there are no blocks).
    """
    P = program.plan
    T = max(1, torch.get_num_threads())
    if P.device.type != "cpu":
        return CompiledChunk(program, carry), {"blocks": 1, "block_size": P.B, "threads": None,
                                               "blocking": f"device {P.device.type}"}
    nb = plan_blocks(P.B, T, block_size, width=int(carry["y"].shape[1]))
    why = None
    if nb > 1:
        import logging

        quiet = logging.getLogger("torch._subclasses.fake_tensor")
        level = quiet.level
        quiet.setLevel(logging.CRITICAL)  # a failed block trace is expected here, not an error to log
        try:
            r = BlockedChunk(program, carry, nb, T)
            return r, {"blocks": nb, "block_size": r.b, "threads": r.threads, "blocking": None}
        except NotBatchGeneric as exc:
            why = str(exc)
        except Exception as exc:  # e.g. a block broadcasting a per-member parameter against b members
            msg = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else ""
            why = f"the step does not trace on a block of members (a per-member parameter?): " \
                  f"{type(exc).__name__}: {msg}"
        finally:
            quiet.setLevel(level)
    elif block_size is not None and int(block_size) <= 0:
        why = "block_size = 0"
    threads = T if (why is not None and P.B > 1) else 1
    return CompiledChunk(program, carry, threads=threads), {"blocks": 1, "block_size": P.B, "threads": threads,
                                                             "blocking": why}
