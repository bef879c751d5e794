# Wing rock, MRAC + sigma-modification over a Takagi-Sugeno network: 3x3 Gaussian premises on [-2, 2]^2,
# rule consequents linear in x (c_i = a_i0 + a_i1 x1 + a_i2 x2), 27 consequent parameters adapted online.
name: wingrock_takagi_sugeno
description: wing rock, Takagi-Sugeno 3x3 with linear consequents, MRAC with sigma-modification
plant:
  type: wing_rock
  x0: [1.0, 0.0]
network:
  type: takagi_sugeno
  low: [-2.0, -2.0]
  high: [2.0, 2.0]
  n: 3
  membership: gaussian
  width: 1.0
  z: linear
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
