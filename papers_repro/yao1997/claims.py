"""Reproduction of Yao & Tomizuka (1997): ARC vs DRC vs AC on the n = 2 example.

``run(quick, out_dir, progress)`` simulates the three controllers × three disturbance
cases (d = 0, 0.02, 2) — plus the Γ/10 members of claim T3 — as members of one batched
closed loop, evaluates every claim of yao_tomizuka_arc.md §7.2 (ids N1–N7, S1–S5, L1–L6,
T1–T3) with the metrics of §7, and, with ``out_dir``, writes the analogs of the paper's
nine figures (tracking error z_1, estimates, control input per case) under ``out_dir/figures`` and
the measured numbers in ``out_dir/results/yao1997_{quick,full}.json``.

Integration: RK4.  Quick mode uses ``dt = 2 ms``; full mode judges the claims at
``dt = 0.1 ms`` (the sheet's step) and runs the step-size convergence check
``dt ∈ {2, 1, 0.5, 0.1} ms`` that justifies the quick step (claim row G6), the 40-s run and
the h_2 diagnostic of the open discrepancy G8 (claim N6), and the robustness variants of
§7.2 (G1 initial state, G3 reading of φ_2, G7 w_2 = 1).

Sign convention: the framework's ``e = x − x_d`` is the paper's ``z_1 = x_1 − x_1d`` (plant
minus the tracked trajectory, which is the output of the filter (33)); nothing is mapped.
"""
from __future__ import annotations

import math
import os
import time
from typing import Dict, List, Optional

import numpy as np
import torch
import yaml

from neuroadapt.controllers.backstepping import KAPPA, BacksteppingARC, SineWithDerivatives
from neuroadapt.estimators import SmoothBoxProjection
from neuroadapt.repro import Claim, verdict
from neuroadapt.repro.support import figure, log, save_figure, write_json
from neuroadapt.sim import ClosedLoop

from .blocks import YaoTomizukaExample

#: the example of sheet §5.2 (the same numbers as papers_repro/yao1997/config.yaml)
#: the paper's example as an experiment file (the plant, y_d, the controller and the steps)
CONFIG = os.path.join(os.path.dirname(os.path.abspath(__file__)), "config.yaml")


def example_settings(path: str = CONFIG) -> dict:
    """The example's constants as the experiments name them, read from the experiment file ``path``."""
    with open(path) as fh:
        cfg = yaml.safe_load(fh)
    p, r, c, s = cfg["plant"], cfg["reference"], cfg["controller"], cfg["sim"]
    proj = c["projection"]
    return {"theta": p["theta"], "theta_min": proj["theta_min"], "theta_max": proj["theta_max"],
            "eps_theta": proj["eps"], "delta_bound": c["delta_bound"], "r1": p["r1"], "r2": p["r2"],
            "k": c["k"], "eps": c["eps"], "w": c["w"], "Gamma": c["Gamma"], "beta": c["beta"],
            "theta0": c["theta0"], "x0": p["x0"], "yd_amplitude": r["amplitude"], "yd_omega": r["omega"],
            "T": s["T"], "d_cases": p["d_cases"], "dt_quick": s["dt_quick"], "dt_full": s["dt_full"],
            "dt_series": s["dt_series"]}


DEFAULTS = example_settings()

MODES = ("ARC", "DRC", "AC")
#: guaranteed bound of Theorem 1(a) for the example: κ ε_V / (2 k_V)
VS_BOUND = KAPPA * (1.0 * 0.5 + 0.5 * 1.0) / (2 * 5.0)


def _log(progress: bool, msg: str) -> None:
    log("yao1997", progress, msg)


# ------------------------------------------------------------------------------------------ building
def h2_without_cross_term(mask: torch.Tensor):
    """Diagnostic robust gain (not the paper's law, sheet G8): ``h_2`` without ``δ_1|∂α_1/∂x_1|`` for
    the members where ``mask`` is 1; eq. (24) for the others."""
    mask = torch.as_tensor(mask, dtype=torch.float64)

    def rg(j, om, gxl, delta, thM):
        h = om.abs() @ thM + delta[:, j - 1]
        if j > 1:
            h = h + (1.0 - mask.to(om)) * (gxl.abs() * delta[:, : j - 1]).sum(1)
        return h

    return rg


