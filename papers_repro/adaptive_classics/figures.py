"""Figures of the adaptive_classics study (PNG)."""
from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def write_figures(res: dict, out: str) -> list:
    os.makedirs(out, exist_ok=True)
    files = []
    c = res["cl"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    t, err = np.asarray(c["t"]), np.asarray(c["err"])
    ax[0].semilogy(t, err[:, 0], label="gradient law alone")
    ax[0].semilogy(t, err[:, 1], label="gradient + concurrent learning")
    ax[0].axhline(1e-2, color="k", lw=0.6, ls="--")
    ax[0].set(xlabel="time t (s)", ylabel="‖Ŵ − W*‖", title="CL1: wing rock, non-PE reference")
    ax[0].legend()
    ax[1].plot(t, c["sigma_min"])
    ax[1].set(xlabel="time t (s)", ylabel="σ_min(stack)", title="CL2: history-stack excitation")
    fig.tight_layout()
    files.append(_save(fig, out, "cl.png"))

    L = res["l1"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    G = np.asarray(L["Gamma"])
    sup = np.asarray(L["sup_x_tilde"])
    ax[0].loglog(G, sup, "o-", label=f"measured (slope {L['slope']:.2f})")
    ax[0].loglog(G, sup[0] * (G / G[0]) ** -0.5, "k--", lw=0.8, label="Γ^(−1/2)")
    ax[0].set(xlabel="Γ", ylabel="sup ‖x̂ − x‖", title="L1-1: predictor error")
    ax[0].legend()
    ax[1].semilogx(G, L["hf_l1"], "o-", label="L1")
    if "hf_mrac" in L:
        ax[1].semilogx(G, L["hf_mrac"], "s-", label="MRAC")
    ax[1].set(xlabel="Γ", ylabel=f"fraction of var(u) above {L['hf_cutoff']:g} rad/s", title="L1-1: HF content of u")
    ax[1].legend()
    fig.tight_layout()
    files.append(_save(fig, out, "l1.png"))

    if "comparison" in res:
        comp = res["comparison"]
        G = np.asarray(comp["Gamma"])
        fig, ax = plt.subplots(2, 2, figsize=(11, 7))
        for name, dm in comp["methods"].items():
            z = [d or {} for d in dm["zero_delay"]]
            bad = np.array([d.get("diverged", True) for d in z])

            def col(k):
                return np.where(bad, np.nan, [d.get(k, np.nan) for d in z])

            ax[0, 0].loglog(G, col("rms_error"), "o-", label=name)
            ax[0, 1].semilogx(G, col("hf_u_40"), "o-", label=name)
            ax[1, 0].loglog(G, np.maximum(dm["lo"], 1e-4), "o-", label=name)
            ax[1, 1].loglog(G, col("param_error"), "o-", label=name)
        ax[0, 0].set(ylabel="RMS ‖x − x_m‖", title="tracking")
        ax[0, 1].set(ylabel="fraction of var(u) above 40 rad/s", title="high-frequency control")
        ax[1, 0].set(xlabel="Γ", ylabel="time-delay margin (s)", title="delay margin (largest stable probe)")
        ax[1, 1].set(xlabel="Γ", ylabel="‖Θ̂ − Θ*‖ at the end", title="parameter error")
        ax[0, 0].legend(fontsize=8)
        fig.tight_layout()
        files.append(_save(fig, out, "comparison.png"))
    if "margins" in res:
        m = res["margins"]
        fig, ax = plt.subplots(figsize=(5, 3.6))
        for name in ("l1", "mrac"):
            ax.loglog(m[name]["Gamma"], np.maximum(m[name]["lo"], 1e-4), "o-", label=name.upper())
        ax.set(xlabel="Γ", ylabel="time-delay margin (s)", title="L1-2: delay margin vs Γ")
        ax.legend()
        fig.tight_layout()
        files.append(_save(fig, out, "l1_margins.png"))
    return files


def _save(fig, out, name):
    path = os.path.join(out, name)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
