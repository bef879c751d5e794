# Wing rock with direct MRAC that adapts its feedback and feedforward gains as well as the RBF
# weights (Lavretsky & Wise 2013, §9.3; the "direct" MRAC of Simulink's MRAC block):
#
#   u = Kx^T x + Kr r - Theta^T phi(x),   W = [Kx; Kr; Theta],   omega = [-x; -r; phi(x)]
#   law  dW/dt = Gamma omega e^T P B sgn(Lambda)        (e = x - x_m; the gradient term on omega)
#
# The gains start at the nominal design (model matching with the known B: Kx = [-1, -1.414], Kr = 1)
# and adapt with the same Gamma as the weights.  Everything else is the reference case of
# wingrock_sigma.yaml: omega_n = 1, zeta = 0.707, r(t) = sin(0.5 t) + 0.5 sin(1.3 t), 7 x 7 RBF grid
# on [-2, 2]^2 (width 0.8) plus a bias, Gamma = 10, x(0) = [1, 0], x_m(0) = 0, RK4, dt = 1e-3 s, 20 s.
name: wingrock_mrac_gains
description: wing rock, 7x7 RBF + bias, MRAC with adaptive gains K_x, K_r and weights (Gamma = 10)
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
controller:
  type: mrac_gains
  Q: [[1.0, 0.0], [0.0, 1.0]]
  input_matrix: plant
  sign: 1.0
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