def build(members: List[dict], sin_power: int = 2, robust_gain=None) -> ClosedLoop:
    """One batched loop; each member a dict with ``mode``, ``d`` and optional ``gamma_scale``, ``x0``, ``w``."""
    P = DEFAULTS
    d = torch.tensor([m["d"] for m in members])
    x0 = torch.tensor([m.get("x0", P["x0"]) for m in members])
    plant = YaoTomizukaExample(d1=d, d2=d, theta=P["theta"], r1=P["r1"], r2=P["r2"], sin_power=sin_power, x0=x0)
    proj = SmoothBoxProjection(P["theta_min"], P["theta_max"], P["eps_theta"], order=1)
    G = torch.stack([torch.diag(torch.tensor(P["Gamma"]) * m.get("gamma_scale", 1.0)) for m in members])
    w = torch.tensor([m.get("w", P["w"]) for m in members])
    ctrl = BacksteppingARC(k=P["k"], eps=P["eps"], w=w, Gamma=G, projection=proj, delta_bound=P["delta_bound"],
                           theta0=P["theta0"], beta=P["beta"], mode=[m["mode"] for m in members],
                           robust_gain=robust_gain)
    ref = SineWithDerivatives(P["yd_amplitude"], P["yd_omega"], order=2)
    return ClosedLoop(plant, ctrl, reference=ref)


def simulate(members: List[dict], dt: float, T: float, progress: bool = False, sin_power: int = 2,
             robust_gain=None, record_dt: float = 2e-4) -> Dict[str, np.ndarray]:
    """Run the members in one batch; returns the recorded signals as arrays ``(N, B, ...)``."""
    loop = build(members, sin_power=sin_power, robust_gain=robust_gain)
    every = max(1, int(round(record_dt / dt)))
    res = loop.simulate(T, dt, batch=len(members), method="rk4", record_every=every, progress=progress)
    tr = res.trajectory
    out = {"t": np.asarray(tr.t), "z1": tr["e"][..., 0], "z": tr["z"], "u": tr["u"][..., 0],
           "theta_hat": tr["ctrl.theta_hat"], "theta_pi": tr["theta_pi"], "V_s": tr["V_s"],
           "x": tr["plant.x"], "x_d": tr["x_d"][..., 0], "e_y": tr["e_y"][..., 0]}
    out["diverged"] = np.asarray(res.diverged)
    out["steps_per_s"] = np.array(res.info["steps_per_s"])
    out["wall"] = np.array(res.wall_time)
    out["dt"] = np.array(dt)
    return out


# ------------------------------------------------------------------------------------------ metrics
def member_metrics(run: Dict[str, np.ndarray], b: int) -> dict:
    """The metrics of sheet §7 for member ``b``."""
    t = run["t"]
    z1 = run["z1"][:, b]
    u = run["u"][:, b]
    th = run["theta_hat"][:, b]
    thp = run["theta_pi"][:, b]
    a = np.abs(z1)
    win = lambda lo, hi: (t >= lo - 1e-12) & (t <= hi + 1e-12)  # noqa: E731
    late = t > 0.05 + 1e-12
    du = np.abs(np.diff(u)) / np.diff(t)
    P = DEFAULTS
    lo = np.array(P["theta_min"]) - np.array(P["eps_theta"])
    hi = np.array(P["theta_max"]) + np.array(P["eps_theta"])
    Vs = run["V_s"][:, b]
    bound = VS_BOUND * (1 - np.exp(-10.0 * t))
    return {
        "M01": float(a[win(0, 1)].max()), "M": float(a.max()), "F": float(a[win(2, 4)].max()),
        "R": float(np.sqrt(np.mean(z1[win(2, 4)] ** 2))), "M34": float(a[win(3, 4)].max()),
        "U": float(np.abs(u[win(0.05, 4)]).max()), "u0": float(u[0]),
        "udot_max": float(du[late[1:]].max()),
        "theta_end": th[-1].tolist(), "theta_pi_end": thp[-1].tolist(),
        "theta1_min": float(th[:, 0].min()), "theta1_max": float(th[:, 0].max()),
        "theta_abs_max": float(np.abs(th).max()),
        "theta1_dev_1_4": float(np.abs(th[win(1, 4), 0] - P["theta"][0]).max()),
        "theta_pi_in_set": bool(((thp >= lo) & (thp <= hi)).all()),
        "theta_pi_min": thp.min(0).tolist(), "theta_pi_max": thp.max(0).tolist(),
        "Vs_max": float(Vs.max()), "Vs_bound_ok": bool((Vs <= bound + 1e-15).all()),
        "Vs_margin": float((bound - Vs)[1:].min()),
        "z0": float(np.abs(run["z"][0, b]).max()),
        "diverged": bool(run["diverged"][b]),
    }


