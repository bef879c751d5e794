"""gymnasium environments over a plant and a reference model (extra ``[gym]``).

Learning-based baselines run against the same plants as the adaptive controllers:

* :class:`TrackingVectorEnv` — a batched :class:`gymnasium.vector.VectorEnv`, one member per plant copy;
* :class:`TrackingEnv` — the same for one plant, a :class:`gymnasium.Env` (for ``check_env`` and
  single-environment libraries).

Observation ``[x, x_m, r]`` (plant state, reference-model state, reference command); action ``u`` (held
over the step, as a zero-order hold); reward ``−eᵀQe − uᵀRu`` with ``e = x − x_m`` and ``(x, x_m)`` the
state at the start of the step.  Each step integrates the plant and the reference model together with
``substeps`` classical RK4 steps, evaluating the blocks through the interface the closed loop uses
(``output`` then ``derivative``; the plant reads ``u_plant``, the reference model ``r``).  An episode
ends with ``terminated`` when the plant state leaves ``bound`` or becomes non-finite, and with
``truncated`` after ``max_steps`` steps.  The vector environment autoresets a finished member on the
next call of ``step`` (gymnasium's ``AutoresetMode.NEXT_STEP``).
"""
from __future__ import annotations

import math
from typing import List, Optional

import numpy as np
import torch

from .._validate import as_tensor
from ..errors import ConfigError
from ..plants.base import Plant
from ..sim.block import Block, batched
from ._optional import require

gym = require("gymnasium", "gym", "neuroadapt.interop.gym")
from gymnasium import spaces  # noqa: E402
from gymnasium.utils import seeding  # noqa: E402
from gymnasium.vector import AutoresetMode, VectorEnv  # noqa: E402
from gymnasium.vector.utils import batch_space  # noqa: E402

Tensor = torch.Tensor


