# Wing rock + RBF MRAC (configs/wingrock_mrac.yaml) with the dead zone of the Tao example in front of
# the actuator and the adaptive dead-zone inverse before it.  The MRAC publishes the adaptation signal
# e^T P B (neuroadapt.controllers.mrac_deadzone.MRACDeadZone): the inverse's error u - u_d enters the
# MRAC error equation as a matched input error, so dtheta/dt = -Gamma (e^T P B) omega + f.
# papers_repro.tao2001.claims.run_wing_rock runs it beside "no dead zone", "dead zone, no inverse" and
# "dead zone, exact inverse" as one batch (numbers in REPORT.md).
name: wingrock_deadzone_inverse
description: wing rock MRAC with a dead zone in front of the actuator and an adaptive inverse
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
  type: neuroadapt.controllers.mrac_deadzone:MRACDeadZone   # registered as mrac_deadzone
reference:
  type: sum_of_sines
  amplitudes: [1.0, 0.5]
  omegas: [0.5, 1.3]
ref_model:
  type: second_order
  omega_n: 1.0
  zeta: 0.707
  x_m0: [0.0, 0.0]
actuators:
  - type: adaptive_dead_zone_inverse
    theta_a: [0.5, 0.0, 0.5, -1.5]
    theta_b: [2.0, 1.5, 2.0, 0.0]
    theta0: [1.0, 0.2, 1.0, -0.1]
    Gamma: 5.0
  - type: dead_zone
    m_r: 1.2
    b_r: 0.5
    m_l: 0.8
    b_l: -0.4
sim:
  T: 20.0
  dt: 2.0e-3
  method: rk4
