# Nguyen, Krishnakumar & Boskovic (2008), scalar benchmark E1 (nguyen_ocm.md §7.1): MRAC, σ-mod, e-mod and
# OCM side by side at Γ = 1e4, one batch member each (the full table of the reproduction adds Γ = 1e2, 1e5 and
# the exact-update members; it is built in code by papers_repro.nguyen2008.e1 with these values).
# Error sign: the paper writes e = x_m − x; neuroadapt uses e = x − x_m, so the laws read
# dθ/dt = Γ x (p b e + ν x θ b p a_m⁻¹ b) — the paper's −Γ x (e p b − ν x θ b p a_m⁻¹ b) with e negated.
# The paper's u = k_x x + k_r r − θ x with k_x = −2 is MRAC's u = −K_x x + K_r r − θ x with K_x = +2.
name: nguyen2008_e1_laws
description: "E1 at Γ = 1e4: MRAC, σ = 0.1, μ = 0.25, OCM ν = 0.1 and 0.5 (RK4 stable: λΔt ≤ 2.25 at the equilibrium)"
plant:      {type: scalar_uncertain, a: 1.0, b: 1.0, theta_true: 2.0, x0: [0.0]}
network:    {type: plant_regressor}
law:
  Gamma: 1.0e4
  terms:
    - {type: gradient}
    - {type: sigma, sigma: [0.0, 0.1, 0.0, 0.0, 0.0]}
    - {type: emod, mu: [0.0, 0.0, 0.25, 0.0, 0.0]}
    - {type: ocm, nu: [0.0, 0.0, 0.0, 0.1, 0.5]}
controller: {type: mrac, Q: [[1.0]], K_x: [[2.0]], K_r: [[1.0]]}
reference:  {type: square, amplitude: 1.0, period: 10.0}
ref_model:  {type: first_order, a_m: -1.0, b_m: 1.0}
sim:        {T: 10.0, dt: 1.0e-4, method: rk4, control_period: 1.0e-4, record_every: 10, hf_cutoff: 10.0}
