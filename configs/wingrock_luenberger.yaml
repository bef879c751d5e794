# Wing rock, RBF MRAC + sigma-modification (as wingrock_sigma.yaml) on the estimate of a Luenberger
# observer with poles -20, -25 placed on the plant's nominal linear model (the double integrator; the
# wing-rock uncertainty is a model error for the observer). MRAC reads xhat in place of x
# (Controller.measurement) with no change to its code.
name: wingrock_luenberger
description: wing rock, RBF MRAC with sigma-modification on a Luenberger observer's estimate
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
  type: luenberger
  poles: [-20.0, -25.0]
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
