# TORA, benchmark parameters, printed gains (sheet §4).
plant:
  type: "neuroadapt.plants.tora:TORA"
  x0: [0.02, 0.0, 0.0, 0.0]   # x_c(0) = 0.02 m (gap G6)
observer:
  type: "neuroadapt.observers:TappedDelayLine"
  n_y: 4
  n_u: 2
  T_d: 0.01
controller:
  type: "neuroadapt.controllers.nn_output_feedback:NNOutputFeedback"
  k_c: [2.5847, 1.0, -403.8, 5.48]     # = LQR with Q_1 = diag(1.0132, 0.9973, 373.84, 1306.72), gamma = 1
  k_o: [82.0, 2746.0, 25.6, -65.7]
  m: 5
  gamma_w: 0.2
  gamma_V: 0.2
  k_w: 5.0
  k_V: 5.0
  gamma_phi: 1.0
  epsilon: 1.0
comparison:
  type: "papers_repro.hoseini_farrokhi.blocks:TORABacksteppingStandIn"   # a stand-in, NOT Karagiannis et al. (2005)
  c: 2.5
  k1: 400.0
  k2: 40.0
sim:
  T: 10.0
  dt: 0.001
  method: rk4
