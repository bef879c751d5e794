# Wing rock, MRAC + sigma-modification over the hidden features of a fixed random MLP (outer layer adapted).
# Same plant, command, reference model, law and gains as wingrock_sigma.yaml; only the network differs
# (49 tanh units + bias = 50 features, like the 7x7 RBF + bias). docs/networks.md compares them.
name: wingrock_mlp_outer
description: wing rock, MLP 49 tanh + bias (outer layer adapted), MRAC with sigma-modification
plant:
  type: wing_rock
  x0: [1.0, 0.0]
network:
  type: mlp
  hidden: 49
  activation: tanh
  seed: 0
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
