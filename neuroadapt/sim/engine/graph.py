"""Graph passes on the traced step: small products as fusable reductions, constants lifted and folded.

The step is traced with these :data:`DECOMPOSITIONS` applied; :func:`lift_and_fold` turns the
block tensors the trace read into graph inputs and folds constant sub-expressions;
:func:`pool_constants` packs the lifted constants into one pool per dtype (fewer handles per
iteration in the compiled driver).
"""
from __future__ import annotations

import operator
from typing import Dict, List, Tuple

import torch

from .tracer import record

Tensor = torch.Tensor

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


def trace(f, *args: Tensor) -> torch.fx.GraphModule:
    """The aten graph of ``f(*args)`` with :data:`DECOMPOSITIONS` applied
    (:func:`~neuroadapt.sim.engine.tracer.record`: the graph ``make_fx`` gives, without importing the
    compiler stack)."""
    return record(f, *args, decompositions=DECOMPOSITIONS)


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
    lifted: set = set()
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
            lifted.add(n.target)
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
    # the lifted tensors leave the module too: an attribute the graph no longer reads would still be
    # exported as a buffer of the compiled package
    for target in lifted:
        if "." not in target and hasattr(gm, target):
            delattr(gm, target)
    g.lint()
    gm.recompile()
    return gm, out_vals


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


class NotBatchGeneric(RuntimeError):
    """The traced step reads a tensor with one entry per member, so it cannot run on member blocks."""


def check_no_member_constants(gm: torch.fx.GraphModule, B: int) -> None:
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
