"""Recording the step's aten graph at the dispatcher, without the compiler stack.

:func:`record` runs a function once on real tensors under a
:class:`~torch.utils._python_dispatch.TorchDispatchMode` and writes every aten call it makes into a
:class:`torch.fx.Graph`: the graph :func:`torch.fx.experimental.proxy_tensor.make_fx` gives for the
same call (same ops, arguments, node names and constants), without what a cold ``make_fx`` pays first:
it imports inductor and dynamo (about two seconds on a 2-core machine).  The shipped configs' steps
record to ``make_fx``'s graph node for node but one: ``make_fx`` runs on fake tensors, whose strides can
differ from the CPU kernels', and where they do an op that picks its path by strides (``matmul``'s
folding in the wing-rock L1 step) is recorded as the CPU kernels run it, i.e. as the eager engine does.

What it records is what ``make_fx`` records at this level:

- the function's tensor arguments are the placeholders ``x_1``, … after its parameters (``arg0_1``,
  ``arg1_1``, … for ``*args``);
- a tensor the call reads but did not make (a block's parameter, a buffer) is a constant: a
  ``get_attr`` node ``_tensor_constant<i>`` of the returned module, one per distinct tensor;
- ``aten.lift_fresh`` (``torch.tensor(...)`` inside the function) is recorded as ``lift_fresh_copy``;
- a decomposition (``decompositions[op]``) is called in place of ``op`` and its own calls are
  recorded (``NotImplemented``: ``op`` itself);
- an op with several outputs gets one ``getitem`` node per output;
- an in-place op's node stands for the tensor it returns from then on;
- each node's ``meta["where"]`` is the line of the block's code that made the call (the innermost
  frame outside torch: ``(file, line, "Block.method")``; ``None`` for the engine's own ops), for a
  translator that cannot take the node to name it.

A value read back into Python from a tensor that depends on the inputs (``.item()``, ``bool(t)``,
``float(t)``: an op tagged ``data_dependent_output``) cannot be recorded: it would freeze one step's
data into the graph.  It raises :class:`DataDependentError` naming the op, as ``make_fx`` does.  An
in-place op on a tensor the call did not make (a block's own buffer) raises :class:`TraceError`: the
recording runs on real tensors and would change it.
"""
from __future__ import annotations

import inspect
import operator
import os
import sys
from typing import Callable, Dict, Mapping, Optional

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten, tree_map
from torch.multiprocessing.reductions import StorageWeakRef
from torch.utils.weak import WeakTensorKeyDictionary

Tensor = torch.Tensor

_aten = torch.ops.aten


_TORCH_DIR = os.path.dirname(torch.__file__)
_SIM_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # neuroadapt/sim


def _caller():
    """``(file, line, "Owner.function")`` of the innermost frame outside torch — the block's line that made
    the op being recorded — or ``None`` where that frame is the engine's own (``neuroadapt.sim``)."""
    f = sys._getframe(2)
    while f is not None and f.f_code.co_filename.startswith(_TORCH_DIR):
        f = f.f_back
    if f is None or f.f_code.co_filename.startswith(_SIM_DIR):
        return None
    owner = f.f_locals.get("self")
    name = f"{type(owner).__name__}.{f.f_code.co_name}" if owner is not None else f.f_code.co_name
    return f.f_code.co_filename, f.f_lineno, name


def where_text(where) -> str:
    """``"in Block.method, file:line: source"`` of a node's ``meta["where"]`` (``""`` for ``None``)."""
    if not where:
        return ""
    import linecache

    path, line, name = where
    rel = os.path.relpath(path)
    short = rel if not rel.startswith("..") else path
    src = (linecache.getline(path, line) or "").strip()
    return f"in {name}, {short}:{line}" + (f": {src[:120]}" if src else "")


class TraceError(RuntimeError):
    """The function cannot be recorded as a graph of its inputs."""


class DataDependentError(TraceError):
    """The recorded function reads a traced tensor's value into Python (``.item()``, ``bool``, ``float``)."""


