# Adaptive-gain MRAC (Lavretsky & Wise 2013, §9.3) on an unstable linear plant with unknown A and
# input effectiveness lambda = 0.5: u = Kx^T x + Kr r, both gains adapted from zero.  The matching
# gains are Kx* = (B lambda)^+ (A_m - A) = [-12, -3.6], Kr* = (B lambda)^+ B_m = 8.  The reference
# r = sin t + sin 3t (two frequencies) is persistently exciting for the three gains.
name: adaptive_classics_gains
plant:
  type: "papers_repro.adaptive_classics.plants:LambdaPlant"
  A: [[0.0, 1.0], [2.0, -1.0]]
  B: [0.0, 1.0]
  lam: 0.5
  x0: [0.5, 0.0]
law:
  Gamma: 50.0
  terms:
    - {type: gradient}
controller:
  type: mrac_gains
  K_x0: [[0.0], [0.0]]
  K_r0: [[0.0]]
reference:
  type: sum_of_sines
  amplitudes: [1.0, 1.0]
  omegas: [1.0, 3.0]
ref_model:
  type: second_order
  omega_n: 2.0
  zeta: 0.7
sim:
  T: 60.0
  dt: 0.005
  record_every: 20
