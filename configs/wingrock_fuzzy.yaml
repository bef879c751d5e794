# Wing rock, MRAC + sigma-modification over a fuzzy basis function network: 7x7 Gaussian memberships
# on [-2, 2]^2 (width 0.8), product t-norm, normalised firing strengths as features (49 rules).
name: wingrock_fuzzy
description: wing rock, fuzzy basis 7x7 Gaussian, MRAC with sigma-modification
plant:
  type: wing_rock
  x0: [1.0, 0.0]
network:
  type: fuzzy_basis
  low: [-2.0, -2.0]
  high: [2.0, 2.0]
  n: 7
  membership: gaussian
  width: 0.8
law:
  Gamma: 10.0
  terms:
    - {type: gradient}
    - {type: sigma, sigma: 0.01}
controller:
  type: mrac
  Q: [[1.0, 0.0], [0.0, 1.0]]
reference:
  type: sum_of_sines
  amplitudes: [1.0, 0.5]
  omegas: [0.5, 1.3]
ref_model:
  type: second_order
  omega_n: 1.0
  zeta: 0.707
  x_m0: [0.0, 0.0]
sim:
  T: 20.0
  dt: 1.0e-3
  method: rk4