class _Recorder(TorchDispatchMode):
    """Runs each op and appends its node to ``graph``; ``nodes`` maps each live tensor to its node.

    The map holds its tensors weakly, as ``make_fx`` does: a strong reference to the result of a factory
    function (``zeros_like``, ``ones``) makes the binding dispatch an extra ``detach`` of it."""

    def __init__(self, root: torch.nn.Module, graph: torch.fx.Graph,
                 decompositions: Mapping[object, Callable]) -> None:
        super().__init__()
        self.root, self.graph, self.decompositions = root, graph, decompositions
        self.nodes = WeakTensorKeyDictionary()
        self.const_names: Dict[int, str] = {}  # id of a constant (alive: an attribute of ``root``) → name
        self.const_storages: set = set()  # their storages: a view of a constant is not the step's own

    @classmethod
    def _should_skip_dynamo(cls) -> bool:
        # no dynamo wrapper around __torch_dispatch__: this mode never runs under torch.compile, and the
        # wrapper imports dynamo on its first call (what this module avoids)
        return False

    def track(self, t: Tensor, node: torch.fx.Node) -> None:
        self.nodes[t] = node
        node.meta["val"] = torch.empty_strided(t.shape, t.stride(), dtype=t.dtype, device="meta")

    def arg(self, a):
        """The graph argument for ``a``: its node, a new ``get_attr`` for an untracked tensor, else ``a``."""
        if not isinstance(a, Tensor):
            return a
        node = self.nodes.get(a)
        if node is not None:
            return node
        name = self.const_names.get(id(a))
        if name is None:
            name = f"_tensor_constant{len(self.const_names)}"
            self.const_names[id(a)] = name
            self.const_storages.add(StorageWeakRef(a.untyped_storage()))
            setattr(self.root, name, a)
        node = self.graph.get_attr(name)
        node.meta["val"] = torch.empty_strided(a.shape, a.stride(), dtype=a.dtype, device="meta")
        return node

    def _check_writes(self, func, args, kwargs) -> None:
        """An op that writes into a tensor the call did not make would change a block's own tensor
        while recording (make_fx refuses it as well: it cannot write into a real tensor from fake ones)."""
        for i, arg in enumerate(func._schema.arguments):
            if arg.alias_info is None or not arg.alias_info.is_write:
                continue
            v = args[i] if i < len(args) and not arg.kwarg_only else kwargs.get(arg.name)
            for t in (v if isinstance(v, (list, tuple)) else [v]):
                if isinstance(t, Tensor) and (t not in self.nodes or
                                              StorageWeakRef(t.untyped_storage()) in self.const_storages):
                    raise TraceError(f"{func} writes into a tensor the step did not compute (a block's own "
                                     f"tensor of shape {tuple(t.shape)}): state that changes belongs in the "
                                     f"carry")

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        decomp = self.decompositions.get(func)
        if decomp is not None:
            with self:
                r = decomp(*args, **kwargs)
            if r is not NotImplemented:
                return r
        if func is _aten.lift_fresh.default:
            func = _aten.lift_fresh_copy.default
        flat, _ = tree_flatten((args, kwargs))
        traced = any(isinstance(a, Tensor) and a in self.nodes for a in flat)
        if (torch.Tag.data_dependent_output in func.tags or func is _aten.is_nonzero.default) and traced:
            raise DataDependentError(f"{func} reads a traced tensor's value into Python (.item(), bool(), "
                                     f"float() of a tensor computed from the step's inputs)")
        if func._schema.is_mutable:
            self._check_writes(func, args, kwargs)
        out = func(*args, **kwargs)
        if not traced and not isinstance(out, (Tensor, tuple, list)):
            return out
        if not traced and torch.Tag.data_dependent_output in func.tags:
            return out  # a constant's value: make_fx computes it too
        node = self.graph.create_node("call_function", func, tree_map(self.arg, tuple(args)),
                                      tree_map(self.arg, dict(kwargs)),
                                      name=self.graph._target_to_str(func.overloadpacket.__name__))
        node.meta["where"] = _caller()
        if isinstance(out, Tensor):
            self.track(out, node)
        elif isinstance(out, (tuple, list)):
            node.meta["val"] = type(out)(torch.empty_strided(o.shape, o.stride(), dtype=o.dtype, device="meta")
                                         if isinstance(o, Tensor) else o for o in out)
            for i, o in enumerate(out):
                if isinstance(o, Tensor):
                    self.track(o, self.graph.call_function(operator.getitem, (node, i)))
        return out


def _placeholder_names(f: Callable, n: int) -> list:
    """``make_fx``'s names: ``<parameter>_1`` for a function of ``n`` named parameters, else ``arg<i>_1``."""
    try:
        params = list(inspect.signature(f).parameters.values())
    except (TypeError, ValueError):
        params = []
    if len(params) == n and all(p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) for p in params):
        return [f"{p.name}_1" for p in params]
    return [f"arg{i}_1" for i in range(n)]


def record(f: Callable, *args: Tensor, decompositions: Optional[Mapping[object, Callable]] = None
           ) -> torch.fx.GraphModule:
    """The aten graph of ``f(*args)`` (tensors in, a tuple of tensors and numbers out), run once on ``args``.

    Parameters
    ----------
    f
        The function; it is called once, under ``torch.no_grad()``, on ``args`` themselves (so it must
        not modify them).
    *args
        Its tensor arguments: the graph's placeholders.
    decompositions
        ``{op overload: function}`` called in place of those ops and recorded through.

    Returns
    -------
    torch.fx.GraphModule
        The recorded graph; its constants are attributes ``_tensor_constant<i>``; every node's
        ``meta["val"]`` is a meta-device tensor of the value's shape, strides and dtype.

    Raises
    ------
    DataDependentError
        ``f`` reads a value computed from ``args`` into Python.
    TraceError
        ``f`` writes into a tensor it did not compute.

    Examples
    --------
    >>> import torch
    >>> W = torch.tensor([[2.0]])
    >>> gm = record(lambda x: (x @ W + 1.0,), torch.ones(3, 1))
    >>> [str(n.target) for n in gm.graph.nodes if n.op == "call_function"]
    ['aten.mm.default', 'aten.add.Tensor']
    >>> gm(torch.ones(3, 1))[0].flatten().tolist()
    [3.0, 3.0, 3.0]
    """
    root = torch.nn.Module()
    graph = torch.fx.Graph()
    mode = _Recorder(root, graph, decompositions or {})
    for name, a in zip(_placeholder_names(f, len(args)), args):
        mode.track(a, graph.placeholder(name))
    with torch.no_grad(), mode:
        out = f(*args)
    with torch.no_grad():
        graph.output(tree_map(mode.arg, out))
    return torch.fx.GraphModule(root, graph)
