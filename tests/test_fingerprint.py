"""The run fingerprint (:mod:`neuroadapt.sim.engine.fingerprint`): equal for equal loops, different
when a number, a setting or the code differs, ``None`` for what it cannot see into."""
import threading

import torch

import neuroadapt as na
from neuroadapt.sim import ClosedLoop
from neuroadapt.sim import loop as loop_mod
from neuroadapt.sim.engine.fingerprint import fingerprint


def wing_rock_loop(gamma=10.0, x0=(1.0, 0.0), width=0.8):
    net = na.GaussianRBF.grid([-2, -2], [2, 2], 3, width=width)
    law = na.AdaptiveLaw(gamma, [na.Gradient(), na.SigmaModification(0.01)])
    return ClosedLoop(na.WingRock(x0=list(x0)), na.MRAC(net, law), reference=na.SumOfSines([1.0], [0.5]),
                      ref_model=na.ReferenceModel.second_order(1.0, 0.707))


def test_equal_loops_have_equal_fingerprints():
    a, b = fingerprint(wing_rock_loop()), fingerprint(wing_rock_loop())
    assert isinstance(a, str) and len(a) == 32
    assert a == b


def test_the_fingerprint_does_not_depend_on_how_the_process_was_started(monkeypatch):
    """``neuroadapt run`` imports ``neuroadapt.cli``; ``python -m neuroadapt.cli`` runs it as ``__main__``:
    a warm run must find the index entry either way."""
    import sys

    import neuroadapt.cli  # noqa: F401 - loaded, as under the console script

    loop = wing_rock_loop()
    with_cli = fingerprint(loop)
    monkeypatch.delitem(sys.modules, "neuroadapt.cli")
    assert fingerprint(loop) == with_cli


def test_the_fingerprint_is_the_same_in_every_process():
    """String hashes differ between processes (``PYTHONHASHSEED``), and with them a set's order: a set
    among the settings (the entry points' set did) made every other warm run miss the index."""
    import os
    import subprocess
    import sys

    # a setting that is a set of 40 strings: its repr's order differs between the two seeds
    code = ("import sys; sys.path.insert(0, 'tests'); from test_fingerprint import wing_rock_loop; "
            "from neuroadapt.sim import loop; loop.SET_SETTING = frozenset(map(str, range(40))); "
            "from neuroadapt.sim.engine.fingerprint import fingerprint; print(fingerprint(wing_rock_loop()))")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    outs = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root,
                           env={**os.environ, "PYTHONHASHSEED": seed}).stdout for seed in ("1", "2")}
    assert len(outs) == 1, outs


def test_a_changed_number_changes_the_fingerprint():
    base = fingerprint(wing_rock_loop())
    assert fingerprint(wing_rock_loop(gamma=10.5)) != base
    assert fingerprint(wing_rock_loop(x0=(1.0, 1e-12))) != base
    assert fingerprint(wing_rock_loop(width=0.81)) != base


def test_a_changed_module_setting_changes_the_fingerprint(monkeypatch):
    loop = wing_rock_loop()
    base = fingerprint(loop)
    monkeypatch.setattr(loop_mod, "RECORD_FULL_MAX", loop_mod.RECORD_FULL_MAX + 1)
    assert fingerprint(loop) != base


def _make_fn(k):
    def fn(x):
        return x * k
    return fn


def test_functions_count_by_code_and_closure():
    def f(x):
        return x + 1

    def g(x):
        return x + 2

    g.__qualname__ = f.__qualname__  # same name, other code
    assert fingerprint(f) != fingerprint(g)
    assert fingerprint(_make_fn(2.0)) == fingerprint(_make_fn(2.0))
    assert fingerprint(_make_fn(2.0)) != fingerprint(_make_fn(3.0))


def test_tensors_count_by_value_dtype_and_shape():
    t = torch.tensor([1.0, 2.0], dtype=torch.float64)
    assert fingerprint(t) == fingerprint(t.clone())
    assert fingerprint(t) != fingerprint(t.float())
    assert fingerprint(t) != fingerprint(t.reshape(2, 1))
    assert fingerprint(t) != fingerprint(torch.tensor([1.0, 2.0 + 1e-15], dtype=torch.float64))


class _Holder:
    def __init__(self, thing):
        self.thing = thing


def test_what_the_walk_cannot_see_into_gives_none():
    assert fingerprint(_Holder(threading.Lock())) is None
    assert fingerprint(_Holder(iter([1, 2]))) is None
    assert fingerprint(_Holder(1.0)) is not None
