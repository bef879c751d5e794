# Tao (2001), §10.8: the proposed example of tao_deadzone_inverse.md §3 (the source's example could
# not be located), adaptive-inverse configuration.  `neuroadapt run papers_repro/tao2001/config.yaml`
# runs it; the reproduction reads its constants from this file (papers_repro.tao2001.claims.DEFAULTS)
# and runs the four configurations (adaptive / none / fixed / exact inverse) as one batch.
# Error convention: e = z1 = x1 - r (plant minus reference), as in the chapter; nothing is mapped.
name: tao2001_adaptive_inverse
description: Tao 2001 10.8, adaptive backstepping + adaptive dead-zone inverse (proposed example)
plant:
  type: papers_repro.tao2001.blocks:TaoExample   # registered as tao_example; x1' = x2 + 0.5 x1^2; x2' = x3 - sin x2; x3' = -x1 + x2 cos x1 - x3 + (1 + 0.5 cos x1) u
  theta: [0.5, -1.0]
  x0: [0.0, 0.0, 0.0]
reference:
  type: sine_with_derivatives         # r = sin t and three derivatives
  amplitude: 1.0
  omega: 1.0
  order: 3
controller:
  type: neuroadapt.controllers.tao_backstepping:TaoBackstepping   # tao_backstepping; (10.131)-(10.142); publishes dV_du = z3 beta0
  c: [2.0, 2.0, 2.0]
  Gamma_s: 0.2
  M_s: 2.0
  f0: 1.0
  sigma0: 1.0
  theta0: [0.0, 0.0]
actuators:
  - type: adaptive_dead_zone_inverse  # v = NI(u_d; theta), dtheta/dt = -Gamma z3 beta0 omega + f  (10.146)
    theta_a: [0.5, 0.0, 0.5, -1.5]
    theta_b: [2.0, 1.5, 2.0, 0.0]
    theta0: [1.0, 0.2, 1.0, -0.1]
    Gamma: 5.0
  - type: dead_zone                   # theta* = (1.2, 0.6, 0.8, -0.32)
    m_r: 1.2
    b_r: 0.5
    m_l: 0.8
    b_l: -0.4
sim:
  T: 60.0
  dt: 1.0e-3
  method: rk4
  record_every: 10