def main_members(with_gamma100: bool = False) -> List[dict]:
    """3 controllers × 3 cases, then ARC and AC at d = 0 with Γ/10 (claim T3) (and Γ/100)."""
    ms = [{"mode": m, "d": d, "name": f"{m}, d={d:g}"} for d in DEFAULTS["d_cases"] for m in MODES]
    ms += [{"mode": m, "d": 0.0, "gamma_scale": 0.1, "name": f"{m}, d=0, Γ/10"} for m in ("ARC", "AC")]
    if with_gamma100:
        ms += [{"mode": m, "d": 0.0, "gamma_scale": 0.01, "name": f"{m}, d=0, Γ/100"} for m in ("ARC", "AC")]
    return ms


def _index(members: List[dict]) -> Dict[str, int]:
    return {m["name"]: i for i, m in enumerate(members)}


def _f(v: float) -> str:
    return f"{v:.3g}"


# ------------------------------------------------------------------------------------------ claims
def judge(met: Dict[str, dict], quick: bool, extra: Optional[dict] = None) -> List[Claim]:
    """Claims of sheet §7.2 from the per-member metrics ``met[name]``."""
    extra = extra or {}
    m = lambda mode, d: met[f"{mode}, d={d:g}"]  # noqa: E731
    C: List[Claim] = []

    # ---- nominal, d = 0
    Ms = [m(c, 0)["M"] for c in MODES]
    C.append(Claim("N1", "all three track very well (d=0): M <= 2.5e-3 for ARC, DRC, AC",
                   "Fig. 1; sheet re-sim 5.7e-4, 1.55e-3, 1.15e-3", ", ".join(_f(v) for v in Ms),
                   verdict(all(v <= 2.5e-3 for v in Ms))))
    rF = m("ARC", 0)["F"] / m("DRC", 0)["F"]
    rR = m("ARC", 0)["R"] / m("DRC", 0)["R"]
    C.append(Claim("N2", "ARC's final accuracy much better than DRC's: F, R ratios <= 0.25",
                   "Fig. 1; sheet 0.09, 0.06", f"F ratio {rF:.3f}, R ratio {rR:.3f}",
                   verdict(rF <= 0.25 and rR <= 0.25)))
    r01 = m("ARC", 0)["M01"] / m("AC", 0)["M01"]
    rM = m("ARC", 0)["M"] / m("AC", 0)["M"]
    C.append(Claim("N3", "ARC's transient better than AC's: M01 ratio <= 0.85 and M_ARC < M_AC",
                   "Fig. 1; sheet 0.61, 0.50", f"M01 ratio {r01:.3f}, M ratio {rM:.3f}",
                   verdict(r01 <= 0.85 and rM < 1.0)))
    e4 = abs(m("ARC", 0)["theta_end"][0] + 2.0)
    e14 = m("ARC", 0)["theta1_dev_1_4"]
    C.append(Claim("N4", "ARC's θ̂1 approaches −2: |θ̂1(4)+2| <= 0.3 and |θ̂1+2| <= 0.5 on [1,4]",
                   "Fig. 2 'approaching'; sheet 0.06; 0.38", f"{e4:.3f}; {e14:.3f}",
                   verdict(e4 <= 0.3 and e14 <= 0.5)))
    th_ac = np.array(m("AC", 0)["theta_end"])
    e5 = float(np.abs(th_ac - np.array(DEFAULTS["theta"])).max())
    C.append(Claim("N5", "AC's estimates approach the truth: |θ̂_AC(4) − θ|∞ <= 0.6",
                   "Fig. 2; sheet 0.24", f"{e5:.3f} (θ̂ = {th_ac[0]:.3f}, {th_ac[1]:.3f})", verdict(e5 <= 0.6)))
    n6 = f"θ̂2_ARC(4) = {m('ARC', 0)['theta_end'][1]:.3f}"
    if "G8" in extra:
        g8 = extra["G8"]
        n6 += (f"; 40 s: θ̂2(40) = {g8['theta2_40']:.3f}, θ̂1 in [{g8['theta1_min_4_40']:.2f}, "
               f"{g8['theta1_max_4_40']:.2f}] on [4,40]; without δ1|∂α1/∂x1| in h2: θ̂2(4) = "
               f"{g8['theta2_4_diag']:.3f}")
    C.append(Claim("N6", "ARC's θ̂2 (reported, not judged; sheet G8)",
                   "Fig. 2 'approaching'; sheet −0.11 at 4 s, −0.93 at 40 s", n6, "INFO"))
    u0 = [m(c, 0)["u0"] for c in MODES]
    Us = [m(c, 0)["U"] for c in MODES]
    ud = [m(c, 0)["udot_max"] for c in ("ARC", "DRC")]
    ok7 = (all(abs(v / (4 * math.pi) - 1) <= 0.01 for v in u0) and all(v < 0.6 for v in Us)
           and all(v <= 60 for v in ud))
    C.append(Claim("N7", "large initial input, no chattering: u(0) = 4π ±1%, U < 0.6, "
                         "ARC/DRC max|u̇| (t>0.05) <= 60",
                   "Fig. 3 footnote; sheet 12.57; 0.34–0.45; 30",
                   f"u(0) = {', '.join(f'{v:.4g}' for v in u0)}; U = {', '.join(_f(v) for v in Us)}; "
                   f"max|u̇| = {', '.join(f'{v:.1f}' for v in ud)}", verdict(ok7)))

    # ---- small disturbance, d = 0.02
    s1 = m("DRC", 0.02)["M"] / m("DRC", 0)["M"] - 1
    C.append(Claim("S1", "DRC roughly unchanged: |M_DRC(0.02)/M_DRC(0) − 1| <= 0.1", "Fig. 4; sheet 0.014",
                   f"{s1:+.3f}", verdict(abs(s1) <= 0.1)))
    a34 = m("AC", 0.02)["M34"] / m("AC", 0)["M34"]
    aR = m("AC", 0.02)["R"] / m("AC", 0)["R"]
    C.append(Claim("S2", "AC degrades a lot: max[3,4]|z1| ratio >= 3 and R ratio >= 1.5",
                   "Fig. 4; sheet 7.5×; 2.2×", f"{a34:.2f}×; {aR:.2f}×", verdict(a34 >= 3 and aR >= 1.5)))
    lo3, hi3 = m("AC", 0.02)["theta1_min"], m("AC", 0.02)["theta1_max"]
    C.append(Claim("S3", "AC's θ̂1 wrong and fast-changing: range > 5 and includes values > 0",
                   "Fig. 5; sheet [−5.8, 2.7]", f"[{lo3:.2f}, {hi3:.2f}]", verdict(hi3 - lo3 > 5 and hi3 > 0)))
    s4a = m("ARC", 0.02)["M"] / min(m("DRC", 0.02)["M"], m("AC", 0.02)["M"])
    fA, fmin = m("ARC", 0.02)["F"], min(m("DRC", 0.02)["F"], m("AC", 0.02)["F"])
    C.append(Claim("S4", "ARC still best: M_ARC <= 0.6 min(M_DRC, M_AC) and F_ARC < min(F_DRC, F_AC)",
                   "Fig. 4; sheet 0.34; 4.6e-4 < 1.5e-3", f"{s4a:.3f}; {_f(fA)} < {_f(fmin)}",
                   verdict(s4a <= 0.6 and fA < fmin)))
    s5 = m("ARC", 0.02)["M34"] / m("ARC", 0)["M34"]
    C.append(Claim("S5", "ARC degrades too: max[3,4]|z1| ARC(0.02) > 3 × ARC(0)", "Fig. 4; sheet 15×",
                   f"{s5:.1f}×", verdict(s5 > 3)))

    # ---- large disturbance, d = 2
    l1m = m("ARC", 2)["M"] / m("DRC", 2)["M"] - 1
    l1r = m("ARC", 2)["R"] / m("DRC", 2)["R"] - 1
    C.append(Claim("L1", "ARC tracks the same as DRC: |M ratio − 1| <= 0.1 and |R ratio − 1| <= 0.1",
                   "Fig. 7; sheet 0.00; 0.01", f"{l1m:+.3f}; {l1r:+.3f}", verdict(abs(l1m) <= 0.1 and abs(l1r) <= 0.1)))
    l2 = m("AC", 2)["M"] / m("ARC", 2)["M"]
    C.append(Claim("L2", "AC is worst: M_AC >= 3 M_ARC", "Fig. 7; sheet 9.3×", f"{l2:.1f}×", verdict(l2 >= 3)))
    l3 = m("AC", 2)["U"] / m("ARC", 2)["U"]
    C.append(Claim("L3", "AC uses large control effort: U_AC >= 3 U_ARC", "Fig. 7/9; sheet 8.1×",
                   f"{l3:.1f}× (U_AC = {_f(m('AC', 2)['U'])}, U_ARC = {_f(m('ARC', 2)['U'])})", verdict(l3 >= 3)))
    th4 = m("ARC", 2)["theta_end"][0]
    in_set = all(m("ARC", d)["theta_pi_in_set"] for d in DEFAULTS["d_cases"])
    drift = ", ".join(f"d={d:g}: max|θ̂| {m('ARC', d)['theta_abs_max']:.3g}" for d in DEFAULTS["d_cases"])
    pim = m("ARC", 2)["theta_pi_max"]
    C.append(Claim("L4", "ARC's estimates vary wildly but stay harmless: internal θ̂1(4) > 20, Π(θ̂) in "
                         "[θmin−ε, θmax+ε] always (every case)",
                   "Fig. 8 'vary wildly'; sheet 141.7", f"θ̂1(4) = {th4:.1f}; Π in set: {in_set} (max Π at d=2: "
                   f"{pim[0]:.4f}, {pim[1]:.4f}); {drift}", verdict(th4 > 20 and in_set)))
    l5 = max(abs(m("AC", 2)["theta1_min"]), abs(m("AC", 2)["theta1_max"]))
    C.append(Claim("L5", "AC's estimates unbearably large: max|θ̂1_AC| > 50", "Fig. 8; sheet 300",
                   f"{l5:.1f}", verdict(l5 > 50)))
    ma, md = m("ARC", 2)["M"], m("DRC", 2)["M"]
    C.append(Claim("L6", "magnitude: M_ARC ≈ M_DRC ≈ 1.1e-2 within ±30%", "Fig. 7 axis; sheet 1.09e-2",
                   f"{_f(ma)}, {_f(md)}", verdict(all(abs(v / 1.1e-2 - 1) <= 0.3 for v in (ma, md)))))

    # ---- theory and text
    z0 = max(v["z0"] for v in met.values())
    C.append(Claim("T1", "trajectory initialisation (Lemma 5): z1(0) = z2(0) = 0 to machine precision",
                   "exact", f"max |z(0)| = {z0:.2g} over {len(met)} members", verdict(z0 <= 1e-15)))
    t2 = [m(c, d) for c in ("ARC", "DRC") for d in DEFAULTS["d_cases"]]
    ok2 = all(v["Vs_bound_ok"] for v in t2)
    vmax = max(v["Vs_max"] for v in t2)
    vac = m("AC", 2)["Vs_max"]
    C.append(Claim("T2", "Theorem 1(a): ARC and DRC at every d, V_s(t) <= 0.02785 (1 − e^{−10t}) for all t",
                   "bound of eq. (41); sheet max V_s 6.6e-5 at d=2", f"max V_s = {_f(vmax)}; holds: {ok2} "
                   f"(AC at d=2, no guarantee: {_f(vac)})", verdict(ok2)))
    g10 = [met[f"{c}, d=0, Γ/10"]["M"] / m(c, 0)["M"] for c in ("ARC", "AC")]
    txt = f"ARC {_f(m('ARC', 0)['M'])} → {_f(met['ARC, d=0, Γ/10']['M'])} ({g10[0]:.2f}×); " \
          f"AC {_f(m('AC', 0)['M'])} → {_f(met['AC, d=0, Γ/10']['M'])} ({g10[1]:.2f}×)"
    if "ARC, d=0, Γ/100" in met:
        txt += f"; Γ/100: ARC {_f(met['ARC, d=0, Γ/100']['M'])}, AC {_f(met['AC, d=0, Γ/100']['M'])}"
    C.append(Claim("T3", "smaller Γ gives a larger transient: with Γ/10, M grows by >= 1.3 for ARC and AC",
                   "text; sheet ARC 5.7e-4 → 1.14e-3, AC 1.15e-3 → 2.21e-3", txt,
                   verdict(all(v >= 1.3 for v in g10))))

    # ---- integration step and robustness (sheet §7.2 'Robustness', §8 G1, G3, G6, G7)
    if "G6" in extra:
        C.append(Claim("G6", "integration step by convergence check (RK4; claims judged at 0.1 ms in full mode)",
                       "sheet: RK4 0.1 ms and 20 µs agree to 3 digits", extra["G6"]["text"], "INFO"))
    else:
        C.append(Claim("G6", "integration step (quick mode: RK4 at 2 ms, the step the full-mode convergence check "
                             "validates against 0.1 ms)", "sheet: RK4 0.1 ms", f"dt = {DEFAULTS['dt_quick']:g} s",
                       "INFO"))
    for key, label in (("G1", "initial state x(0) ∈ {(0.1,−0.1), (−0.1,0.1), (0.05,0.05)}: ARC/DRC M at d=0"),
                       ("G3", "reading sin t instead of sin²t in φ2: claims that change"),
                       ("G7", "w2 = 1 for ARC and AC: claims that change")):
        if key in extra:
            C.append(Claim(key, label, extra[key]["paper"], extra[key]["text"], "INFO"))
    return C


