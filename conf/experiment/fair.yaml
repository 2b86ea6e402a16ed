# @package _global_
# A fair MSMC vs CSMC comparison: both controllers without load knowledge, digital at 1 kHz,
# Q, K >= 1, boxes wide enough that the optimum is interior (conf/controller/*_fair.yaml),
# tuned for the mean SSE over 4 plants (ensemble: +-20 % parameters, 0-15 kN loads; scored
# afterwards on the 32 held-out plants of `validation`), at the Table II budgets, 10 seeds.
# Costlier jobs first, so that the two workers finish together.
name: fair
objective: mean
ensemble:
  n_plants: 4
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      controller: csmc_fair,msmc_fair
      algo: pso,psogsa,gsa
      budget: i25_t50,i15_t30,i5_t10
      seed: range(0,10)
