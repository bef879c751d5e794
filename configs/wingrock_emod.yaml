# Wing rock with a Gaussian RBF network and MRAC + e-modification.
# Everything else is the reference case of wingrock_sigma.yaml: omega_n = 1, zeta = 0.707,
# r(t) = sin(0.5 t) + 0.5 sin(1.3 t), 7 x 7 RBF grid on [-2, 2]^2 (width 0.8) plus a bias,
# Gamma = 10, x(0) = [1, 0], x_m(0) = 0, Theta(0) = 0, RK4, dt = 1e-3 s, 20 s.
#
#   law  dTheta/dt = Gamma (phi e^T P B - mu |e^T P B| Theta)
#
# Why mu = 1: e-modification's leakage rate is Gamma mu |e^T P B|, which vanishes with the error,
# so mu must be larger than a sigma by about 1 / |e^T P B|.  In this run |e^T P B| averages 0.0074
# after t = 2 s, so mu = 1 leaks at about 0.07 /s, close to wingrock_sigma.yaml's Gamma sigma = 0.1 /s:
# the two robust modifications are compared at similar leakage.  Measured (20 s): RMS error over the
# last 20 % 0.0080 (sigma-mod 0.0086, plain MRAC 0.026), final weight norm 0.41 (sigma-mod 0.45,
# MRAC 1.62).  mu = 0.1 / 0.25 / 0.5 give final RMS errors 0.019 / 0.012 / 0.0083.
name: wingrock_emod
description: wing rock, 7x7 RBF + bias, MRAC with e-modification (Gamma = 10, mu = 1)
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
    - {type: emod, mu: 1.0}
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
