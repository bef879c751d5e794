# Yao & Tomizuka (1997), the n = 2 example of sheet §5.2 (yao_tomizuka_arc.md).
# The reproduction reads its constants from this file (papers_repro.yao1997.claims.DEFAULTS).
# Error convention: e = x1 - x1d is the paper's z1 (plant minus tracked trajectory); nothing is mapped.
plant:
  type: "papers_repro.yao1997.blocks:YaoTomizukaExample"   # registered as yao_tomizuka_example; x1' = x2 + th1 x1^2 + d1 sin(r1 x2);  x2' = u + th2 (x1^2+x2^2) sin^2 t + d2 cos(r2 x1 x2)
  theta: [-2.0, -3.0]
  r1: 2.0
  r2: 3.0
  sin_power: 2                        # sheet G3 (sin t tested as a robustness variant)
  x0: [0.0, 0.0]                      # not stated in the paper (G1)
  d_cases: [0.0, 0.02, 2.0]           # d1 = d2 = d
reference:
  type: sine_with_derivatives         # y_d = 0.1 sin(0.5 pi t) and two derivatives
  amplitude: 0.1
  omega: 1.5707963267948966
  order: 2
controller:
  type: backstepping_arc              # modes ARC, DRC (Gamma = 0), AC (h = 0, no projection)
  modes: [ARC, DRC, AC]
  k: [5.0, 5.0]
  eps: [0.5, 1.0]
  w: [1.0, 0.5]                       # w1 = 1 reconstructed (G2)
  Gamma: [500000.0, 150000.0]         # diagonal
  beta: [80.0, 1600.0]                # trajectory filter (33): (s + 40)^2
  trajectory_init: true               # eq. (38): z(0) = 0
  theta0: [0.0, 0.0]
  delta_bound: [2.0, 2.0]             # d_iM = 2
  projection:
    type: neuroadapt.estimators:SmoothBoxProjection   # eq. (43)
    theta_min: [-3.0, -4.0]
    theta_max: [0.0, 0.0]
    eps: [1.0, 1.0]                   # G4
    order: 1
sim:
  method: rk4
  T: 4.0
  dt_quick: 0.002                     # validated by the full-mode convergence check (claim row G6)
  dt_full: 0.0001                     # the sheet's step
  dt_series: [0.002, 0.001, 0.0005, 0.0001]
