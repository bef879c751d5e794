# Base config of the worked study in docs/studies.md: the reference case of wingrock_sigma.yaml
# (wing rock, 7 x 7 RBF + bias, omega_n = 1, zeta = 0.707, r(t) = sin(0.5 t) + 0.5 sin(1.3 t), RK4,
# dt = 1e-3 s) with the law's second term a grid key and W* written out as a 6 x 1 column, the shape
# one member's W_true takes, so that a study can draw one W* per member (plant.W_true as (B, 6, 1)).
#
#   neuroadapt sweep configs/wingrock_study.yaml --out studies/wingrock --mc 64 --seed 1 \
#     --grid 'law.Gamma=[1, 10, 100, 1000, 10000]' \
#     --grid 'law.terms[1]=[{type: sigma, sigma: 0.0}, {type: sigma, sigma: 0.01}, {type: emod, mu: 1.0}, {type: ocm, nu: 0.02}]' \
#     --draw 'plant.W_true~*uniform(0.7, 1.3)' --draw 'plant.x0~normal([1.0, 0.0], 0.2)'
#
# {type: sigma, sigma: 0.0} adds exactly zero: that member is standard MRAC.
name: wingrock_study
description: wing rock, 7x7 RBF + bias, MRAC with a second law term chosen by the study
plant:
  type: wing_rock
  x0: [1.0, 0.0]
  W_true: [[0.8], [0.2314], [0.6918], [-0.6245], [0.0095], [0.0214]]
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
    - {type: sigma, sigma: 0.0}
  exact: false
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
  T: 10.0
  dt: 1.0e-3
  method: rk4
  health_window: null
