# Yao & Tomizuka (1997), sheet §5: ARC, DRC and AC at d1 = d2 = 0, one batched run (members 0, 1, 2).
# Run: neuroadapt run papers_repro/yao1997/d0.yaml --out runs/yao1997_d0
# e = x1 - x1d is the paper's z1 (no mapping). Same numbers as config.yaml / papers_repro.yao1997.claims.DEFAULTS.
name: yao1997_d0
description: "Yao & Tomizuka 1997, n = 2 example, d1 = d2 = 0: ARC / DRC / AC"
plant:
  type: "papers_repro.yao1997.blocks:YaoTomizukaExample"
  d1: [0, 0, 0]
  d2: [0, 0, 0]
  theta: [-2.0, -3.0]
  x0: [0.0, 0.0]
controller:
  type: "neuroadapt.controllers.backstepping:BacksteppingARC"
  mode: [ARC, DRC, AC]
  k: [5.0, 5.0]
  eps: [0.5, 1.0]
  w: [1.0, 0.5]
  Gamma: [500000.0, 150000.0]
  beta: [80.0, 1600.0]
  theta0: [0.0, 0.0]
  delta_bound: [2.0, 2.0]
  projection:
    type: "neuroadapt.estimators:SmoothBoxProjection"
    theta_min: [-3.0, -4.0]
    theta_max: [0.0, 0.0]
    eps: [1.0, 1.0]
reference:
  type: "neuroadapt.controllers.backstepping:SineWithDerivatives"
  amplitude: 0.1
  omega: 1.5707963267948966
  order: 2
sim: {T: 4.0, dt: 2.0e-3, method: rk4, batch: 3}