class _Tracking:
    """The numerics shared by both environments: per-member state, clock, RK4 step, reward.

    Parameters
    ----------
    plant : Plant
        Its parameters must be shared by every member (no leading batch dimension other than ``x0``'s).
    ref_model : Block
        Reference model writing ``x_m`` of the plant's state size (:class:`~neuroadapt.ReferenceModel`).
    reference : callable, optional
        ``r(t) -> (1, p)`` command (:mod:`neuroadapt.reference`); zeros of the reference model's input
        size when omitted.
    num : int
        Members.
    dt : float
        Seconds per environment step.
    substeps : int
        RK4 steps per environment step.
    max_steps : int
        Steps per episode before ``truncated``.
    Q : (n, n), optional
        Error weight (identity).
    R : (m, m) or float, optional
        Control weight (zero).
    u_low, u_high : float or (m,)
        Action bounds; actions are clipped to them (unbounded by default).
    bound : float
        ``terminated`` when ``|x|`` exceeds it.
    x0_spread : float or (n,)
        ``reset`` draws ``x(0) = plant.x0 + U(−x0_spread, x0_spread)`` from the member's generator.
    """

    def __init__(self, plant, ref_model, reference, num, dt, substeps, max_steps, Q, R, u_low, u_high, bound,
                 x0_spread):
        if not isinstance(plant, Plant):
            raise ConfigError("plant", f"expected a neuroadapt Plant, got {type(plant).__name__}")
        if not isinstance(ref_model, Block) or "x_m" not in ref_model.state_decl():
            raise ConfigError("ref_model", f"expected a reference-model block with state x_m, got {type(ref_model).__name__}")
        if not (dt > 0 and math.isfinite(dt)):
            raise ConfigError("dt", f"must be > 0, got {dt!r}")
        for nm, v in (("substeps", substeps), ("max_steps", max_steps), ("num_envs", num)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(nm, f"must be an integer >= 1, got {v!r}")
        if any(d.kind != "continuous" for d in plant.state_decl().values()):
            raise ConfigError("plant", f"{type(plant).__name__} has discrete states; the environment integrates continuous ones")
        self.plant, self.ref_model, self.reference = plant, ref_model, reference
        self.num, self.dt, self.h, self.max_steps = int(num), float(dt), float(dt) / substeps, int(max_steps)
        self.substeps, self.bound = int(substeps), float(bound)
        self.n, self.m = int(plant.n_states), int(plant.n_inputs)
        n_m = int(ref_model.state_decl()["x_m"].shape[0])
        if n_m != self.n:
            raise ConfigError("ref_model", f"x_m has {n_m} entries but the plant state has {self.n}; e = x − x_m needs both equal")
        self.dtype = torch.float64
        one = {slot: {k: v[:1] for k, v in st.items()} for slot, st in self._init_states(self.num).items()}
        if reference is None:
            B_m = getattr(ref_model, "B_m", None)
            if B_m is None:
                raise ConfigError("reference", "needed: the reference model does not say its input size (B_m)")
            self.p = int(B_m.shape[1])
        else:
            r0 = torch.atleast_2d(torch.as_tensor(reference(torch.zeros((), dtype=self.dtype))))
            if r0.shape[0] != 1:
                raise ConfigError("reference", f"per-member commands ({r0.shape[0]} rows) are not supported by the "
                                               f"environment; give one command for every member")
            self.p = int(r0.shape[-1])
        self.Q = torch.eye(self.n, dtype=self.dtype) if Q is None else as_tensor(Q, "Q", ndim=2)
        if tuple(self.Q.shape) != (self.n, self.n):
            raise ConfigError("Q", f"expected shape ({self.n}, {self.n}), got {tuple(self.Q.shape)}")
        R = torch.zeros(self.m, self.m, dtype=self.dtype) if R is None else as_tensor(R, "R")
        self.R = R * torch.eye(self.m, dtype=self.dtype) if R.ndim == 0 else R
        if tuple(self.R.shape) != (self.m, self.m):
            raise ConfigError("R", f"expected shape ({self.m}, {self.m}), got {tuple(self.R.shape)}")
        self.u_low = np.broadcast_to(np.asarray(u_low, dtype=np.float64), (self.m,)).copy()
        self.u_high = np.broadcast_to(np.asarray(u_high, dtype=np.float64), (self.m,)).copy()
        if np.any(~(self.u_low < self.u_high)):
            raise ConfigError("u_low", f"must be below u_high, got {self.u_low.tolist()} and {self.u_high.tolist()}")
        self.x0_spread = np.broadcast_to(np.asarray(x0_spread, dtype=np.float64), (self.n,)).copy()
        if np.any(~(self.x0_spread >= 0)):
            raise ConfigError("x0_spread", f"must be >= 0, got {x0_spread!r}")
        # per-member parameters would not follow a subset of members: one member must give one row
        try:
            d = self._derivs(torch.zeros((), dtype=self.dtype), one, torch.zeros(1, self.m, dtype=self.dtype))
            rows = {v.shape[0] for st in d.values() for v in st.values()}
        except RuntimeError:  # shapes of per-member parameters that do not broadcast against one member
            rows = {None}
        if rows != {1}:
            raise ConfigError("plant", "per-member plant parameters are not supported by the environment; "
                                       "give every member the same parameters")
        obs_dim = 2 * self.n + self.p
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float64)
        self.single_action_space = spaces.Box(self.u_low, self.u_high, (self.m,), np.float64)
        self.S = self._init_states(self.num)
        self.k = np.zeros(self.num, dtype=np.int64)
        self.rngs: List[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(self.num)]

    # ------------------------------------------------------------------ blocks
    def _init_states(self, B: int) -> dict:
        cpu = torch.device("cpu")
        out = {}
        for slot, blk in (("plant", self.plant), ("ref", self.ref_model)):
            st = blk.initial_state(B, self.dtype, cpu)
            out[slot] = {k: batched(torch.as_tensor(st[k], dtype=self.dtype), B, d.shape, f"{slot}.{k} initial value")
                         for k, d in blk.state_decl().items()}
        return out

    def _r(self, t: Tensor, B: int) -> Tensor:
        if self.reference is None:
            return torch.zeros(B, self.p, dtype=self.dtype)
        return torch.as_tensor(self.reference(t), dtype=self.dtype).reshape(-1, self.p).expand(B, self.p)

    def _signals(self, t: Tensor, S: dict, B: int) -> dict:
        sig = {"t": t, "r": self._r(t, B)}
        sig.update(self.ref_model.output(t, S["ref"], sig))
        sig.update(self.plant.output(t, S["plant"], sig))
        return sig

    def _derivs(self, t: Tensor, S: dict, u: Tensor) -> dict:
        sig = self._signals(t, S, u.shape[0])
        sig["u"] = sig["u_cmd"] = sig["u_plant"] = u
        return {"plant": self.plant.derivative(t, S["plant"], sig), "ref": self.ref_model.derivative(t, S["ref"], sig)}

    def _rk4(self, t0: float, S: dict, u: Tensor) -> dict:
        h = self.h

        def add(S, D, c):
            return {slot: {k: S[slot][k] + c * D[slot][k] for k in S[slot]} for slot in S}

        for i in range(self.substeps):
            t = t0 + i * h
            tt = lambda c: torch.as_tensor(t + c * h, dtype=self.dtype)  # noqa: E731
            k1 = self._derivs(tt(0.0), S, u)
            k2 = self._derivs(tt(0.5), add(S, k1, 0.5 * h), u)
            k3 = self._derivs(tt(0.5), add(S, k2, 0.5 * h), u)
            k4 = self._derivs(tt(1.0), add(S, k3, h), u)
            S = {slot: {k: S[slot][k] + h / 6.0 * (k1[slot][k] + 2 * k2[slot][k] + 2 * k3[slot][k] + k4[slot][k])
                        for k in S[slot]} for slot in S}
        return S

    # ------------------------------------------------------------------ members
    def _take(self, idx: np.ndarray) -> dict:
        return {slot: {k: v[idx] for k, v in st.items()} for slot, st in self.S.items()}

    def _put(self, idx: np.ndarray, S: dict) -> None:
        for slot, st in S.items():
            for k, v in st.items():
                self.S[slot][k][idx] = v

    def reset_members(self, idx: np.ndarray) -> None:
        init = self._init_states(self.num)
        for b in idx:
            x0 = init["plant"]["x"][b].numpy() + self.rngs[b].uniform(-self.x0_spread, self.x0_spread)
            init["plant"]["x"][b] = torch.as_tensor(x0, dtype=self.dtype)
        self._put(idx, {slot: {k: v[idx] for k, v in st.items()} for slot, st in init.items()})
        self.k[idx] = 0

    def observe(self) -> np.ndarray:
        obs = np.empty((self.num, 2 * self.n + self.p))
        for k in np.unique(self.k):
            idx = np.nonzero(self.k == k)[0]
            sig = self._signals(torch.as_tensor(k * self.dt, dtype=self.dtype), self._take(idx), len(idx))
            obs[idx] = torch.cat([sig["x"], sig["x_m"], sig["r"]], dim=1).numpy()
        return obs

    def step_members(self, idx: np.ndarray, actions: np.ndarray):
        """Advance members ``idx`` by one step with ``actions`` (len(idx), m); returns reward, terminated, truncated."""
        u_all = torch.as_tensor(np.clip(actions, self.u_low, self.u_high), dtype=self.dtype)
        reward = np.zeros(len(idx))
        term = np.zeros(len(idx), dtype=bool)
        for k in np.unique(self.k[idx]):
            sel = np.nonzero(self.k[idx] == k)[0]
            mem = idx[sel]
            S = self._take(mem)
            u = u_all[sel]
            sig = self._signals(torch.as_tensor(k * self.dt, dtype=self.dtype), S, len(mem))
            e = sig["x"] - sig["x_m"]
            reward[sel] = -(torch.einsum("bi,ij,bj->b", e, self.Q, e) + torch.einsum("bi,ij,bj->b", u, self.R, u)).numpy()
            S = self._rk4(float(k * self.dt), S, u)
            x = S["plant"]["x"]
            bad = ~torch.isfinite(x).all(dim=1) | (x.abs() > self.bound).any(dim=1)
            term[sel] = bad.numpy()
            self._put(mem, S)
        self.k[idx] += 1
        trunc = (self.k[idx] >= self.max_steps) & ~term
        return reward, term, trunc


