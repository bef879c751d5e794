"""Figures of the Nguyen 2008 reproduction (PNG, through :mod:`neuroadapt.repro.support`)."""
from __future__ import annotations

from typing import Dict, List

import numpy as np

from neuroadapt.repro.support import figure, save_figure


def _save(fig, path):
    save_figure(fig, path, dpi=110, bbox_inches="tight")


def e2_rates(e2res: dict, labels: List[str], path: str, title: str) -> None:
    """Figs. 6–9 layout: p, q, r (rad/s) of the aircraft vs the reference model, one column per case."""
    tr = e2res["_traj"]
    idx = [tr["labels"].index(l) for l in labels if l in tr["labels"]]
    fig, ax = figure(3, len(idx), figsize=(3.6 * len(idx), 6.4), sharex=True, squeeze=False)
    t = tr["t"]
    for c, b in enumerate(idx):
        x = tr["x"][:, b]
        xm = tr["x_m"][:, b]
        ok = np.all(np.isfinite(x), axis=1)
        for j, nm in enumerate(("p", "q", "r")):
            a = ax[j, c]
            a.plot(t[ok], x[ok, j], lw=0.9, label=nm)
            a.plot(t, xm[:, j], "k--", lw=0.8, label=f"{nm}_m")
            lim = max(0.06, 1.2 * float(np.nanmax(np.abs(xm[:, j]))))
            y = np.clip(x[ok, j], -1e3, 1e3)
            if np.nanmax(np.abs(y)) > lim:
                lim = min(float(np.nanmax(np.abs(y))) * 1.1, 0.5)
            a.set_ylim(-lim, lim)
            if c == 0:
                a.set_ylabel(f"{nm}, rad/s")
            a.grid(alpha=0.3)
        ax[0, c].set_title(tr["labels"][b], fontsize=9)
        ax[2, c].set_xlabel("t, s")
    fig.suptitle(title, fontsize=10)
    _save(fig, path)


def e2_delay(tdm: dict, path: str) -> None:
    """Fig. 12 layout: pitch rate with the plant-input delay just below and just above the margin (div)."""
    fig12 = tdm["_traj"]
    names = [k for k in fig12 if fig12[k]]
    fig, ax = figure(len(names), 1, figsize=(7.5, 2.3 * len(names)), sharex=True, squeeze=False)
    for i, nm in enumerate(names):
        a = ax[i, 0]
        for tag, style in (("stable", "-"), ("unstable", "-")):
            if tag in fig12[nm]:
                d, t, q, qm = fig12[nm][tag]
                a.plot(t, np.clip(q, -0.6, 0.6), style, lw=0.9, label=f"τ = {1e3 * d:.2g} ms ({tag})")
                qm_ = qm
        a.plot(t, qm_, "k--", lw=0.8, label="q_m")
        a.set_ylim(-0.15, 0.15)
        a.set_ylabel("q, rad/s")
        a.set_title(nm, fontsize=9)
        a.legend(fontsize=7, loc="upper right")
        a.grid(alpha=0.3)
    ax[-1, 0].set_xlabel("t, s")
    _save(fig, path)


def margins(lin: dict, path: str) -> None:
    """Figs. 10–11 layout: PM and TDM of h(s) (eq. 113) and L(s) (§5.2) vs γ, pitch axis."""
    G = np.asarray(lin["gammas"])
    fig, ax = figure(2, 2, figsize=(10, 7), sharex=True)
    for i, nu in enumerate(lin["nus"]):
        for c, which in enumerate(("h", "L")):
            ax[0, c].semilogx(G, lin[f"pm_{which}"][i], label=f"ν = {nu:g}")
            ax[1, c].loglog(G, np.maximum(lin[f"tdm_{which}"][i], 1e-9), label=f"ν = {nu:g}")
    for c, which in enumerate(("h(s), eq. 113", "L(s), cut at the plant input")):
        ax[0, c].set_title(f"phase margin of {which}", fontsize=9)
        ax[1, c].set_title(f"time-delay margin of {which}", fontsize=9)
        ax[0, c].set_ylabel("PM, deg")
        ax[1, c].set_ylabel("TDM, s")
        ax[1, c].set_xlabel("γ")
        ax[1, c].set_ylim(1e-6, 1.0)
        for r in range(2):
            ax[r, c].grid(alpha=0.3, which="both")
    ax[0, 0].legend(fontsize=7)
    _save(fig, path)


