"""``neuroadapt bench``: the wing-rock benchmark, neuroadapt against hand-written peers in one process.

The case is ``configs/wingrock_sigma.yaml`` (embedded below as :data:`CASE`): wing rock,
7 x 7 Gaussian RBF + bias (50 features), MRAC with σ-modification (Γ = 10, σ = 0.01),
RK4 at dt = 1e-3, 2 s of simulated time per variant.  Variants:

``neuroadapt_b1``, ``neuroadapt_b1024``
    :meth:`neuroadapt.sim.ClosedLoop.simulate` (compiled engine by default, ``--engine``).
``eager_b1``
    :meth:`~neuroadapt.sim.ClosedLoop.simulate` with the eager engine, one member (0.5 s simulated).
``ckernel_b1``, ``ckernel_b1024``
    the same with the C kernel (``compile="c"``, :mod:`neuroadapt.sim.engine.ckernel`); CPU only, the
    large batch not in ``--quick``.
``numpy_loop_b1``
    a plain numpy RK4 loop, one member.
``numpy_vectorized_b1024``
    the same loop on ``(B, ...)`` arrays.
``scipy_solve_ivp_b1``
    :func:`scipy.integrate.solve_ivp` (RK45, rtol = 1e-6, atol = 1e-9, ``t_eval`` on the dt grid).
``python_control_b1``
    :func:`control.input_output_response` with the same tolerances (skipped when python-control
    is not installed).

Speed is counted in dt-equivalent run-steps (B x T / dt) per second of steady-state wall time;
compilation is excluded and reported beside it (``compile_s``).  A speed counts only when the
variant's RMS tracking error ``sqrt(mean_k |x_k - x_m,k|^2)`` (k = 1 … N on the dt grid) agrees with
the reference (the numpy loop) to 1e-6 for the fixed-step variants and 1e-4 for the adaptive
ones; a variant that disagrees is reported with ``"agrees": false`` and left out of the ratios.

``time_to_result`` (full runs; ``--time-to-result`` alone): the wall time from process start to
outputs written of ``neuroadapt run`` on the 20 000-step case with an empty compile cache (``cold_s``)
and with the cache filled (``warm_s``), beside a fresh process running the numpy loop
(``numpy_loop_s``); see :func:`time_to_result_bench`.

``auto`` (``--auto`` alone): ``neuroadapt run`` at 2 000, 20 000 and 200 000 steps with the eager
engine and with ``compile="auto"`` on an empty cache, each a fresh process; see :func:`auto_bench`.
``compiles`` (``--compiles`` alone): every shipped config on the compiled engine, or the reason it
fell back; see :func:`compiles_bench`.

``--json`` prints one JSON object on the last line of stdout.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from typing import Callable, Dict, List, Optional

import numpy as np

#: The benchmark case (identical to configs/wingrock_sigma.yaml; change both together).
CASE = {
    "name": "wingrock_sigma",
    "plant": {"type": "wing_rock", "x0": [1.0, 0.0]},
    "network": {"type": "rbf", "low": [-2.0, -2.0], "high": [2.0, 2.0], "n": 7, "width": 0.8, "bias": True},
    "law": {"Gamma": 10.0, "terms": [{"type": "gradient"}, {"type": "sigma", "sigma": 0.01}]},
    "controller": {"type": "mrac", "Q": [[1.0, 0.0], [0.0, 1.0]]},
    "reference": {"type": "sum_of_sines", "amplitudes": [1.0, 0.5], "omegas": [0.5, 1.3]},
    "ref_model": {"type": "second_order", "omega_n": 1.0, "zeta": 0.707, "x_m0": [0.0, 0.0]},
    "sim": {"T": 20.0, "dt": 1.0e-3, "method": "rk4"},
}

W_TRUE = np.array([0.8, 0.2314, 0.6918, -0.6245, 0.0095, 0.0214])
TOL_FIXED = 1e-6
TOL_ADAPTIVE = 1e-4
#: Targets of the issue (ratios measured in the same run).
TARGETS = {"b1024_vs_numpy_vectorized": 15.0, "b1024_vs_solve_ivp": 90.0, "b1_vs_solve_ivp": 2.0,
           "eager_b1_vs_numpy_loop": 1.0 / 3.0}


# ============================================================================ reference dynamics (numpy)
class WingRockNumpy:
    """The benchmark closed loop written out by hand in numpy (state ``[x_m (2), x (2), Θ (m)]``)."""

    def __init__(self, n_grid: int = 7):
        from scipy.linalg import solve_continuous_lyapunov

        net = CASE["network"]
        g = np.linspace(net["low"][0], net["high"][0], n_grid)
        h = np.linspace(net["low"][1], net["high"][1], n_grid)
        self.c = np.array([[a, b] for a in g for b in h])  # (nc, 2); the order does not matter (Θ(0) = 0)
        self.inv2w2 = 1.0 / (2.0 * net["width"] ** 2)
        self.m = len(self.c) + 1
        wn, z = CASE["ref_model"]["omega_n"], CASE["ref_model"]["zeta"]
        self.A_m = np.array([[0.0, 1.0], [-wn ** 2, -2 * z * wn]])
        self.B_m = np.array([0.0, wn ** 2])
        self.K_x = np.array([wn ** 2, 2 * z * wn])  # A - B K_x = A_m for A = [[0, 1], [0, 0]], B = [0, 1]
        self.K_r = wn ** 2
        P = solve_continuous_lyapunov(self.A_m.T, -np.eye(2))
        self.PB = P[:, 1].copy()
        self.Gamma = CASE["law"]["Gamma"]
        self.sigma = CASE["law"]["terms"][1]["sigma"]
        self.amp = np.array(CASE["reference"]["amplitudes"])
        self.om = np.array(CASE["reference"]["omegas"])
        self.x0 = np.array(CASE["plant"]["x0"])
        self.n = 4 + self.m

    def y0(self, B: Optional[int] = None) -> np.ndarray:
        y = np.zeros(self.n)
        y[2:4] = self.x0
        return y if B is None else np.tile(y, (B, 1))

    def r(self, t: float) -> float:
        return float(np.sum(self.amp * np.sin(self.om * t)))

    # one member: y (n,)
    def f(self, t: float, y: np.ndarray) -> np.ndarray:
        xm, x, th = y[0:2], y[2:4], y[4:]
        x1, x2 = x[0], x[1]
        r = self.r(t)
        d = x - self.c
        phi = np.empty(self.m)
        phi[:-1] = np.exp(-(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) * self.inv2w2)
        phi[-1] = 1.0
        u = -(self.K_x[0] * x1 + self.K_x[1] * x2) + self.K_r * r - phi @ th
        delta = W_TRUE @ np.array([1.0, x1, x2, abs(x1) * x2, abs(x2) * x2, x1 ** 3])
        e = x - xm
        dy = np.empty(self.n)
        dy[0:2] = self.A_m @ xm + self.B_m * r
        dy[2] = x2
        dy[3] = u + delta
        dy[4:] = self.Gamma * (phi * (e @ self.PB) - self.sigma * th)
        return dy

    # batch: Y (B, n)
    def fb(self, t: float, Y: np.ndarray) -> np.ndarray:
        xm, x, th = Y[:, 0:2], Y[:, 2:4], Y[:, 4:]
        x1, x2 = x[:, 0], x[:, 1]
        r = self.r(t)
        d1 = x1[:, None] - self.c[None, :, 0]
        d2 = x2[:, None] - self.c[None, :, 1]
        phi = np.empty((Y.shape[0], self.m))
        phi[:, :-1] = np.exp(-(d1 * d1 + d2 * d2) * self.inv2w2)
        phi[:, -1] = 1.0
        u = -(self.K_x[0] * x1 + self.K_x[1] * x2) + self.K_r * r - np.einsum("bm,bm->b", phi, th)
        delta = (W_TRUE[0] + W_TRUE[1] * x1 + W_TRUE[2] * x2 + W_TRUE[3] * np.abs(x1) * x2
                 + W_TRUE[4] * np.abs(x2) * x2 + W_TRUE[5] * x1 ** 3)
        e = x - xm
        dY = np.empty_like(Y)
        dY[:, 0:2] = xm @ self.A_m.T + self.B_m[None, :] * r
        dY[:, 2] = x2
        dY[:, 3] = u + delta
        dY[:, 4:] = self.Gamma * (phi * (e @ self.PB)[:, None] - self.sigma * th)
        return dY


def _rk4(f, t, y, dt):
    h2 = 0.5 * dt
    k1 = f(t, y)
    k2 = f(t + h2, y + h2 * k1)
    k3 = f(t + h2, y + h2 * k2)
    k4 = f(t + dt, y + dt * k3)
    return y + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def run_numpy_loop(T: float, dt: float) -> dict:
    sysn = WingRockNumpy()
    N = int(round(T / dt))
    y = sysn.y0()
    s = 0.0
    tic = time.perf_counter()
    for k in range(N):
        y = _rk4(sysn.f, k * dt, y, dt)
        e = y[2:4] - y[0:2]
        s += float(e @ e)
    wall = time.perf_counter() - tic
    return {"rms": np.array([math.sqrt(s / N)]), "wall": wall, "batch": 1, "steps": N}


def run_numpy_vectorized(T: float, dt: float, B: int) -> dict:
    sysn = WingRockNumpy()
    N = int(round(T / dt))
    Y = sysn.y0(B)
    s = np.zeros(B)
    tic = time.perf_counter()
    for k in range(N):
        Y = _rk4(sysn.fb, k * dt, Y, dt)
        E = Y[:, 2:4] - Y[:, 0:2]
        s += (E * E).sum(1)
    wall = time.perf_counter() - tic
    return {"rms": np.sqrt(s / N), "wall": wall, "batch": B, "steps": N}


def run_solve_ivp(T: float, dt: float) -> dict:
    from scipy.integrate import solve_ivp

    sysn = WingRockNumpy()
    N = int(round(T / dt))
    t_eval = np.arange(N + 1) * dt
    tic = time.perf_counter()
    sol = solve_ivp(sysn.f, (0.0, N * dt), sysn.y0(), method="RK45", rtol=1e-6, atol=1e-9, t_eval=t_eval)
    wall = time.perf_counter() - tic
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    E = sol.y[2:4, 1:] - sol.y[0:2, 1:]
    return {"rms": np.array([math.sqrt(float((E * E).sum(0).mean()))]), "wall": wall, "batch": 1, "steps": N,
            "nfev": int(sol.nfev)}


def run_python_control(T: float, dt: float) -> dict:
    import control as ct

    sysn = WingRockNumpy()
    N = int(round(T / dt))
    t = np.arange(N + 1) * dt
    sys_ = ct.nlsys(lambda tt, x, u, params: sysn.f(tt, x), None, inputs=0, outputs=sysn.n, states=sysn.n,
                    name="wingrock")
    tic = time.perf_counter()
    resp = ct.input_output_response(sys_, t, 0.0, sysn.y0(), solve_ivp_method="RK45",
                                    solve_ivp_kwargs={"rtol": 1e-6, "atol": 1e-9})
    wall = time.perf_counter() - tic
    X = np.asarray(resp.states)
    E = X[2:4, 1:] - X[0:2, 1:]
    return {"rms": np.array([math.sqrt(float((E * E).sum(0).mean()))]), "wall": wall, "batch": 1, "steps": N}


# ============================================================================ neuroadapt
def build_case(n_grid: int = 7):
    from .config import build, resolve

    cfg = json.loads(json.dumps(CASE))
    cfg["network"]["n"] = int(n_grid)
    return build(resolve(cfg))


def run_neuroadapt(T: float, dt: float, B: int, engine: str, dtype: str, device: str, repeats: int = 1,
                   block_size: Optional[int] = None) -> dict:
    loop, _ = build_case()
    return _simulate(loop, T, dt, B, engine, dtype, device, repeats, block_size)


def _simulate(loop, T, dt, B, engine, dtype, device, repeats=1, block_size=None) -> dict:
    import torch

    comp = {"compiled": True, "eager": False, "auto": "auto", "c": "c"}[engine]
    td = {"float64": torch.float64, "float32": torch.float32}[dtype]
    best = None
    first = None
    tic_all = time.perf_counter()
    for i in range(max(1, repeats)):
        res = loop.simulate(T=T, dt=dt, batch=B, method="rk4", record_every=int(round(T / dt)), compile=comp,
                            dtype=td, device=device, block_size=block_size)
        info = res.info
        if first is None:
            first = info
            acc = res.accum
            rms = np.sqrt(acc["sum_e2"] / np.maximum(acc["n"], 1))
        sps = info["steps_per_s"]
        if best is None or sps > best["steps_per_s"]:
            best = info
    wall_all = time.perf_counter() - tic_all
    sps = best["steps_per_s"]
    return {"rms": rms, "wall": (best["timed_steps"] / sps) if sps else float("nan"), "batch": B,
            "steps": first["n_steps"], "steps_per_s_member": sps, "engine": first["engine"],
            "compile_s": float(first["compile_s"]), "compile_cache": first.get("compile_cache"),
            "trace_s": first.get("trace_s"), "fallback": first.get("fallback"), "timed_steps": best["timed_steps"],
            "repeats": max(1, repeats), "total_wall_s": wall_all,
            "layout": {k: first.get(k) for k in ("blocks", "block_size", "threads", "blocking") if k in first}}


# ============================================================================ driver
def machine_info(threads: int, device: str) -> dict:
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    info = {"cpu": cpu, "cores": os.cpu_count(), "torch_threads": threads, "torch": torch.__version__,
            "numpy": np.__version__, "python": platform.python_version(), "platform": platform.platform(),
            "device": device, "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "(unset: libgomp default)")}
    try:
        info["load_avg_1min_at_start"] = os.getloadavg()[0]
    except OSError:
        pass
    if device.startswith("cuda"):
        info["gpu"] = torch.cuda.get_device_name(torch.device(device))
    return info


def _entry(name, r, tol, ref_rms, adaptive):
    B = r["batch"]
    if "steps_per_s_member" in r:
        rsps = r["steps_per_s_member"] * B
    else:
        rsps = B * r["steps"] / r["wall"] if r["wall"] > 0 else float("nan")
    err = float(np.max(np.abs(r["rms"] - ref_rms)))
    e = {"run_steps_per_s": float(rsps), "rms_error": float(r["rms"][0]), "rms_spread": float(np.ptp(r["rms"])),
         "batch": int(B), "sim_time_s": r["steps"] * 1e-3, "steady_wall_s": float(r["wall"]),
         "rms_deviation": err, "tolerance": tol, "agrees": bool(err <= tol), "method": "adaptive" if adaptive else "fixed"}
    for k in ("engine", "compile_s", "compile_cache", "trace_s", "fallback", "repeats", "nfev", "layout"):
        if k in r:
            e[k] = r[k]
    return e


def _layout_text(layout: Optional[dict]) -> str:
    """``", 4 blocks x 256 on 2 threads"`` (or ``", one kernel on 2 threads"``) for a compiled run."""
    if not layout or not layout.get("blocks"):
        return ""
    if layout["blocks"] > 1:
        return f", {layout['blocks']} blocks x {layout['block_size']} on {layout['threads']} threads"
    return f", one kernel on {layout.get('threads') or 1} thread{'s' if (layout.get('threads') or 1) > 1 else ''}"


def _fmt(x, nd=3):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if abs(x) >= 1e6:
        return f"{x / 1e6:.2f} M"
    if abs(x) >= 1e3:
        return f"{x / 1e3:.1f} k"
    return f"{x:.{nd}g}"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="neuroadapt bench", description="wing-rock benchmark: neuroadapt vs peers")
    p.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    p.add_argument("--quick", action="store_true",
                   help="tiny version (0.05 s simulated, B = 16 instead of 1024, eager engine, no scaling table)")
    p.add_argument("--device", default="cpu", help="device of the neuroadapt variants (cpu, cuda, cuda:1 …)")
    p.add_argument("--dtype", default="float64", choices=["float64", "float32"], help="dtype of the neuroadapt runs")
    p.add_argument("--engine", default=None, choices=["compiled", "eager", "auto", "c"],
                   help="neuroadapt engine (default compiled; eager with --quick)")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: the number of cores)")
    p.add_argument("--T", type=float, default=None, help="simulated seconds per variant (default 2)")
    p.add_argument("--batch", type=int, default=None, help="the large batch (default 1024)")
    p.add_argument("--repeats", type=int, default=3, help="timed repeats of the neuroadapt variants (best counts)")
    p.add_argument("--no-scaling", action="store_true", help="skip the scaling table")
    p.add_argument("--block-size", type=int, default=None,
                   help="members per compiled block on CPU (default from the state width: 256 for this case; "
                        "0: the whole batch as one kernel parallelised by OpenMP, the engine's layout before "
                        "member blocks)")
    p.add_argument("--omp-wait", default=None, choices=["passive", "active", "inherit"],
                   help="OMP_WAIT_POLICY of the run (default passive: the bench re-runs itself in a child process "
                        "with it set; on a machine shared with other jobs, spinning OpenMP threads cost the compiled "
                        "B = 1024 kernel an order of magnitude). inherit: leave the environment as it is; "
                        "the default with --quick")
    p.add_argument("--study", action="store_true",
                   help="only the study benchmark (neuroadapt.study.bench): a 16-point Gamma x sigma grid x 64 "
                        "members, T = 2 s, on 1 and 2 local workers and a 2-worker Dask LocalCluster, against a "
                        "shell loop of 16 `neuroadapt run` processes; JSON section \"study\"")
    p.add_argument("--budgets", action="store_true",
                   help="only the CPU budgets of the everyday commands (formerly timed assertions of the test "
                        "suite): `neuroadapt demo` 60 CPU-s, `reproduce tao2001 --quick` and `reproduce yao1997 "
                        "--quick` 90 CPU-s each; JSON section \"budgets\"")
    p.add_argument("--time-to-result", action="store_true",
                   help="only the time-to-result section: `neuroadapt run` of the benchmark case (20 000 steps, "
                        "figures off) in a fresh process with an empty compile cache and again with it filled, "
                        "beside a fresh process running the plain numpy loop; JSON section \"time_to_result\" "
                        "{cold_s, warm_s, numpy_loop_s, ...}")
    p.add_argument("--auto", action="store_true",
                   help="only the automatic-engine section: `neuroadapt run` of the benchmark case at 2 000, 20 000 "
                        "and 200 000 steps (--auto-steps), each in a fresh process with sim.compile false and with "
                        "sim.compile auto on an empty cache; JSON section \"auto\" {rows: [{steps, eager_s, auto_s, "
                        "auto_vs_eager, ...}]}")
    p.add_argument("--auto-steps", default=None, help="run lengths of --auto, comma-separated (default 2000,20000,200000)")
    p.add_argument("--compiles", action="store_true",
                   help="only the compile check: every config of configs/ for 50 steps with sim.compile true, each in "
                        "a fresh process on an empty cache: the engine that ran and any fallback reason; JSON section "
                        "\"compiles\" (several minutes: one cold compile per config; with --engine c the C kernel, "
                        "sim.compile c, seconds per config)")
    p.add_argument("--no-time-to-result", action="store_true", help="skip the time-to-result section")
    p.add_argument("--ttr-compile", dest="engine_ttr", default="auto", choices=["auto", "true", "false"],
                   help="sim.compile of the time-to-result runs (default auto, what a user gets)")
    p.add_argument("--budget", type=float, default=270.0,
                   help="seconds the whole bench may take; scaling shapes that would overrun it are skipped")
    return p


#: (batch, RBF grid side) of the scaling table; (1, 7) and (1024, 7) are the main variants.
SCALING_SHAPES = [(1, 7), (64, 7), (1024, 7), (4096, 7), (1024, 5), (1024, 10), (1024, 20)]


def scaling_T(B: int, m: int, T: float = 2.0) -> float:
    """Simulated seconds of a scaling shape: ``T``, shortened for the large shapes (work ~ B m T)."""
    return round(max(0.2, min(T, T * 1024 * 50 / (B * m))), 1)


def _study_main(args) -> int:
    """``--study``: the study benchmark alone (``--T``, ``--quick``: 0.05 s and 8 members)."""
    from .runner import jsonable
    from .study.bench import study_bench

    log = sys.stderr if args.json else sys.stdout
    T = args.T if args.T is not None else (0.05 if args.quick else 2.0)
    doc = study_bench(T=T, mc=8 if args.quick else 64, log=lambda m: print(m, file=log, flush=True))
    for k in ("local_1_s", "local_2_s", "dask_2_s", "shell_loop_s", "local_2_vs_shell_loop", "max_abs_diff_rms",
              "load_avg_1min_before", "load_avg_1min_after"):
        v = doc.get(k)
        print(f"  {k:<24} {'-' if v is None else format(v, '.4g')}", file=log, flush=True)
    if args.json:
        print(json.dumps(jsonable({"study": doc}), allow_nan=False), flush=True)
    return 0


#: CPU seconds each everyday command should stay within (the bounds the test suite asserted until they
#: moved here: a timed assertion fails on a slower machine without any behaviour being wrong).
CPU_BUDGETS = {"demo": 60.0, "reproduce tao2001 --quick": 90.0, "reproduce yao1997 --quick": 90.0}


def budgets_bench(log=print) -> dict:
    """CPU and wall seconds of the commands of :data:`CPU_BUDGETS`, each in this process, against its budget."""
    import io
    import tempfile
    import time

    from .repro import reproduce
    from .runner import run_demo

    out = {}
    with tempfile.TemporaryDirectory() as d:
        jobs = {"demo": lambda: run_demo(os.path.join(d, "demo"), progress=False, figures=False, stream=io.StringIO()),
                "reproduce tao2001 --quick": lambda: reproduce("tao2001", quick=True, progress=False,
                                                               stream=io.StringIO()),
                "reproduce yao1997 --quick": lambda: reproduce("yao1997", quick=True, progress=False,
                                                               stream=io.StringIO())}
        for name, job in jobs.items():
            c0, w0 = time.process_time(), time.perf_counter()
            job()
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
            out[name] = {"cpu_s": cpu, "wall_s": wall, "budget_cpu_s": CPU_BUDGETS[name],
                         "within_budget": cpu <= CPU_BUDGETS[name]}
            log(f"  {name:<28} {cpu:7.1f} CPU-s {wall:7.1f} s wall  (budget {CPU_BUDGETS[name]:g} CPU-s: "
                f"{'within' if cpu <= CPU_BUDGETS[name] else 'OVER'})")
    return out


#: Aims of the time-to-result section (ratios to the numpy loop's time in the same bench run).
TIME_TO_RESULT_AIMS = {"cold_vs_numpy_loop": 1.0, "warm_vs_numpy_loop": 0.2}

#: The numpy loop's process: this file loaded on its own (numpy and scipy.linalg only), so that the
#: baseline pays what a hand-written numpy script pays at start-up, not the import of torch.
_NUMPY_LOOP_SCRIPT = (
    "import importlib.util, sys\n"
    "spec = importlib.util.spec_from_file_location('numpy_reference', {path!r})\n"
    "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n"
    "assert 'torch' not in sys.modules\n"
    "r = m.run_numpy_loop({T!r}, {dt!r})\n"
    "print(r['rms'][0])\n"
)


def _timed_process(cmd: List[str], env: dict, cwd: str) -> dict:
    """Wall seconds of one fresh process, start to exit, and its exit status."""
    import subprocess

    tic = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - tic
    tail = (proc.stderr.strip().splitlines() or [""])[-1][:300]
    return {"wall_s": wall, "rc": proc.returncode, "stderr_tail": tail, "stdout": proc.stdout}


def _case_file(d: str, compile: str, T: Optional[float] = None, name: str = "case") -> str:
    """The benchmark case as a config file in ``d`` with ``sim.compile`` (and ``sim.T``) set."""
    from .config import _yaml

    cfg = {k: v for k, v in CASE.items()}
    value = {"true": True, "false": False}.get(str(compile).lower(), compile)  # a YAML boolean, not the string
    cfg["sim"] = dict(CASE["sim"], compile=value, **({} if T is None else {"T": T}))
    path = os.path.join(d, f"{name}.yaml")
    with open(path, "w") as fh:
        fh.write(_yaml.dumps(cfg))
    return path


def _fresh_caches(d: str) -> dict:
    """The environment of a bench process whose compile caches are the (empty) folders under ``d``."""
    return dict(os.environ, NEUROADAPT_CACHE_DIR=os.path.join(d, "cache"),
                TORCHINDUCTOR_CACHE_DIR=os.path.join(d, "inductor"), MPLBACKEND="Agg")


def _run_process(path: str, env: dict, d: str, name: str, extra: tuple = ()) -> dict:
    """``neuroadapt run path [extra…]`` in a fresh process (figures off): its wall time and its
    ``metrics.json`` info."""
    run_dir = os.path.join(d, f"run-{name}")
    r = _timed_process([sys.executable, "-m", "neuroadapt.cli", "run", path, "--out", run_dir, "--no-figures", "-q",
                        *extra], env, d)
    out = {"wall_s": r["wall_s"] if r["rc"] == 0 else None}
    if r["rc"] != 0:
        out["error"] = r["stderr_tail"]
        return out
    with open(os.path.join(run_dir, "metrics.json")) as fh:
        info = json.load(fh).get("info", {})
    auto = info.get("auto") or {}
    out.update(engine=info.get("engine"), compile_s=info.get("compile_s"), compile_cache=info.get("compile_cache"),
               fallback=info.get("fallback"), auto={k: auto.get(k) for k in ("decision", "switched_at_step", "background_compile_s", "eager_step_s")})
    return out


def time_to_result_bench(log=print, compile: str = "auto") -> dict:
    """Process start to outputs written: ``neuroadapt run`` of the benchmark case (:data:`CASE`, 20 000
    steps, figures off) with an empty compile cache (``cold_s``), again with the cache that run filled
    (``warm_s``), and the plain numpy loop of the same steps (``numpy_loop_s``), each a fresh process.

    ``compile`` is the run's ``sim.compile`` (``"auto"``: the loop's own choice, what a user gets by
    default).  The caches are temporary directories (``NEUROADAPT_CACHE_DIR``, ``TORCHINDUCTOR_CACHE_DIR``),
    so the machine's own caches are neither used nor touched.
    """
    import tempfile

    T, dt = CASE["sim"]["T"], CASE["sim"]["dt"]
    out: dict = {"steps": int(round(T / dt)), "compile": compile}
    with tempfile.TemporaryDirectory(prefix="neuroadapt-ttr-") as d:
        path = _case_file(d, compile)
        env = _fresh_caches(d)
        log("  time to result: numpy loop …")
        r = _timed_process([sys.executable, "-c", _NUMPY_LOOP_SCRIPT.format(path=os.path.abspath(__file__), T=T, dt=dt)], env, d)
        out["numpy_loop_s"] = r["wall_s"] if r["rc"] == 0 else None
        for name in ("cold", "warm"):
            log(f"  time to result: neuroadapt run, {name} cache …")
            r = _run_process(path, env, d, name)
            out[f"{name}_s"] = r["wall_s"]
            if "error" in r:
                out[f"{name}_error"] = r["error"]
                continue
            for k in ("engine", "compile_s", "compile_cache", "auto"):
                out[f"{name}_{k}"] = r[k]
    base = out.get("numpy_loop_s")
    for name in ("cold", "warm"):
        v = out.get(f"{name}_s")
        out[f"{name}_vs_numpy_loop"] = (v / base) if (v and base) else None
    out["aims"] = TIME_TO_RESULT_AIMS
    for name in ("numpy_loop", "cold", "warm"):
        v = out.get(f"{name}_s")
        extra = ""
        if name != "numpy_loop" and out.get(f"{name}_vs_numpy_loop") is not None:
            extra = (f"  ({out[f'{name}_vs_numpy_loop']:.2f}x the numpy loop, aim <= "
                     f"{TIME_TO_RESULT_AIMS[f'{name}_vs_numpy_loop']:g}x; engine {out.get(f'{name}_engine')}, "
                     f"compile {out.get(f'{name}_compile_s') or 0:.1f} s, cache {out.get(f'{name}_compile_cache')})")
        log(f"    {name + '_s':<14} {('%.1f' % v) if v is not None else 'failed':>8} s{extra}")
    return out


#: Run lengths of the ``--auto`` section (steps of dt = 1e-3 s).
AUTO_STEPS = (2000, 20000, 200000)


def auto_bench(steps=AUTO_STEPS, log=print) -> dict:
    """Does ``compile="auto"`` ever lose to the eager engine?  For each run length, ``neuroadapt run`` of the
    benchmark case in a fresh process with ``sim.compile: false`` (``eager_s``) and with ``sim.compile: auto``
    and an empty compile cache (``auto_s``; what a first run pays), and ``auto_vs_eager`` = ``auto_s /
    eager_s`` (aim ≤ 1: the automatic choice never makes a run slower).  Each row's caches are its own
    temporary folders."""
    import tempfile

    dt = CASE["sim"]["dt"]
    rows = []
    for n in steps:
        row: dict = {"steps": int(n)}
        with tempfile.TemporaryDirectory(prefix="neuroadapt-auto-") as d:
            env = _fresh_caches(d)
            for name, compile in (("eager", "false"), ("auto", "auto")):
                log(f"  auto vs eager: {n} steps, sim.compile {compile} …")
                r = _run_process(_case_file(d, compile, T=n * dt, name=name), env, d, name)
                row[f"{name}_s"] = r["wall_s"]
                if "error" in r:
                    row[f"{name}_error"] = r["error"]
                elif name == "auto":
                    row.update(auto_engine=r["engine"], **{f"auto_{k}": v for k, v in r["auto"].items()})
        row["auto_vs_eager"] = (row["auto_s"] / row["eager_s"]) if (row.get("auto_s") and row.get("eager_s")) else None
        rows.append(row)
        log(f"    {n:>7} steps: eager {row.get('eager_s') or float('nan'):7.1f} s, auto {row.get('auto_s') or float('nan'):7.1f} s"
            f" ({row['auto_vs_eager'] or float('nan'):.2f}x; {row.get('auto_decision')})")
    return {"rows": rows, "aim": "auto_vs_eager <= 1 at every length"}


def compiles_bench(paths: Optional[List[str]] = None, steps: int = 50, log=print, engine: str = "compiled") -> dict:
    """Does every shipped config run on the compiled engine (``engine="compiled"``: ``sim.compile: true``)
    or on the C kernel (``engine="c"``: ``sim.compile: c``)?  Each config of ``configs/`` (or ``paths``)
    runs ``steps`` steps in a fresh process on an empty compile cache (one per config, so every row pays
    its own trace and build); the row gives the engine that ran, the build time and, for a run that fell
    back to the eager engine, the reason its one warning gave."""
    import glob
    import tempfile

    from .config import load as load_config

    want, value = ("ckernel", "c") if engine == "c" else ("compiled", "true")
    if paths is None:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        paths = sorted(glob.glob(os.path.join(root, "configs", "*.yaml")))
    rows = {}
    for path in paths:
        name = os.path.splitext(os.path.basename(path))[0]
        dt = float(load_config(path)["sim"]["dt"])
        with tempfile.TemporaryDirectory(prefix="neuroadapt-compiles-") as d:
            r = _run_process(os.path.abspath(path), _fresh_caches(d), d, name,
                             ("--set", f"sim.compile={value}", "--set", f"sim.T={steps * dt!r}"))
        row = {k: r.get(k) for k in ("wall_s", "engine", "compile_s", "fallback", "error") if k in r}
        row.setdefault("engine", None)
        rows[name] = row
        log(f"  {name:<28} {row['engine'] or 'failed':<9} {row['wall_s'] or float('nan'):6.1f} s"
            f"{'  ' + str(row.get('fallback') or row.get('error')) if row['engine'] != want else ''}")
    n = sum(1 for r in rows.values() if r["engine"] == want)
    log(f"  {want}: {n} of {len(rows)} configs")
    return {"configs": rows, want: n, "total": len(rows), "steps": steps, "engine": want}


def _section_main(name: str, section: Callable[[Callable[[str], None]], dict], as_json: bool) -> int:
    """Run one section of the bench alone: its lines on stdout (stderr with ``--json``, whose object is then
    the last line of stdout)."""
    from .runner import jsonable

    log = sys.stderr if as_json else sys.stdout
    doc = section(lambda m: print(m, file=log, flush=True))
    if as_json:
        print(json.dumps(jsonable({name: doc}), allow_nan=False), flush=True)
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    if args.study:
        return _study_main(args)
    sections = {  # a section alone: its log lines, then (--json) {"<section>": {...}} on the last line
        "time_to_result": lambda say: time_to_result_bench(log=say, compile=args.engine_ttr),
        "auto": lambda say: auto_bench(tuple(int(x) for x in args.auto_steps.split(",")) if args.auto_steps
                                       else AUTO_STEPS, log=say),
        "compiles": lambda say: compiles_bench(log=say, engine="c" if args.engine == "c" else "compiled"),
        "budgets": lambda say: budgets_bench(log=say),
    }
    for name, section in sections.items():
        if getattr(args, name):
            return _section_main(name, section, args.json)
    wait = args.omp_wait or ("inherit" if args.quick else "passive")
    if wait != "inherit" and os.environ.get("OMP_WAIT_POLICY", "").lower() != wait:
        # libgomp reads OMP_WAIT_POLICY once, when it is loaded: set it for a fresh interpreter
        import subprocess

        env = dict(os.environ, OMP_WAIT_POLICY=wait.upper())
        return subprocess.call([sys.executable, "-m", "neuroadapt.bench", *argv], env=env)
    import torch

    t_start = time.perf_counter()
    threads = args.threads or os.cpu_count() or 1
    torch.set_num_threads(threads)
    quick = args.quick
    T = args.T if args.T is not None else (0.05 if quick else 2.0)
    dt = CASE["sim"]["dt"]
    Bbig = args.batch if args.batch is not None else (16 if quick else 1024)
    engine = args.engine or ("eager" if quick else "compiled")
    repeats = 1 if quick else max(1, args.repeats)
    device = args.device
    if device.startswith("cuda") and not torch.cuda.is_available():
        print("neuroadapt bench: --device cuda but CUDA is not available", file=sys.stderr)
        return 2
    log = sys.stderr if args.json else sys.stdout

    def say(msg):
        print(msg, file=log, flush=True)

    say(f"wing-rock benchmark: T = {T:g} s, dt = {dt:g}, threads = {threads}, device = {device}, "
        f"dtype = {args.dtype}, engine = {engine}")
    raw: Dict[str, dict] = {}
    notes: Dict[str, str] = {}

    def run(name, fn, *a):
        say(f"  running {name} …")
        tic = time.perf_counter()
        try:
            raw[name] = fn(*a)
        except ModuleNotFoundError as exc:
            notes[name] = f"not run: {exc}"
        say(f"    done in {time.perf_counter() - tic:.1f} s")

    run("numpy_loop_b1", run_numpy_loop, T, dt)
    run("numpy_vectorized_b1024", run_numpy_vectorized, T, dt, Bbig)
    run("scipy_solve_ivp_b1", run_solve_ivp, T, dt)
    run("python_control_b1", run_python_control, T, dt)
    T_eager = min(T, 0.5)  # the eager engine's 2 s would cost a minute of the bench
    run("eager_b1", run_neuroadapt, T_eager, dt, 1, "eager", args.dtype, device, 1)
    run("neuroadapt_b1", run_neuroadapt, T, dt, 1, engine, args.dtype, device, repeats, args.block_size)
    run("neuroadapt_b1024", run_neuroadapt, T, dt, Bbig, engine, args.dtype, device, repeats, args.block_size)
    if device == "cpu":
        run("ckernel_b1", run_neuroadapt, T, dt, 1, "c", args.dtype, device, repeats)
        if not quick:
            run("ckernel_b1024", run_neuroadapt, T, dt, Bbig, "c", args.dtype, device, 1)
    if device.startswith("cuda") and not quick:
        run("neuroadapt_b65536", run_neuroadapt, T, dt, 65536, engine, args.dtype, device, 1)

    ref = raw["numpy_loop_b1"]["rms"][0]
    # the eager variant runs a shorter horizon: its reference is the numpy loop over the same steps
    ref_eager = ref if T_eager == T else run_numpy_loop(T_eager, dt)["rms"][0]
    variants = {}
    for name, r in raw.items():
        adaptive = name.startswith(("scipy", "python_control"))
        variants[name] = _entry(name, r, TOL_ADAPTIVE if adaptive else TOL_FIXED,
                                ref_eager if name == "eager_b1" else ref, adaptive)
    for name, why in notes.items():
        variants[name] = {"run_steps_per_s": None, "rms_error": None, "batch": 1, "agrees": False, "note": why}

    def sp(name):
        v = variants.get(name)
        return v["run_steps_per_s"] if v and v.get("agrees") else None

    def ratio(a, b):
        x, y = sp(a), sp(b)
        return float(x / y) if x and y else None

    ratios = {
        "b1024_vs_numpy_vectorized": ratio("neuroadapt_b1024", "numpy_vectorized_b1024"),
        "b1024_vs_solve_ivp": ratio("neuroadapt_b1024", "scipy_solve_ivp_b1"),
        "b1_vs_solve_ivp": ratio("neuroadapt_b1", "scipy_solve_ivp_b1"),
        "b1_vs_numpy_loop": ratio("neuroadapt_b1", "numpy_loop_b1"),
        "b1024_vs_python_control": ratio("neuroadapt_b1024", "python_control_b1"),
        "numpy_vectorized_vs_numpy_loop": ratio("numpy_vectorized_b1024", "numpy_loop_b1"),
        "eager_b1_vs_numpy_loop": ratio("eager_b1", "numpy_loop_b1"),
        "ckernel_b1_vs_solve_ivp": ratio("ckernel_b1", "scipy_solve_ivp_b1"),
        "ckernel_b1_vs_numpy_loop": ratio("ckernel_b1", "numpy_loop_b1"),
        "ckernel_b1024_vs_numpy_vectorized": ratio("ckernel_b1024", "numpy_vectorized_b1024"),
    }

    # ------------------------------------------------------------- scaling
    scaling = []
    if not quick and not args.no_scaling:
        say("  scaling table …")
        compile_est = max([v.get("compile_s", 0.0) for k, v in variants.items() if k.startswith("neuroadapt")]
                          + [0.0])
        for B, ng in SCALING_SHAPES:
            m = ng * ng + 1
            row = {"batch": B, "centres": ng * ng, "features": m}
            if ng == 7 and B in (1, Bbig) and engine != "auto":
                src = variants["neuroadapt_b1" if B == 1 else "neuroadapt_b1024"]
                row.update(run_steps_per_s=src["run_steps_per_s"], sim_time_s=T, compile_s=src.get("compile_s"),
                           engine=src.get("engine"), layout=src.get("layout"), source="main variant")
                scaling.append(row)
                continue
            Ts = scaling_T(B, m, T)
            elapsed = time.perf_counter() - t_start
            fps = (variants["neuroadapt_b1024"].get("run_steps_per_s") or 1e4) * 50  # run-steps x features / s
            est_run = 1.5 * B * m * (Ts / dt) / fps
            if elapsed + compile_est + est_run > args.budget:
                row.update(run_steps_per_s=None, note=f"skipped: would overrun the {args.budget:g} s budget "
                                                      f"(about {compile_est:.0f} s to compile on a cold cache; "
                                                      f"rerun to fill it from the cache)")
                scaling.append(row)
                say(f"    B = {B}, centres = {ng * ng}: skipped (budget)")
                continue
            loop, _ = build_case(ng)
            tic = time.perf_counter()
            r = _simulate(loop, Ts, dt, B, engine, args.dtype, device, 1, args.block_size)
            row.update(run_steps_per_s=r["steps_per_s_member"] * B, sim_time_s=Ts, compile_s=r["compile_s"],
                       compile_cache=r["compile_cache"], engine=r["engine"], layout=r.get("layout"),
                       run_steps_x_features_per_s=r["steps_per_s_member"] * B * m)
            if r["compile_cache"] is None and r["engine"] == "compiled":
                compile_est = max(compile_est, r["compile_s"])
            elif r["engine"] == "compiled":
                compile_est = min(compile_est, max(r["compile_s"], 5.0)) if compile_est else r["compile_s"]
            scaling.append(row)
            say(f"    B = {B}, centres = {ng * ng}: {_fmt(row['run_steps_per_s'])} run-steps/s "
                f"({time.perf_counter() - tic:.1f} s)")

    ttr = None
    if not quick and not args.no_time_to_result:
        ttr = time_to_result_bench(log=say, compile=args.engine_ttr)

    wall = time.perf_counter() - t_start
    doc = {"variants": variants, "ratios": ratios, "targets": TARGETS, "scaling": scaling, "time_to_result": ttr,
           "machine": machine_info(threads, device),
           "case": {"name": CASE["name"], "T": T, "dt": dt, "features": 50, "method": "rk4", "dtype": args.dtype,
                    "engine": engine, "quick": quick, "reference_rms": float(ref)},
           "bench_wall_s": wall}

    # ------------------------------------------------------------- text
    out = sys.stdout
    lines = [f"{'variant':<24} {'batch':>6} {'run-steps/s':>12} {'rms error':>14} {'|Δrms|':>9} {'agrees':>6} "
             f"{'compile s':>10}  engine"]
    for name, v in variants.items():
        lines.append(f"{name:<24} {v['batch']:>6} {_fmt(v['run_steps_per_s']):>12} "
                     f"{(format(v['rms_error'], '.10f') if v['rms_error'] is not None else '-'):>14} "
                     f"{(format(v.get('rms_deviation'), '.1e') if v.get('rms_deviation') is not None else '-'):>9} "
                     f"{'yes' if v.get('agrees') else 'NO':>6} "
                     f"{(format(v['compile_s'], '.1f') if 'compile_s' in v else '-'):>10}  "
                     f"{v.get('engine', v.get('note', ''))}{_layout_text(v.get('layout'))}")
    lines.append("")
    for k, x in ratios.items():
        tgt = TARGETS.get(k)
        lines.append(f"  {k:<34} {('%.2fx' % x) if x else '-':>10}" + (f"   (target >= {tgt:g}x)" if tgt else ""))
    if scaling:
        lines.append("")
        lines.append(f"{'batch':>6} {'centres':>8} {'sim s':>6} {'run-steps/s':>12} {'x features/s':>13} "
                     f"{'compile s':>10}")
        for row in scaling:
            rs = row.get("run_steps_per_s")
            lines.append(f"{row['batch']:>6} {row['centres']:>8} {row.get('sim_time_s', '-'):>6} {_fmt(rs):>12} "
                         f"{_fmt(rs * row['features'] if rs else None):>13} "
                         f"{(format(row['compile_s'], '.1f') if row.get('compile_s') is not None else '-'):>10}"
                         f"  {row.get('note', row.get('source', row.get('compile_cache') or ''))}"
                         f"{_layout_text(row.get('layout'))}")
    lines.append("")
    lines.append(f"threads = {threads}, cpu = {doc['machine']['cpu']}, bench wall = {wall:.1f} s")
    print("\n".join(lines), file=log if args.json else out, flush=True)
    if args.json:
        from .runner import jsonable

        print(json.dumps(jsonable(doc), allow_nan=False, default=str), file=out, flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
