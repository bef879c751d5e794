# E1 with OCM at very large Γ (ν = 0.1, Γ = 1e5 … 1e7): the damping rate λ = ν Γ x² |b p a_m⁻¹ b| gives
# λΔt = 7.5 … 750 at Δt = 1e-4, far above RK4's limit 2.78, so the terms along ΓΦ are integrated exactly
# (exponential Euler with e frozen over a step, nguyen_ocm.md §2.5).  Sign mapping as in e1_laws.yaml.
name: nguyen2008_e1_ocm_exact
plant:      {type: scalar_uncertain, a: 1.0, b: 1.0, theta_true: 2.0, x0: [0.0]}
network:    {type: plant_regressor}
law:
  Gamma: [1.0e5, 1.0e6, 1.0e7]
  terms: [{type: gradient}, {type: ocm, nu: 0.1}]
  exact: true
controller: {type: mrac, Q: [[1.0]], K_x: [[2.0]], K_r: [[1.0]]}
reference:  {type: square, amplitude: 1.0, period: 10.0}
ref_model:  {type: first_order, a_m: -1.0, b_m: 1.0}
sim:        {T: 10.0, dt: 1.0e-4, method: rk4, control_period: 1.0e-4, record_every: 10}
