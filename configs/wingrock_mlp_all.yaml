# Wing rock, NN-MRAC: a 49-unit tanh MLP with all layers adapted online by the two-layer tuning laws
# (Lewis, Yesildirek & Liu; neuroadapt.laws.TwoLayerLaw): W by Gamma_W, V by Gamma_V through the
# hidden-layer Jacobian, sigma-modification on both. No law section: the gains are controller keys.
name: wingrock_mlp_all
description: wing rock, NN-MRAC with an all-layer-adapted MLP (49 tanh + bias)
plant:
  type: wing_rock
  x0: [1.0, 0.0]
network:
  type: mlp
  hidden: 49
  activation: tanh
  seed: 0
controller:
  type: nn_mrac
  Q: [[1.0, 0.0], [0.0, 1.0]]
  Gamma_W: 10.0
  Gamma_V: 1.0
  sigma_W: 0.01
  sigma_V: 0.01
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
