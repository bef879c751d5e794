"""Stability margins: linear loop margins and time-delay margins by batched bisection.

Two tools, independent of any paper:

* :func:`loop_margins` — gain crossovers, phase margins and time-delay margins of a
  rational loop transfer function ``L(s) = N(s)/D(s)`` (negative feedback,
  characteristic equation ``D + N e^{−sτ} = 0``).  Every gain crossover and its phase
  margin come from python-control's :func:`control.stability_margins` (``returnall=True``);
  the time-delay margin of each crossover, which python-control does not compute, is
  added here.
* :func:`delay_margin_bisection` — the time-delay margin of a *simulated* closed loop:
  for every configuration, the largest input delay for which a user-supplied
  instability criterion stays false.  Many delay probes of many configurations are
  members of one batched :meth:`~neuroadapt.sim.ClosedLoop.simulate` run
  (``delay=`` one value per member), so a round of the bisection costs one run.
  Criteria provided: :class:`Divergence` (a signal leaves a bound, or the loop's
  divergence guard fired), :class:`OscillationOnset` (total variation of a signal
  over a late time window above a threshold) and :class:`Growth` (the peak of a signal
  grows from an early to a late window).  Any callable
  ``criterion(result) -> bool array (B,)`` works.

Conventions
-----------
Delays are in seconds.  The loop quantises each delay to a whole number of integration
steps ``dt`` (and a delayed command is held over the step, which adds about ``dt/2``
of effective delay); the bisection therefore works on the grid ``k·dt`` and stops when a
bracket is one step wide.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from ..errors import ConfigError

__all__ = [
    "LoopMargins", "loop_margins", "polynomials", "InstabilityCriterion", "Divergence", "OscillationOnset",
    "Growth", "AnyOf", "DelayMarginResult", "delay_margin_bisection",
]


# ============================================================================ linear margins
@dataclass
class LoopMargins:
    """Margins of a loop transfer function ``L(s)`` (see :func:`loop_margins`).

    Attributes
    ----------
    crossovers : ndarray (k,)
        Gain-crossover frequencies ``|L(jω)| = 1``, rad/s, increasing.
    phase_margins : ndarray (k,)
        ``180° + ∠L(jω_c)`` at each crossover, degrees, wrapped to (−180, 180].
    delay_margins : ndarray (k,)
        Delay that brings each crossover to −180°: ``((PM mod 360°) in rad) / ω_c``, seconds.
    pm : float
        Smallest phase margin, degrees (``inf`` without crossover).
    wc : float
        Crossover of the smallest phase margin, rad/s (``nan`` without crossover).
    tdm : float
        Time-delay margin, the smallest entry of ``delay_margins``, seconds; 0 when the closed
        loop is unstable without delay, ``inf`` without crossover.
    closed_loop_poles : ndarray
        Roots of ``D(s) + N(s)``.
    stable : bool
        Every closed-loop pole in the open left half plane.
    """

    crossovers: np.ndarray
    phase_margins: np.ndarray
    delay_margins: np.ndarray
    pm: float
    wc: float
    tdm: float
    closed_loop_poles: np.ndarray
    stable: bool


def polynomials(L) -> Tuple[np.ndarray, np.ndarray]:
    """``(num, den)`` coefficient arrays (highest power first) of a SISO loop given as
    ``(num, den)``, a :class:`scipy.signal.lti` or a python-control ``TransferFunction``."""
    if isinstance(L, tuple) and len(L) == 2:
        num, den = L
    elif hasattr(L, "num") and hasattr(L, "den"):
        num, den = L.num, L.den
        while isinstance(num, (list, tuple)) or (isinstance(num, np.ndarray) and num.dtype == object):
            num = num[0]
            den = den[0]
    else:
        raise ConfigError("L", f"expected (num, den), scipy.signal.lti or control.TransferFunction, got {type(L).__name__}")
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    num = np.trim_zeros(num, "f") if np.any(num) else np.zeros(1)
    den = np.trim_zeros(den, "f")
    if den.size == 0:
        raise ConfigError("L.den", "denominator is zero")
    return num, den


def loop_margins(L) -> LoopMargins:
    """Phase margins, gain crossovers and time-delay margin of ``L(s) = N(s)/D(s)``.

    Recipe (nguyen_ocm.md §5.3): crossovers are the gain crossovers ``|L(jω)| = 1`` — every one of
    them, from :func:`control.stability_margins` with ``returnall=True`` (python-control finds them
    as the positive real roots of ``|N(jω)|² − |D(jω)|²``); ``PM_k = 180° + ∠L(jω_k)``;
    ``τ_k = PM_k[rad]/ω_k``; the margins are the minima over crossovers.  python-control has no
    time-delay margin; the delay margins and closed-loop poles are computed here.

    Parameters
    ----------
    L : (num, den) or scipy.signal.lti or control.TransferFunction
        Loop transfer function (coefficients highest power first), negative feedback.

    Returns
    -------
    LoopMargins
    """
    import control

    num, den = polynomials(L)
    cl = np.roots(np.polyadd(den, num))
    stable = bool(np.all(cl.real < 0)) if cl.size else True
    _, pm, _, _, wgc, _ = control.stability_margins(control.tf(num, den), returnall=True)
    order = np.argsort(wgc)
    w, pm = np.asarray(wgc, dtype=float)[order], np.asarray(pm, dtype=float)[order]
    if w.size == 0:
        return LoopMargins(w, np.array([]), np.array([]), math.inf, math.nan, math.inf if stable else 0.0, cl, stable)
    pm = np.where(pm <= -180.0, pm + 360.0, pm)  # python-control wraps to [−180, 180), LoopMargins to (−180, 180]
    tau = np.radians(np.mod(pm, 360.0)) / w
    k = int(np.argmin(pm))
    tdm = float(np.min(tau)) if stable else 0.0
    return LoopMargins(w, pm, tau, float(pm[k]), float(w[k]), tdm, cl, stable)


# ============================================================================ instability criteria
class InstabilityCriterion:
    """``criterion(result) -> ndarray of bool (B,)``: True where the member counts as unstable.

    Subclasses set :attr:`name` and :attr:`description` (shown in reports).
    """

    name: str = "criterion"
    description: str = ""

    def __call__(self, result) -> np.ndarray:
        raise NotImplementedError

    def __repr__(self):
        return f"{type(self).__name__}({self.description})"


def _signal(result, name: str, channels):
    traj = result.trajectory
    a = traj[name]
    if a.ndim == 2:
        a = a[:, :, None]
    a = a.reshape(a.shape[0], a.shape[1], -1)
    if channels is not None:
        a = a[:, :, list(np.atleast_1d(channels))]
    return traj.t, a


class Divergence(InstabilityCriterion):
    """Unstable when ``|signal|`` exceeds ``bound`` before ``t_max``, or the loop's divergence guard fired.

    Parameters
    ----------
    bound : float
        Bound on the absolute value of any selected channel.
    signal : str
        Recorded signal name (``"plant.x"`` by default).
    channels : int or sequence of int, optional
        Channels of the signal to watch (all by default).
    t_max : float, optional
        Only samples with ``t ≤ t_max`` count (the whole run by default).
    """

    name = "div"

    def __init__(self, bound: float, signal: str = "plant.x", channels=None, t_max: Optional[float] = None):
        if not (bound > 0):
            raise ConfigError("criterion.bound", f"must be > 0, got {bound!r}")
        self.bound = float(bound)
        self.signal = signal
        self.channels = channels
        self.t_max = t_max
        ch = "" if channels is None else f"[{channels}]"
        tm = "" if t_max is None else f" within {t_max:g} s"
        self.description = f"max |{signal}{ch}| > {bound:g}{tm} or non-finite"

    def __call__(self, result):
        t, a = _signal(result, self.signal, self.channels)
        if self.t_max is not None:
            a = a[t <= self.t_max + 1e-12]
        with np.errstate(invalid="ignore"):
            big = ~(np.abs(a) <= self.bound)  # NaN counts as big
        out = big.any(axis=(0, 2)) | np.asarray(result.diverged, dtype=bool)
        return out


class OscillationOnset(InstabilityCriterion):
    """Unstable when the total variation of ``signal`` over the time window exceeds ``threshold``
    (onset of a sustained oscillation), or the member diverged.

    Parameters
    ----------
    window : (t0, t1)
        Time window, seconds; choose it after the transients of the reference command.
    threshold : float
        Total variation ``Σ_k |s_{k+1} − s_k|`` over the window (summed over channels) that
        counts as an oscillation.
    signal : str
        Recorded signal (``"e"`` by default).
    channels : optional
        Channels to include.

    Notes
    -----
    The total variation is taken on the *recorded* samples: record often enough to resolve the
    oscillation (a decimated record under-reads it).
    """

    name = "osc"

    def __init__(self, window: Tuple[float, float], threshold: float, signal: str = "e", channels=None):
        t0, t1 = (float(v) for v in window)
        if not t1 > t0:
            raise ConfigError("criterion.window", f"needs t1 > t0, got {window!r}")
        if not threshold > 0:
            raise ConfigError("criterion.threshold", f"must be > 0, got {threshold!r}")
        self.window = (t0, t1)
        self.threshold = float(threshold)
        self.signal = signal
        self.channels = channels
        ch = "" if channels is None else f"[{channels}]"
        self.description = f"TV of {signal}{ch} over [{t0:g}, {t1:g}] s > {threshold:g}"

    def total_variation(self, result) -> np.ndarray:
        t, a = _signal(result, self.signal, self.channels)
        sel = (t >= self.window[0] - 1e-12) & (t <= self.window[1] + 1e-12)
        if sel.sum() < 2:
            raise ConfigError("criterion.window", f"{self.window} holds fewer than 2 recorded samples "
                                                  f"(run ends at {t[-1]:g} s)")
        a = a[sel]
        return np.abs(np.diff(a, axis=0)).sum(axis=(0, 2))

    def __call__(self, result):
        tv = self.total_variation(result)
        with np.errstate(invalid="ignore"):
            return ~(tv <= self.threshold) | np.asarray(result.diverged, dtype=bool)


class Growth(InstabilityCriterion):
    """Unstable when the peak of ``|signal|`` over a late window exceeds ``ratio`` times its peak over an
    earlier window (a growing oscillation, however slowly it grows), or the member diverged.

    Suited to loops that are linear near the margin: a lightly damped stable oscillation decays between
    the windows, a marginally unstable one grows.  Each window should span several periods of the
    oscillation, and nothing should excite the loop between the windows.

    Parameters
    ----------
    early, late : (t0, t1)
        Time windows, seconds.
    signal : str
    channels : optional
    ratio : float
        Growth factor that counts as unstable (1 by default).
    """

    name = "growth"

    def __init__(self, early: Tuple[float, float], late: Tuple[float, float], signal: str = "plant.x", channels=None,
                 ratio: float = 1.0):
        for nm, w in (("early", early), ("late", late)):
            if not float(w[1]) > float(w[0]):
                raise ConfigError(f"criterion.{nm}", f"needs t1 > t0, got {w!r}")
        if not float(late[0]) >= float(early[0]):
            raise ConfigError("criterion.late", f"must start after the early window, got {late!r} vs {early!r}")
        if not ratio > 0:
            raise ConfigError("criterion.ratio", f"must be > 0, got {ratio!r}")
        self.early, self.late = tuple(map(float, early)), tuple(map(float, late))
        self.signal, self.channels, self.ratio = signal, channels, float(ratio)
        self.description = (f"max |{signal}| over [{self.late[0]:g}, {self.late[1]:g}] s > {ratio:g} × max over "
                            f"[{self.early[0]:g}, {self.early[1]:g}] s")

    def __call__(self, result):
        t, a = _signal(result, self.signal, self.channels)
        pk = []
        for w in (self.early, self.late):
            sel = (t >= w[0] - 1e-12) & (t <= w[1] + 1e-12)
            if sel.sum() < 2:
                raise ConfigError("criterion.late", f"window {w} holds fewer than 2 recorded samples")
            with np.errstate(invalid="ignore"):
                pk.append(np.nan_to_num(np.abs(a[sel]), nan=np.inf).max(axis=(0, 2)))
        with np.errstate(invalid="ignore"):
            return ~(pk[1] <= self.ratio * pk[0]) | np.asarray(result.diverged, dtype=bool)


class AnyOf(InstabilityCriterion):
    """Unstable when any of the given criteria says so."""

    name = "any"

    def __init__(self, *criteria: InstabilityCriterion):
        self.criteria = list(criteria)
        self.description = " or ".join(c.description for c in self.criteria)

    def __call__(self, result):
        out = None
        for c in self.criteria:
            v = np.asarray(c(result), dtype=bool)
            out = v if out is None else out | v
        return out


# ============================================================================ batched bisection
@dataclass
class DelayMarginResult:
    """Outcome of :func:`delay_margin_bisection`.

    Attributes
    ----------
    lo, hi : ndarray (n_configs, n_criteria)
        Largest delay found stable and smallest delay found unstable (s).  ``hi = inf`` when
        every probe up to ``tau_max`` was stable; ``lo = hi = 0`` when the loop is already
        unstable at zero delay.
    criteria : list of str
        Criterion names, in column order.
    rounds, runs, members : int
        Bisection rounds done, simulator calls, and total batch members simulated.
    wall_time : float
        Seconds.
    history : list of dict
        Per round: ``delays`` (B,), ``config`` (B,), ``unstable`` {criterion: (B,)}.
    """

    lo: np.ndarray
    hi: np.ndarray
    criteria: List[str]
    rounds: int
    runs: int
    members: int
    wall_time: float
    history: List[dict] = field(default_factory=list)

    @property
    def margin(self) -> np.ndarray:
        """Largest delay verified stable (s): the conservative margin."""
        return self.lo

    @property
    def mid(self) -> np.ndarray:
        """Bracket midpoint (s); ``lo`` where ``hi`` is infinite."""
        return np.where(np.isfinite(self.hi), 0.5 * (self.lo + self.hi), self.lo)

    def table(self, names: Optional[Sequence[str]] = None) -> str:
        rows = []
        for i in range(self.lo.shape[0]):
            nm = names[i] if names is not None else str(i)
            cells = []
            for j, c in enumerate(self.criteria):
                hi = "inf" if not np.isfinite(self.hi[i, j]) else f"{self.hi[i, j]:.5g}"
                cells.append(f"{c}: [{self.lo[i, j]:.5g}, {hi}]")
            rows.append(f"{nm}: " + "  ".join(cells))
        return "\n".join(rows)


def _snap(x, dt):
    return np.round(np.asarray(x, dtype=float) / dt) * dt if dt else np.asarray(x, dtype=float)


def delay_margin_bisection(run: Callable[[np.ndarray, np.ndarray], object], n_configs: int,
                           criteria: Union[InstabilityCriterion, Sequence[InstabilityCriterion],
                                           Mapping[str, InstabilityCriterion]],
                           tau_max, tau_min: float = 0.0, dt: Optional[float] = None, probes: int = 12,
                           first_probes: Optional[int] = None, log_probes: Optional[int] = None, rounds: int = 3,
                           rtol: float = 0.0,
                           brackets: Optional[np.ndarray] = None, progress: bool = False) -> DelayMarginResult:
    """Time-delay margins of ``n_configs`` closed loops by batched multi-probe bisection.

    Each round puts, for every configuration whose bracket is still open under some criterion,
    ``probes`` delays inside that bracket (first round: ``first_probes`` log-spaced delays on
    ``[tau_min, tau_max]`` plus zero) and simulates all of them as the members of **one** call
    ``run(config_index, delays)``.  Every criterion judges every member; for a configuration and a
    criterion the new bracket is ``[largest stable probe below the smallest unstable one, smallest
    unstable probe]`` — all probes of that configuration count, whichever criterion asked for them.

    Parameters
    ----------
    run : callable
        ``run(config_index (B,) int, delays (B,) float) -> SimResult``: simulate member ``b`` with
        configuration ``config_index[b]`` and input delay ``delays[b]`` (seconds).
    n_configs : int
    criteria : criterion, list of criteria or {name: criterion}
        Instability criteria (see :class:`Divergence`, :class:`OscillationOnset`).
    tau_max : float or (n_configs,)
        Largest delay probed (s).
    tau_min : float
        Smallest positive delay of the first, log-spaced round (s); default ``dt`` or
        ``tau_max/1000``.
    dt : float, optional
        Integration step of ``run``: probes are snapped to multiples of it and a bracket one step
        wide is closed.
    probes : int
        Probes per open (configuration, bracket) in the refinement rounds.
    first_probes : int, optional
        Probes of the first round (default ``2 * probes``).
    log_probes : int, optional
        Probes of a log-spaced first round where ``brackets`` has a NaN row (default ``first_probes``).
    rounds : int
        Number of rounds, the first included.
    rtol : float
        Close a bracket when ``hi − lo ≤ rtol · hi``.
    brackets : (n_configs, 2), optional
        Initial ``[lo, hi]`` expected stable / unstable (for example from a linear analysis): the
        first round probes ``first_probes`` delays evenly on ``[lo, hi]``, ends included, instead of the
        log-spaced grid; a row of NaN keeps the log-spaced grid (``log_probes`` delays) for that
        configuration.  A bracket that turns out wrong is repaired where the probes allow it: an
        unstable ``lo`` moves the search below it; a stable ``hi`` leaves ``hi = inf`` (margin ``≥ hi``).
    progress : bool
        Print one line per round.

    Returns
    -------
    DelayMarginResult
    """
    if isinstance(criteria, InstabilityCriterion) or callable(criteria) and not isinstance(criteria, (list, tuple, dict)):
        criteria = [criteria]
    if isinstance(criteria, Mapping):
        names = list(criteria.keys())
        crit = list(criteria.values())
    else:
        crit = list(criteria)
        names = [getattr(c, "name", f"c{i}") for i, c in enumerate(crit)]
        seen = {}
        for i, n in enumerate(names):
            if n in seen:
                names[i] = f"{n}{i}"
            seen[n] = 1
    n_c = len(crit)
    if n_c == 0:
        raise ConfigError("criteria", "needs at least one instability criterion")
    n_configs = int(n_configs)
    tmax = np.broadcast_to(np.asarray(tau_max, dtype=float), (n_configs,)).copy()
    if np.any(~(tmax > 0)):
        raise ConfigError("tau_max", f"must be > 0, got {tau_max!r}")
    if dt is not None and not dt > 0:
        raise ConfigError("dt", f"must be > 0, got {dt!r}")
    if int(probes) < 1 or int(rounds) < 1:
        raise ConfigError("probes", f"probes and rounds must be >= 1, got {probes!r}, {rounds!r}")
    probes = int(probes)
    first_probes = int(first_probes or 2 * probes)
    log_probes = int(log_probes or first_probes)
    lo0 = np.zeros(n_configs)
    hi0 = np.full(n_configs, np.inf)
    if brackets is not None:
        br = np.asarray(brackets, dtype=float).reshape(n_configs, 2)
        given = np.isfinite(br).all(axis=1)
        if np.any(~(br[given, 1] > br[given, 0])):
            raise ConfigError("brackets", f"need lo < hi for every configuration, got {br.tolist()}")
        lo0, hi0 = br[:, 0].copy(), br[:, 1].copy()
    lo = np.zeros((n_configs, n_c))
    hi = np.full((n_configs, n_c), np.inf)
    # every probe simulated so far: per config, delay -> unstable flags (n_c,)
    seen: List[Dict[float, np.ndarray]] = [dict() for _ in range(n_configs)]
    history = []
    runs = 0
    members = 0
    tic = time.perf_counter()
    step = float(dt) if dt else 0.0

    def is_open(i, j):
        if not np.isfinite(hi[i, j]) or hi[i, j] <= 0.0:
            return False
        width = hi[i, j] - lo[i, j]
        if step and width <= step * (1 + 1e-9):
            return False
        return width > rtol * hi[i, j]

    def update(i):
        ds = np.array(sorted(seen[i]))
        fl = np.array([seen[i][d] for d in ds]).reshape(len(ds), n_c)
        for j in range(n_c):
            uns = ds[fl[:, j]]
            h = float(uns.min()) if uns.size else np.inf
            stab = ds[(~fl[:, j]) & (ds < h)]
            lo[i, j] = float(stab.max()) if stab.size else 0.0
            hi[i, j] = h

    r_done = 0
    for rnd in range(int(rounds)):
        cfg, dl = [], []
        for i in range(n_configs):
            want = set()
            if rnd == 0 and brackets is None:
                t0 = tau_min if tau_min > 0 else (step if step else tmax[i] * 1e-3)
                t0 = min(t0, tmax[i])
                grid = np.concatenate([[0.0], np.geomspace(t0, tmax[i], max(first_probes - 1, 1))])
                want.update(_snap(grid, dt).tolist())
            elif rnd == 0:
                if np.isfinite(lo0[i]) and np.isfinite(hi0[i]):
                    # verify the given bracket: probe both ends and the inside
                    grid = np.linspace(lo0[i], hi0[i], first_probes)
                else:  # no bracket for this configuration: log-spaced grid
                    t0 = min(tau_min if tau_min > 0 else (step if step else tmax[i] * 1e-3), tmax[i])
                    grid = np.concatenate([[0.0], np.geomspace(t0, tmax[i], max(log_probes - 1, 1))])
                want.update(_snap(grid, dt).tolist())
            else:
                for j in range(n_c):
                    if is_open(i, j):
                        g = np.linspace(lo[i, j], hi[i, j], probes + 2)[1:-1]
                        want.update(_snap(g, dt).tolist())
            want = sorted(d for d in want if d not in seen[i] and d >= 0)
            cfg += [i] * len(want)
            dl += want
        if not dl:
            break
        cfg = np.asarray(cfg, dtype=int)
        dl = np.asarray(dl, dtype=float)
        res = run(cfg, dl)
        runs += 1
        members += len(dl)
        flags = {}
        for j, c in enumerate(crit):
            f = np.asarray(c(res), dtype=bool).reshape(-1)
            if f.shape[0] != len(dl):
                raise ConfigError("criteria", f"criterion {names[j]} returned {f.shape[0]} flags for {len(dl)} members")
            flags[names[j]] = f
        for b in range(len(dl)):
            seen[cfg[b]][float(dl[b])] = np.array([flags[n][b] for n in names])
        history.append({"config": cfg, "delays": dl, "unstable": flags})
        for i in set(cfg.tolist()):
            update(i)
        r_done = rnd + 1
        n_open = sum(is_open(i, j) for i in range(n_configs) for j in range(n_c))
        if progress:
            print(f"  delay-margin round {rnd + 1}: {len(dl)} members, {n_open} brackets open "
                  f"({time.perf_counter() - tic:.1f} s)", flush=True)
        if n_open == 0:
            break
    return DelayMarginResult(lo, hi, names, r_done, runs, members, time.perf_counter() - tic, history)