def _seeds(seed, num: int) -> list:
    if seed is None:
        return [None] * num
    if isinstance(seed, (int, np.integer)):
        return [int(seed) + i for i in range(num)]
    seed = list(seed)
    if len(seed) != num:
        raise ConfigError("seed", f"expected an int or {num} seeds, got {len(seed)}")
    return seed


class TrackingVectorEnv(VectorEnv):
    """A batched tracking environment: ``num_envs`` copies of a plant following a reference model.

    Parameters
    ----------
    plant, ref_model, reference
        As in the closed loop (see the module docstring and :class:`_Tracking`).
    num_envs : int
    dt : float
        Seconds per step (a zero-order hold on the action).
    substeps : int
        RK4 steps per step.
    max_steps : int
        Episode length, steps.
    Q, R, u_low, u_high, bound, x0_spread
        Reward weights, action bounds, divergence bound and initial-state spread (see :class:`_Tracking`).

    Seeding follows gymnasium's vector environments: ``reset(seed=s)`` seeds member ``i`` with ``s + i``
    (or with ``seed[i]`` from a list), so member ``i`` reproduces :class:`TrackingEnv` reset with ``s + i``.
    ``reset(options={"reset_mask": mask})`` resets only the masked members.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, plant: Plant, ref_model: Block, reference=None, num_envs: int = 1, dt: float = 0.01,
                 substeps: int = 1, max_steps: int = 1000, Q=None, R=None, u_low=-np.inf, u_high=np.inf,
                 bound: float = 1e6, x0_spread=0.0):
        self.core = _Tracking(plant, ref_model, reference, num_envs, dt, substeps, max_steps, Q, R, u_low, u_high,
                              bound, x0_spread)
        self.num_envs = self.core.num
        self.single_observation_space = self.core.single_observation_space
        self.single_action_space = self.core.single_action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed=None, options: Optional[dict] = None):
        c = self.core
        mask = np.ones(c.num, dtype=bool)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool).reshape(c.num)
        for i, s in enumerate(_seeds(seed, c.num)):
            if mask[i] and s is not None:
                c.rngs[i] = seeding.np_random(s)[0]
        idx = np.nonzero(mask)[0]
        c.reset_members(idx)
        self._autoreset[idx] = False
        return c.observe(), {}

    def step(self, actions):
        c = self.core
        a = np.asarray(actions, dtype=np.float64).reshape(c.num, c.m)
        reward = np.zeros(c.num)
        term = np.zeros(c.num, dtype=bool)
        trunc = np.zeros(c.num, dtype=bool)
        restart = np.nonzero(self._autoreset)[0]
        if restart.size:
            c.reset_members(restart)
        run = np.nonzero(~self._autoreset)[0]
        if run.size:
            reward[run], term[run], trunc[run] = c.step_members(run, a[run])
        self._autoreset = term | trunc
        return c.observe(), reward, term, trunc, {}


class TrackingEnv(gym.Env):
    """One plant following a reference model, as a :class:`gymnasium.Env` (parameters as
    :class:`TrackingVectorEnv` without ``num_envs``)."""

    metadata = {"render_modes": []}

    def __init__(self, plant: Plant, ref_model: Block, reference=None, dt: float = 0.01, substeps: int = 1,
                 max_steps: int = 1000, Q=None, R=None, u_low=-np.inf, u_high=np.inf, bound: float = 1e6,
                 x0_spread=0.0):
        self.core = _Tracking(plant, ref_model, reference, 1, dt, substeps, max_steps, Q, R, u_low, u_high, bound,
                              x0_spread)
        self.observation_space = self.core.single_observation_space
        self.action_space = self.core.single_action_space

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.core.rngs[0] = self.np_random
        self.core.reset_members(np.array([0]))
        return self.core.observe()[0], {}

    def step(self, action):
        r, term, trunc = self.core.step_members(np.array([0]), np.asarray(action, dtype=np.float64).reshape(1, -1))
        return self.core.observe()[0], float(r[0]), bool(term[0]), bool(trunc[0]), {}
