# Concurrent learning on wing rock with the exact regressor (the 6 functions of W*), Chowdhary &
# Johnson 2010.  The reference is a doublet (+1 on [0, 2) s, -1 on [2, 4) s, then 0): after it
# only the decaying transient excites the features, so the reference is not persistently exciting.
# Two members of one batch: concurrent-learning weight 0 (the gradient law alone) and 1.
# Step size: the CL term is linear in W with rate Gamma * weight * lambda_max(Z^T Z); RK4 needs
# rate * dt < 2.78.  Gamma * weight = 5 at dt = 5 ms runs; Gamma * weight = 30 at 10 ms diverged.
# Convergence rate Gamma * weight * sigma_min(Z)^2 (sigma_min = 0.136 measured: about 0.09 /s): 60 s.
name: adaptive_classics_cl1
plant:
  type: wing_rock
  x0: [1.0, 0.0]
network:
  type: plant_regressor
law:
  Gamma: 5.0
  terms:
    - {type: gradient}
    - {type: concurrent_learning, weight: [0.0, 1.0]}
controller:
  type: cl_mrac
  stack_size: 20
  tau: 0.05
  sample_period: 0.05
  novelty: 0.05
reference:
  type: doublet
  amplitude: 1.0
  t0: 0.0
  width: 2.0
ref_model:
  type: second_order
  omega_n: 1.0
  zeta: 0.707
sim:
  batch: 2
  T: 60.0
  dt: 0.005
  record_every: 20
