"""Several observers in the loop's one observer slot."""
from __future__ import annotations

from typing import Dict, Mapping, Sequence, Union

from ..errors import BuildError, ConfigError
from ..registry import register
from ..sim.block import Block


@register("observer", "bank")
class ObserverBank(Block):
    """Run several observer blocks as one (for example a Luenberger observer writing ``xhat`` and a
    :class:`TappedDelayLine` writing ``zeta``, as in hoseini_farrokhi §2.10).

    Parameters
    ----------
    observers : mapping name -> Block, or sequence of Block
        Evaluated in order; each sees the signals of the ones before it.  States are named
        ``"<name>.<state>"`` (``obs.luenberger.xhat`` in a trajectory); a sequence is named
        ``"0"``, ``"1"``, …  Two members that write the same signal are a :class:`BuildError`.
    """

    def __init__(self, observers: Union[Mapping[str, Block], Sequence[Block]]):
        super().__init__()
        if isinstance(observers, Mapping):
            items = list(observers.items())
        else:
            items = [(str(i), o) for i, o in enumerate(observers)]
        if not items:
            raise ConfigError("observer.observers", "needs at least one observer")
        for name, o in items:
            if not isinstance(o, Block):
                raise ConfigError(f"observer.observers.{name}", f"expected a loop Block, got {type(o).__name__}")
            if "." in name:
                raise ConfigError("observer.observers", f"member names may not contain '.', got {name!r}")
        self.names = [n for n, _ in items]
        self.members = dict(items)
        for n, o in items:
            self.add_module(f"m_{n}", o)
        self._writes: Dict[str, str] = {}

    @property
    def has_exact_update(self) -> bool:
        return any(o.has_exact_update for o in self.members.values())

    def bind(self, loop):
        for name in self.names:
            o = self.members[name]
            o.slot = f"{self.slot}.{name}"
            o.bind(loop)
        self._writes = {}

    def state_decl(self):
        d = {}
        for name in self.names:
            for k, v in self.members[name].state_decl().items():
                d[f"{name}.{k}"] = v
        return d

    def initial_state(self, batch, dtype, device):
        d = {}
        for name in self.names:
            for k, v in self.members[name].initial_state(batch, dtype, device).items():
                d[f"{name}.{k}"] = v
        return d

    def _sub(self, s, name):
        pre = name + "."
        return {k[len(pre):]: v for k, v in s.items() if k.startswith(pre)}

    def _merge(self, name, out, res):
        for k, v in res.items():
            res_k = f"{name}.{k}"
            out[res_k] = v
        return out

    def output(self, t, s, sig):
        out = {}
        local = dict(sig)
        for name in self.names:
            res = self.members[name].output(t, self._sub(s, name), local)
            for k in res:
                w = self._writes.setdefault(k, name)
                if w != name:
                    raise BuildError(f"observer bank: members {w!r} and {name!r} both write the signal {k!r}")
            local.update(res)
            out.update(res)
        return out

    def derivative(self, t, s, sig):
        d = {}
        for name in self.names:
            d = self._merge(name, d, self.members[name].derivative(t, self._sub(s, name), sig))
        return d

    def discrete_update(self, t, s, sig):
        d = {}
        for name in self.names:
            d = self._merge(name, d, self.members[name].discrete_update(t, self._sub(s, name), sig))
        return d

    def exact_update(self, t, dt, s, sig):
        d = {}
        for name in self.names:
            o = self.members[name]
            if o.has_exact_update:
                d = self._merge(name, d, o.exact_update(t, dt, self._sub(s, name), sig))
        return d