def e1_tdm(tdm: dict, path: str) -> None:
    """TDM vs Γ on E1 for several ν (div and osc bisection) with the Γ → ∞ limit τ* and the frozen linearisation."""
    fig, ax = figure(1, 1, figsize=(7.5, 5))
    rows = tdm["coarse"]["rows"] + (tdm["fine"]["rows"] if "fine" in tdm else [])
    cur = tdm["lin_curves"]
    G = np.asarray(cur["gammas"])
    colors = {}
    for k, key in enumerate([k for k in cur if k != "gammas"]):
        line, = ax.loglog(G, np.maximum(cur[key], 1e-6), ":", lw=1.0)
        colors[key] = line.get_color()
    for nu, ts in tdm["tau_star"].items():
        key = f"OCM nu={nu}"
        if key in colors:
            ax.axhline(ts, color=colors[key], lw=0.6, alpha=0.6)
    for law in ("MRAC", "OCM"):
        groups: Dict[str, list] = {}
        for r in rows:
            if r["law"] != law:
                continue
            key = "MRAC" if law == "MRAC" else f"OCM nu={r['nu']:g}"
            groups.setdefault(key, []).append(r)
        for key, rs in groups.items():
            rs = sorted(rs, key=lambda r: r["Gamma"])
            g = [r["Gamma"] for r in rs]
            for crit, mk in (("div", "o-"), ("osc", "s--")):
                v = [0.5 * (r[crit][0] + r[crit][1]) if np.isfinite(r[crit][1]) else r[crit][0] for r in rs]
                v = [x if x > 0 else np.nan for x in v]
                ax.loglog(g, v, mk, color=colors.get(key), ms=4, lw=1.0,
                          label=f"{key.replace('nu', 'ν')} {crit}")
    ax.set_xlabel("Γ")
    ax.set_ylabel("time-delay margin, s")
    ax.set_title("E1: TDM by bisection (o div, □ osc), frozen linearisation (dotted), Γ→∞ limit τ* (lines)",
                 fontsize=8)
    ax.legend(fontsize=6, ncol=2)
    ax.grid(alpha=0.3, which="both")
    _save(fig, path)


def e1_responses(tab: dict, labels: List[str], path: str) -> None:
    """E1 time histories: x vs x_m and θ for selected members."""
    tr = tab["_traj"]
    idx = [tr["labels"].index(l) for l in labels if l in tr["labels"]]
    fig, ax = figure(2, len(idx), figsize=(3.3 * len(idx), 5), sharex=True, squeeze=False)
    for c, b in enumerate(idx):
        ax[0, c].plot(tr["t"], tr["x"][:, b], lw=0.8, label="x")
        ax[0, c].plot(tr["t"], tr["x_m"][:, b], "k--", lw=0.8, label="x_m")
        ax[0, c].set_ylim(-4, 4)
        ax[0, c].set_title(tr["labels"][b], fontsize=8)
        ax[1, c].plot(tr["t"], np.clip(tr["theta"][:, b], -50, 50), lw=0.8)
        ax[1, c].axhline(2.0, color="k", lw=0.6, ls=":")
        ax[1, c].set_xlabel("t, s")
        for r in range(2):
            ax[r, c].grid(alpha=0.3)
    ax[0, 0].set_ylabel("x")
    ax[1, 0].set_ylabel("θ (θ* = 2)")
    ax[0, 0].legend(fontsize=7)
    _save(fig, path)


def e1_dt(sweep: dict, path: str) -> None:
    """max |θ| of MRAC vs Γ for several steps dt (sampling-induced blow-up, claim 8)."""
    fig, ax = figure(1, 1, figsize=(6, 4))
    for run in sweep["runs"]:
        ax.loglog(sweep["gammas"], run["theta_max"], "o-", ms=4, label=f"dt = {run['dt']:g} s")
    ax.axhline(10.0, color="k", ls=":", lw=0.8, label="5θ* (blow-up threshold)")
    ax.set_xlabel("Γ")
    ax.set_ylabel("max |θ| over the run")
    ax.set_title(f"E1, MRAC, {sweep['T']:g} s runs", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    _save(fig, path)
