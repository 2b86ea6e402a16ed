# CSMC of the fair comparison (experiment=fair): as msmc_fair, no load knowledge, digital
# control at 1 kHz, Q and K in [1, 2/Tc]; c1 up to 3x the optimum a probe found (c1 ~ 1e6,
# c2 ~ 0: its floor, where the surface s^2 + c2 s + c1 stops being damped); at c1 = 3e6 the
# mean SSE is 1000x the optimum's, so the box does not decide the result.
defaults: [csmc]
disturbance_feedforward: false
sample_time: 0.001
bounds:
  c1: [0.0, 3000000.0]
  c2: [0.0, 10000.0]
  Q: [1.0, 2000.0]
  K: [1.0, 2000.0]
