# Wing rock, RBF MRAC + sigma-modification (as wingrock_sigma.yaml) on the estimate of Khalil's high-gain
# observer: only x1 is used (output index 0), epsilon = 0.01; the estimate of x2 converges as epsilon -> 0.
# The estimates are saturated at |xhat_i| <= 3 (beyond the operating range), which cuts the peaking of
# the x2 estimate (of order 1/epsilon from xhat(0) = 0) before it reaches the control (Khalil's remedy).
name: wingrock_high_gain
description: wing rock, RBF MRAC with sigma-modification on a high-gain observer's estimate from x1
plant:
  type: wing_rock
  x0: [1.0, 0.0]
network:
  type: rbf
  low: [-2.0, -2.0]
  high: [2.0, 2.0]
  n: 7
  width: 0.8
  bias: true
law:
  Gamma: 10.0
  terms:
    - {type: gradient}
    - {type: sigma, sigma: 0.01}
controller:
  type: mrac
  Q: [[1.0, 0.0], [0.0, 1.0]]
observer:
  type: high_gain
  epsilon: 0.01
  output: 0
  saturation: 3.0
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
