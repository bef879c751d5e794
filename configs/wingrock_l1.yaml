# Wing rock with L1 adaptive control (Hovakimyan & Cao 2010, §2.2): state predictor, fast adaptation
# with projection, and the low-pass filter C(s) = omega_c / (s + omega_c) on the adaptive control:
#
#   dxhat/dt = A_m xhat + B (u + K_x x + Theta^T phi(x))            (predictor, xtilde = xhat - x)
#   dTheta/dt = Gamma Proj(Theta, -phi xtilde^T P B)                 (||Theta_j|| <= 20)
#   u = -K_x x + K_r r - C(s)[Theta^T phi(x)]
#
# Gamma = 1000 is "fast adaptation": the predictor error falls as Gamma^(-1/2) while the control keeps
# the filter's 20 rad/s bandwidth.  The RBF grid, reference and reference model are those of
# wingrock_sigma.yaml (7 x 7 centres on [-2, 2]^2, width 0.8, bias; r = sin 0.5t + 0.5 sin 1.3t;
# omega_n = 1, zeta = 0.707), RK4, dt = 1e-3 s, 20 s.
name: wingrock_l1
description: wing rock, 7x7 RBF + bias, L1 adaptive control (Gamma = 1000, projection, C(s) = 20/(s+20))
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
  Gamma: 1000.0
  terms:
    - {type: gradient}
  projection: {type: norm_ball, radius: 20.0}
controller:
  type: l1
  Q: [[1.0, 0.0], [0.0, 1.0]]
  bandwidth: 20.0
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
