# Wing rock with a Gaussian RBF network and MRAC + optimal control modification (Nguyen,
# Krishnakumar & Boskovic 2008, eq. 16).  Everything else is the reference case of
# wingrock_sigma.yaml: omega_n = 1, zeta = 0.707, r(t) = sin(0.5 t) + 0.5 sin(1.3 t), 7 x 7 RBF grid
# on [-2, 2]^2 (width 0.8) plus a bias, Gamma = 10, x(0) = [1, 0], x_m(0) = 0, Theta(0) = 0, RK4,
# dt = 1e-3 s, 20 s.
#
#   law  dTheta/dt = Gamma phi (e^T P B + nu phi^T Theta B^T P A_m^-1 B)     (e = x - x_m)
#
# Why nu = 0.05: OCM trades tracking for damping of the weights, and its tracking error grows in
# proportion to nu.  Measured (20 s, Gamma = 10), RMS error over the last 20 %: 0.026 (nu = 0, MRAC),
# 0.053 (nu = 0.05), 0.096 (0.1), 0.18 (0.2), 0.38 (0.5); total variation of u 1.24 /s (MRAC) and
# 0.99 /s at nu = 0.05.  nu = 0.05 keeps the error within about twice MRAC's, in the range of the
# paper's flight-control value nu = 0.033.  OCM pays off at large Gamma, where standard MRAC's control
# oscillates: see `neuroadapt demo` (Gamma = 1e4).  At Gamma = 10 the damping rate
# nu phi^T Gamma phi |B^T P A_m^-1 B| is about 1.4 /s, far from RK4's stability limit, so exact: false.
name: wingrock_ocm
description: wing rock, 7x7 RBF + bias, MRAC with optimal control modification (Gamma = 10, nu = 0.05)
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
    - {type: ocm, nu: 0.05}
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
  T: 20.0
  dt: 1.0e-3
  method: rk4
