# Wing rock with a Gaussian RBF network and MRAC + sigma-modification.
# This is the reference case the benchmark uses; change it only together with the benchmark.
#
#   plant      x1' = x2, x2' = u + Delta(x), Delta = W*^T [1, x1, x2, |x1| x2, |x2| x2, x1^3],
#              W* = [0.8, 0.2314, 0.6918, -0.6245, 0.0095, 0.0214]          x(0) = [1, 0]
#   ref model  omega_n = 1, zeta = 0.707:  A_m = [[0, 1], [-1, -1.414]], B_m = [0, 1], x_m(0) = 0
#   control    u = -K_x x + omega_n^2 r - Theta^T phi(x),  K_x = [omega_n^2, 2 zeta omega_n] = [1, 1.414]
#              (MRAC computes K_x, K_r by model matching), P from A_m^T P + P A_m = -Q, Q = I
#   network    phi_i = exp(-|x - c_i|^2 / (2 * 0.8^2)), c_i on the 7 x 7 grid of [-2, 2]^2, plus a bias 1
#   law        dTheta/dt = Gamma (phi e^T P B - sigma Theta),  Gamma = 10, sigma = 0.01, Theta(0) = 0
#   command    r(t) = sin(0.5 t) + 0.5 sin(1.3 t)
#   run        RK4, dt = 1e-3 s, 20 s
name: wingrock_sigma
description: wing rock, 7x7 RBF + bias, MRAC with sigma-modification (Gamma = 10, sigma = 0.01)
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
