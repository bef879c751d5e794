# Flexible link, normalisation (c), printed gains, actuator-level design (sheet §3.6-3.7, §6 settings).
# The plant block and the controller are the ones papers_repro.hoseini_farrokhi builds.
plant:
  type: "neuroadapt.plants.flexible_link:FlexibleLink"
  normalisation: c
  I_b: 1.15          # kg m^2; case 2 (VB): divide I_b, I_h, omega1 by 1.2
  I_h: 0.8
  omega1: 3.0        # rad/s
  x0: [1.0, 0.0, 0.0, 0.0]   # theta(0) = 1 rad
observer:
  type: "neuroadapt.observers:TappedDelayLine"
  n_y: 4             # n_1 = 4 output taps (y(t) ... y(t - 3 T_d))
  n_u: 2             # n_1 - r = 2 past inputs
  T_d: 0.01          # s
controller:
  type: "neuroadapt.controllers.nn_output_feedback:NNOutputFeedback"
  k_c: [35.47, 9.44, -36.89, -13.59]
  k_o: [47.0, 782.5, -900.0, -3046.0]
  gamma: 1.0         # gap G3
  m: 10
  activation: tanh
  alpha: 1.0
  gamma_w: 0.003
  gamma_V: 0.003
  k_w: 1.2
  k_V: 1.2
  gamma_phi: 0.003   # gap G4
  epsilon: 0.05      # tanh(rho/epsilon), gap G5
  c_hat: 1.0         # actuator level: b = [0, g_hat, 0, 0]
  xi_hat0: [1.0, 0.0, 1.0, 0.0]   # gap G7
sim:
  T: 20.0
  dt: 0.005          # convergence-checked against 1 ms (REPORT.md)
  method: rk4
