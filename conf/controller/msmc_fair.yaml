# MSMC of the fair comparison (experiment=fair): no load knowledge, digital control at 1 kHz,
# Q and K > 0 and no more than 1 kHz realises (Q Tc/phi <= 2, K Tc <= 2), and c1, c2 boxes
# about 4x beyond the optimum a probe found (c1 ~ 2.5e4, c2 ~ 2.6e6): past it the sampled
# loop's SSE rises steeply, so the box does not decide the result (README, "fair").
defaults: [msmc]
disturbance_feedforward: false
sample_time: 0.001
bounds:
  c1: [0.0, 100000.0]
  c2: [0.0, 10000000.0]
  Q: [1.0, 2000.0]
  K: [1.0, 2000.0]