# ------------------------------------------------------------------------------------------ figures
def figures(run: Dict[str, np.ndarray], members: List[dict], out_dir: str) -> List[str]:
    """The analogs of the paper's Figs. 1–9 (PNG) under ``out_dir/figures``."""
    fdir = os.path.join(out_dir, "figures")
    os.makedirs(fdir, exist_ok=True)
    idx = _index(members)
    t = run["t"]
    styles = {"ARC": dict(color="C0", ls="-"), "DRC": dict(color="C1", ls="--"), "AC": dict(color="C2", ls="-.")}
    paths = []
    for ci, d in enumerate(DEFAULTS["d_cases"]):
        tag = f"{d:g}".replace(".", "p")
        fig_no = 3 * ci + 1
        # z1
        fig, ax = figure(figsize=(6.4, 3.6))
        for c in MODES:
            ax.plot(t, run["z1"][:, idx[f"{c}, d={d:g}"]], label=c, lw=1.0, **styles[c])
        ax.set_xlabel("t (s)")
        ax.set_ylabel("z1 = x1 − x1d")
        ax.set_title(f"Fig. {fig_no} analog: tracking error, d1 = d2 = {d:g}")
        ax.legend()
        ax.grid(alpha=0.3)
        p = os.path.join(fdir, f"fig{fig_no}_z1_d{tag}.png")
        fig.tight_layout()
        save_figure(fig, p, dpi=110)
        paths.append(p)
        # estimates
        fig, axs = figure(1, 2, figsize=(9.6, 3.6))
        for c, col in (("ARC", "C0"), ("AC", "C2")):
            b = idx[f"{c}, d={d:g}"]
            for j, ls in ((0, "-"), (1, "--")):
                axs[0].plot(t, run["theta_hat"][:, b, j], color=col, ls=ls, lw=1.0, label=f"θ̂{j + 1} ({c})")
                axs[1].plot(t, run["theta_pi"][:, b, j], color=col, ls=ls, lw=1.0, label=f"θ̂π{j + 1} ({c})")
        for ax in axs:
            for v in DEFAULTS["theta"]:
                ax.axhline(v, color="k", lw=0.6, ls=":")
            ax.set_xlabel("t (s)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        axs[0].set_title("internal estimate θ̂")
        axs[1].set_title("projected estimate Π(θ̂) (AC: θ̂)")
        fig.suptitle(f"Fig. {fig_no + 1} analog: estimates, d1 = d2 = {d:g} (true θ dotted)")
        p = os.path.join(fdir, f"fig{fig_no + 1}_estimates_d{tag}.png")
        fig.tight_layout()
        save_figure(fig, p, dpi=110)
        paths.append(p)
        # control input
        fig, ax = figure(figsize=(6.4, 3.6))
        shown = ("ARC", "DRC") if d == 2.0 else MODES
        sel = t <= 0.8 + 1e-12 if d == 0.0 else slice(None)
        for c in shown:
            ax.plot(t[sel], run["u"][sel, idx[f"{c}, d={d:g}"]], label=c, lw=1.0, **styles[c])
        ax.set_xlabel("t (s)")
        ax.set_ylabel("u")
        if d != 0.0:  # Fig. 3 shows the large initial input (footnote); the others zoom on t > 50 ms
            ax.set_ylim(*_ulim(run, [idx[f"{c}, d={d:g}"] for c in shown], t))
        note = " (first 0.8 s, as the paper)" if d == 0.0 else " (u(0) = 4π off scale)"
        ax.set_title(f"Fig. {fig_no + 2} analog: control input, d = {d:g}{note}", fontsize=9)
        ax.legend()
        ax.grid(alpha=0.3)
        p = os.path.join(fdir, f"fig{fig_no + 2}_u_d{tag}.png")
        fig.tight_layout()
        save_figure(fig, p, dpi=110)
        paths.append(p)
    return paths


def _ulim(run, bs, t):
    late = t >= 0.05
    v = np.abs(run["u"][late][:, bs]).max()
    return -1.15 * v, 1.15 * v


# ------------------------------------------------------------------------------------------ run
def _metrics_all(run, members) -> Dict[str, dict]:
    return {m["name"]: member_metrics(run, i) for i, m in enumerate(members)}


def _changed_claims(base: List[Claim], other: List[Claim]) -> str:
    ob = {c.id: c.status for c in other}
    ch = [f"{c.id} {c.status}→{ob[c.id]}" for c in base if c.id in ob and ob[c.id] != c.status
          and c.status in ("PASS", "FAIL")]
    return "none" if not ch else ", ".join(ch)


def run(quick: bool = True, out_dir: Optional[str] = None, progress: bool = False) -> List[Claim]:
    """Run the reproduction (see the module docstring); returns the claims of sheet §7.2."""
    tic = time.perf_counter()
    P = DEFAULTS
    T = P["T"]
    extra: dict = {}
    results: dict = {"mode": "quick" if quick else "full"}
    if quick:
        members = main_members()
        dt = P["dt_quick"]
        _log(progress, f"{len(members)} members in one batch, RK4 dt = {dt:g} s, T = {T:g} s")
        main = simulate(members, dt, T, progress=progress)
        met = _metrics_all(main, members)
    else:
        members = main_members(with_gamma100=True)
        series = {}
        for dt in P["dt_series"]:
            _log(progress, f"{len(members)} members, RK4 dt = {dt:g} s (convergence series)")
            r = simulate(members, dt, T, progress=progress)
            series[dt] = (r, _metrics_all(r, members))
        main, met = series[P["dt_full"]]
        dt = P["dt_full"]
        keys = ("M01", "M", "F", "R", "U")
        conv = {}
        for d_, (r, mm) in series.items():
            if d_ == P["dt_full"]:
                continue
            worst = max(abs(mm[m["name"]][k] / met[m["name"]][k] - 1) for m in members[:9] for k in keys)
            conv[d_] = worst
        chosen = max([d_ for d_, w in conv.items() if w <= 0.01] or [P["dt_full"]])
        extra["G6"] = {"text": "max rel. change of (M01, M, F, R, U) over the 9 cases vs dt = 0.1 ms: "
                               + ", ".join(f"{d_ * 1e3:g} ms {w:.2e}" for d_, w in sorted(conv.items(), reverse=True))
                               + f"; largest step within 1%: {chosen * 1e3:g} ms (quick mode uses "
                                 f"{P['dt_quick'] * 1e3:g} ms)"}
        results["convergence"] = {str(k): v for k, v in conv.items()}
        results["series"] = {str(d_): mm for d_, (r, mm) in series.items()}
        base_claims = judge(met, quick)
        # G8: 40-s run of ARC (d = 0) with the paper's h2 and with the diagnostic h2
        _log(progress, "ARC d=0 over 40 s, paper's h2 and diagnostic h2 (sheet G8)")
        g8m = [{"mode": "ARC", "d": 0.0, "name": "ARC paper h2"}, {"mode": "ARC", "d": 0.0, "name": "ARC diag h2"}]
        g8 = simulate(g8m, P["dt_quick"], 40.0, progress=progress, robust_gain=h2_without_cross_term([0.0, 1.0]),
                      record_dt=P["dt_quick"])
        tt = g8["t"]
        i4 = int(np.argmin(np.abs(tt - 4.0)))
        win = tt >= 4.0
        extra["G8"] = {"theta2_40": float(g8["theta_hat"][-1, 0, 1]), "theta2_4": float(g8["theta_hat"][i4, 0, 1]),
                       "theta1_min_4_40": float(g8["theta_hat"][win, 0, 0].min()),
                       "theta1_max_4_40": float(g8["theta_hat"][win, 0, 0].max()),
                       "theta2_4_diag": float(g8["theta_hat"][i4, 1, 1]),
                       "theta1_4_diag": float(g8["theta_hat"][i4, 1, 0]),
                       "M_diag": float(np.abs(g8["z1"][tt <= 4.0 + 1e-12, 1]).max()),
                       "maxz1_per_window": [float(np.abs(g8["z1"][(tt >= a) & (tt <= a + 4), 0]).max())
                                            for a in range(0, int(tt[-1] + 1e-9) - 3, 4)]}
        results["G8"] = extra["G8"]
        # G1: initial states
        _log(progress, "robustness: initial states (G1), sin t (G3), w2 = 1 (G7)")
        x0s = [(0.1, -0.1), (-0.1, 0.1), (0.05, 0.05)]
        g1m = [{"mode": c, "d": 0.0, "x0": x0, "name": f"{c} x0={x0}"} for x0 in x0s for c in ("ARC", "DRC")]
        g1 = simulate(g1m, P["dt_quick"], T, progress=progress)
        g1met = _metrics_all(g1, g1m)
        ratios = {c: [g1met[f"{c} x0={x0}"]["M"] / met[f"{c}, d=0"]["M"] for x0 in x0s] for c in ("ARC", "DRC")}
        worst = max(abs(v - 1) for vs in ratios.values() for v in vs)
        extra["G1"] = {"paper": "sheet: unchanged within 15%",
                       "text": "; ".join(f"{c}: " + ", ".join(f"{v:.3f}" for v in vs) for c, vs in ratios.items())
                               + f" × M(x0=0); worst change {worst:.1%}"}
        results["G1"] = {k: v for k, v in g1met.items()}
        # G3: sin t in φ2; G7: w2 = 1 for ARC and AC
        mem9 = main_members()
        g3 = simulate(mem9, P["dt_quick"], T, progress=progress, sin_power=1)
        c3 = judge(_metrics_all(g3, mem9), quick)
        extra["G3"] = {"paper": "sheet: changes no conclusion", "text": _changed_claims(base_claims, c3)}
        mem7 = [dict(m, w=[1.0, 1.0]) if m["mode"] in ("ARC", "AC") else dict(m) for m in main_members()]
        g7 = simulate(mem7, P["dt_quick"], T, progress=progress)
        c7 = judge(_metrics_all(g7, mem7), quick)
        extra["G7"] = {"paper": "sheet: changes no conclusion", "text": _changed_claims(base_claims, c7)}
    claims = judge(met, quick, extra)
    wall = time.perf_counter() - tic
    results.update({"dt": dt, "wall_s": wall, "members": [m["name"] for m in members], "metrics": met,
                    "steps_per_s": float(main["steps_per_s"]),
                    "claims": [c.__dict__ for c in claims]})
    _log(progress, f"done in {wall:.1f} s")
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
        figures(main, members, out_dir)
        rdir = os.path.join(out_dir, "results")
        os.makedirs(rdir, exist_ok=True)
        write_json(os.path.join(rdir, f"yao1997_{results['mode']}.json"), results)
    return claims
