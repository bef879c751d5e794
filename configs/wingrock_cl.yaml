# Wing rock with concurrent learning (Chowdhary & Johnson 2010, eq. 10) on the exact regressor,
# the six functions of W* = [0.8, 0.2314, 0.6918, -0.6245, 0.0095, 0.0214]:
#
#   dTheta/dt = Gamma [ phi e^T P B - weight sum_j phi_j (phi_j^T Theta - Delta_j)^T ]
#
# The stack holds 20 points (phi_f, Delta_f) of the model error filtered by 1/(tau s + 1), recorded every
# 50 ms when new (novelty 5 %) under the singular-value-maximising rule.  The reference is a doublet
# (+1 on [0, 2) s, -1 on [2, 4) s, then 0): not persistently exciting after 4 s, where the gradient law
# alone stalls.  Gamma * weight = 5 at dt = 5 ms keeps the CL term's rate Gamma * weight * lambda_max(Z^T Z)
# inside RK4's limit (Gamma * weight = 30 at 10 ms diverged).  See
# papers_repro/adaptive_classics (claim CL1) for the measurement.
name: wingrock_cl
description: wing rock, exact regressor, MRAC + concurrent learning (Gamma = 5, 20-point stack), doublet
plant:
  type: wing_rock
  x0: [1.0, 0.0]
network:
  type: plant_regressor
law:
  Gamma: 5.0
  terms:
    - {type: gradient}
    - {type: concurrent_learning, weight: 1.0}
controller:
  type: cl_mrac
  Q: [[1.0, 0.0], [0.0, 1.0]]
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
  x_m0: [0.0, 0.0]
sim:
  T: 60.0
  dt: 5.0e-3
  method: rk4
  record_every: 10
