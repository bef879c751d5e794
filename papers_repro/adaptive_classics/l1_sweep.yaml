# L1 adaptive control (Hovakimyan & Cao 2010, §2.2) on wing rock with the exact regressor, one
# member per adaptation gain Gamma = 10 ... 1e4; projection onto ||Theta|| <= 5 (||W*|| = 1.3),
# filter C(s) = 20 / (s + 20).  The same batch with `controller: {type: mrac}` is the contrast.
name: adaptive_classics_l1_sweep
plant:
  type: wing_rock
  x0: [1.0, 0.0]
network:
  type: plant_regressor
law:
  Gamma: [10.0, 100.0, 1000.0, 10000.0]
  terms:
    - {type: gradient}
  projection: {type: norm_ball, radius: 5.0}
controller:
  type: l1
  bandwidth: 20.0
reference:
  type: sum_of_sines
  amplitudes: [1.0, 0.5]
  omegas: [0.5, 1.3]
ref_model:
  type: second_order
  omega_n: 1.0
  zeta: 0.707
sim:
  T: 10.0
  dt: 0.001
